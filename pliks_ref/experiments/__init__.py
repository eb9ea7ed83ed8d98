"""The paper's experiments on synthetic ground truth (see ``docs/results/experiments.md``).

Each module has ``run(n=..., seed=...) -> dict`` (``rows`` of numbers, ``config``, a ``markdown``
table) and ``plot(result)``; the CLI (``python -m pliks_ref.experiments NAME``) and notebook 05
call the same functions (the notebook with small ``n``).

* :mod:`.table2` – paper Table 2: ARE alone vs PLIKS 1/2/3 passes on GT projections.
* :mod:`.regulariser` – appendix Table 1: shape regulariser λ_β under vertex noise.
* :mod:`.focal` – appendix Fig. 1: assumed vs true focal length, narrow and wide FOV.
* :mod:`.constraints` – appendix Sec. 3.2: dynamic (kid) shape and the translation (depth) constraint.
* :mod:`.baselines` – iterative 2D fits (Adam, L-BFGS) and smplfitter vs PLIKS.
* :mod:`.temporal` – beyond the paper: temporal PLIKS on synthetic videos, jitter and accuracy vs λ.

:mod:`.noise` (Table 2 with noisy input: i.i.d. pixel noise and the shipped network's residual fields, per solver
preset) is in :data:`EXTRA`, not :data:`NAMES`: ``python -m pliks_ref.experiments noise`` (or ``table2 --noise``)
runs it, ``all`` does not.

:mod:`.keypoints` (COCO-17 keypoints as input: error vs noise and passes against the iterative fit) is in
:data:`EXTRA` too: ``python -m pliks_ref.experiments keypoints``; so is :mod:`.fit_examples` (``pliks-ref fit`` on its
shipped example inputs against their truth, and the sequence solver's choice).

:mod:`.multiview` (multi-view PLIKS: error vs number of views under pixel noise) is not in :data:`NAMES`: it
prints its table from its own CLI, ``python -m pliks_ref.experiments.multiview --n N --seed S``.

Not experiments themselves: :mod:`.iterative_fit` (the SMPLify-style iterative fit that :mod:`.baselines` and
``benchmarks/bench_solver.py`` compare PLIKS with) and :mod:`.common` (scenes, ARE init, errors, tables).
"""
NAMES = ("table2", "regulariser", "focal", "constraints", "baselines", "temporal")
#: experiments the CLI runs by name only (not part of ``all``)
EXTRA = ("noise", "keypoints", "fit_examples")


def get(name: str):
    """The experiment module called ``name`` (one of :data:`NAMES` or :data:`EXTRA`)."""
    import importlib

    if name not in NAMES + EXTRA:
        raise ValueError(f"unknown experiment {name!r}; choose one of {', '.join(NAMES + EXTRA)} or 'all'")
    return importlib.import_module(f"{__name__}.{name}")
