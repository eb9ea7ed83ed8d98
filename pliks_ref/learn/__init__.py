"""Learning the network end to end, with ARE and PLIKS in the loop (paper Sec. 3.2, appendix Sec. 1; notebook 06).

The room, in the order of a run:

* :mod:`.data` – the synthetic image training set: renderer, generator and cache, torch ``Dataset``, flips
  (``python -m pliks_ref data`` renders one);
* :mod:`.models` – the network: backbone (HRNet / ResNet), the mesh head with pixel-aligned ``(u, v, d, w)``,
  the parameter regressor, the architectures of the recipes (:data:`~pliks_ref.learn.models.NETWORKS`);
* :mod:`.pipeline` – network outputs -> ARE -> PLIKS, the stages shared by training and evaluation;
* :mod:`.losses` – the training losses (appendix Eq. 1, plus the heatmap loss);
* :mod:`.recipes` – :class:`~pliks_ref.learn.recipes.TrainConfig`, the named configs (``--config NAME``) and a
  config dict -> its network (:func:`~pliks_ref.learn.recipes.build`);
* :mod:`.train` – the schedule (pre-train, stabilise, PLIKS), the run's data loaders and the loop
  (``python -m pliks_ref train``);
* :mod:`.evaluate` – the ablation modes on held-out sets, checkpoints (``python -m pliks_ref eval``), and the
  same with ground-truth confidences or pixels fed to ARE / PLIKS (``eval --inputs oracle-w|gt-uv``);
* :mod:`.flip_test` – the flip test-time augmentation (``eval --flip-test on``).

The metrics are shared with the experiments: :mod:`pliks_ref.metrics`.
"""
