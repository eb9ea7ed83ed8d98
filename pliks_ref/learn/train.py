r"""End-to-end training with ARE and PLIKS in the loop (paper Sec. 3.2 and appendix "Network Training").

``python -m pliks_ref train --config tiny|small_base|small|full [--out DIR] [--device cuda] [--no-resume]``;
``torchrun --nproc_per_node=2 -m pliks_ref train ...`` runs DistributedDataParallel (gloo on CPU,
nccl on GPU).

Schedule (per config, in epochs), as in the appendix:

1. **pre-train** with ARE only, Adam at ``lr_pre`` (1e-4);
2. **stabilise** with PLIKS in the loop, Adam at ``lr_pliks`` (5e-5), while the PLIKS shape
   regulariser :math:`\omega_\beta` decays exponentially ``w_beta_stab[0] -> w_beta_stab[1]`` and
   the pose regulariser :math:`\omega_\theta` linearly ``w_pose_stab -> 0``;
3. **train** with PLIKS (``w_beta``, no pose regulariser).

Loss (appendix Eq. 1, :mod:`pliks_ref.learn.losses`): :math:`L_M` on the network's :math:`X^I_{uvd}`, and
:math:`L_\theta, L_\beta, L_{2d}, L_{3d}` on the ARE body (weak-perspective 2D) in every phase, plus
the same four on the PLIKS body (perspective 2D with the crop's :math:`\hat K`) once PLIKS is in
the loop. Keeping the ARE terms keeps the ARE-only baseline of the same network trained (the
Table 7 ablation evaluates both on one network).

Our additions (config fields, off by default): the heatmap loss :math:`L_H` on the marginal heatmaps
(``loss_weights["heatmap"]``, ``heatmap_sigma``; :func:`pliks_ref.learn.losses.heatmap_loss`), horizontal flips with
mirrored labels (``flip``; :func:`pliks_ref.learn.data.flip_batch`), a bf16 backbone (``backbone_kw["bf16"]``), the
pose distribution of the rendered sets (``pose_spread``, ``max_heading``; the test sets always use the defaults).

Regulariser weights are in pixel units (:mod:`pliks_ref.learn.pipeline`): the paper's 1 -> 0.1 for
:math:`\omega_\beta` is in units it does not state; ours decays over the same decade, 100 -> 10
(measured: with 1.3 px of i.i.d. uv noise and w_beta = 0.1 / 1 / 10 / 100, PLIKS's MPJPE on exact
rotations' ARE init was 226 / 76 / 58 / 58 mm, ARE alone 80 mm).

Data: every epoch trains on the ``n_train`` crops rendered at ``data_seed`` (:func:`train_loader`; validation:
:func:`val_loader`). The configs (:class:`TrainConfig`, :data:`CONFIGS`) live in :mod:`.recipes` and are re-exported
here.

Outputs in ``--out``: ``log.csv`` (one row per epoch: phase, lr, regulariser weights, mean loss
terms, skipped steps, validation MPJPE / PA-MPJPE for ARE and PLIKS, seconds of training, the epoch's
``data_seed``, seconds spent rendering the set (``data_s``; 0 when cached, and after a process's first epoch) and
validating (``val_s``)), ``last.pt``
(resumable: network, optimiser, epoch, config, the epoch's metrics and the log's rows) and ``model.pt`` (network +
config + final metrics, loadable by :func:`pliks_ref.learn.evaluate.load_checkpoint` with ``weights_only=True``).
Each is written atomically (:mod:`.runfiles`), ``last.pt`` before ``log.csv``, and on resume the log is rewritten
from ``last.pt``'s record, so the two agree after any failure; ``.run.lock`` holds the folder for one trainer.
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, replace
from pathlib import Path

import torch
import torch.distributed as dist

from .losses import LOSS_WEIGHTS, body_losses, heatmap_loss, mesh_loss, weighted_sum
from .pipeline import are_stage, pliks_stage, targets
from .recipes import CONFIGS, TrainConfig, _plain, build, check_field, fill_defaults, parse_overrides, same_config
from .runfiles import CheckpointError, RunLock, atomic_save, check_run_folder, load_checked, read_csv, write_csv

__all__ = ["TrainConfig", "CONFIGS", "build", "dataset_paths", "fill_defaults", "load_init", "network_state",
           "parse_overrides", "learning_rate", "regularisers", "same_config", "step_losses", "train", "train_loader",
           "train_set_path", "val_loader", "val_set_path"]


#: parameters a network may lack in an ``init_from`` checkpoint: the mesh head's layout MLP, whose last layer starts
#: at zero (:class:`pliks_ref.learn.models.heads.MeshHead`), so the loaded network starts from the checkpoint's output.
_NEW_HEAD_KEYS = ("mesh_head.layout_mlp.",)


def network_state(path, arg: str = "init_from") -> dict:
    """The ``"network"`` state dict of a training or shipped checkpoint file (``weights_only`` load).

    Raises :class:`~pliks_ref.learn.runfiles.CheckpointError` naming ``path`` and ``arg`` (the option that gave it) when
    the file is damaged, has no such entry or non-finite weights.
    """
    return load_checked(path, need=("network",), hint=f"{arg} names it")["network"]


def load_init(net, path) -> list[str]:
    """Initialise ``net`` from the ``network`` weights of a training checkpoint (:func:`network_state`).

    Every checkpoint tensor must match; the network may have the zero-initialised ``layout`` MLP that the
    checkpoint lacks (a network with ``backbone_kw["layout"]`` started from one without). Returns the names of the
    parameters left at their init.
    """
    missing, unexpected = net.load_state_dict(network_state(path), strict=False)
    bad = [k for k in missing if not k.startswith(_NEW_HEAD_KEYS)]
    if bad or unexpected:
        raise ValueError(f"init_from: {path} does not fit this network: missing {bad}, unexpected {list(unexpected)}")
    return list(missing)


def regularisers(cfg: TrainConfig, epoch_float: float) -> tuple[str, float, float]:
    r"""Phase and PLIKS regulariser weights at fractional epoch ``e`` (schedule in the module docstring).

    .. math::
        \omega_\beta(\tau) = a (b / a)^{\tau}, \qquad \omega_\theta(\tau) = \omega_{\theta,0} (1 - \tau),
        \qquad \tau = (e - E_{pre}) / E_{stab} \in [0, 1]

    Returns:
        ``(phase, w_beta, w_pose)``, phase in ``"pre"``, ``"stab"``, ``"pliks"``.
    """
    if epoch_float < cfg.epochs_pre:
        return "pre", 0.0, 0.0
    if epoch_float < cfg.epochs_pre + cfg.epochs_stab:
        tau = (epoch_float - cfg.epochs_pre) / cfg.epochs_stab
        a, b = cfg.w_beta_stab
        return "stab", a * (b / a) ** tau, cfg.w_pose_stab * (1 - tau)
    return "pliks", cfg.w_beta, 0.0


def learning_rate(cfg: TrainConfig, epoch_float: float) -> float:
    r"""Adam's learning rate at fractional epoch ``e``: ``lr_pre`` while pre-training, ``lr_pliks`` after.

    ``lr_schedule="constant"`` is the paper; ``"cosine"`` (default for the CPU configs, which train
    from scratch for few epochs) anneals each part to a tenth:
    :math:`lr(\tau) = lr_0\,(0.1 + 0.45\,(1 + \cos \pi\tau))`, :math:`\tau` = progress through
    pre-training, or through stabilisation + PLIKS training together.
    """
    if epoch_float < cfg.epochs_pre:
        lr0, tau = cfg.lr_pre, epoch_float / cfg.epochs_pre
    else:
        span = max(cfg.epochs_stab + cfg.epochs_pliks, 1e-9)
        lr0, tau = cfg.lr_pliks, min((epoch_float - cfg.epochs_pre) / span, 1.0)
    if cfg.lr_schedule == "constant":
        return lr0
    if cfg.lr_schedule != "cosine":
        raise ValueError(f"lr_schedule must be 'constant' or 'cosine', got {cfg.lr_schedule!r}")
    return lr0 * (0.1 + 0.45 * (1 + math.cos(math.pi * tau)))


def _dist_info() -> tuple[int, int, int]:
    """``(rank, world, local_rank)`` from torchrun's environment (1 process: 0, 1, 0)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0"))


def _to(batch: dict, device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def _generate_kw(cfg, workers: int, progress: bool) -> dict:
    return dict(size=cfg.image_size, progress=progress, workers=workers, spread=cfg.pose_spread,
                max_heading=cfg.max_heading)


def train_set_path(cfg, workers: int = 1, progress: bool = False):
    """Render, or find in the cache, the training set: ``n_train`` crops at seed ``data_seed``, in the config's pose
    distribution (``pose_spread``, ``max_heading``)."""
    from .data import generate

    return generate(n=cfg.n_train, seed=cfg.data_seed, kid_fraction=cfg.kid_fraction,
                    **_generate_kw(cfg, workers, progress))


def val_set_path(cfg, workers: int = 1, progress: bool = False):
    """Render, or find in the cache, the validation set: ``n_val`` crops of the ``val_set`` preset at ``val_seed``,
    without crop jitter, in the config's pose distribution (the test sets always use the defaults)."""
    from .data import generate

    return generate(n=cfg.n_val, seed=cfg.val_seed, presets=(cfg.val_set,), jitter=False,
                    **_generate_kw(cfg, workers, progress))


def dataset_paths(cfg, workers: int = 1, progress: bool = False):
    """``(train_set_path, val_set_path)`` of a config."""
    return train_set_path(cfg, workers, progress), val_set_path(cfg, workers, progress)


def _on_rank0_first(fn, rank: int, world: int):
    """``fn()`` on rank 0 (which renders), then on the other ranks (which find its output in the cache)."""
    out = fn() if rank == 0 else None
    if world > 1:
        dist.barrier()
    return fn() if rank != 0 else out


def _workers(world: int) -> int:
    return max(1, min(2, (os.cpu_count() or 1) // world))


def train_loader(cfg, rank: int = 0, world: int = 1, progress: bool = False):
    """The shuffled training loader (rendered first if it is not cached).

    Returns:
        ``(loader, sampler, seconds)``: the ``DataLoader`` (``batch_size``, ``drop_last``; shuffled by a generator
        seeded ``cfg.seed``), its ``DistributedSampler`` (``None`` on one process), and the wall seconds
        spent rendering or finding the set (a part of the recipe's time).
    """
    from .data import ImageDataset

    t0 = time.time()
    path = _on_rank0_first(lambda: train_set_path(cfg, _workers(world), progress and rank == 0), rank, world)
    seconds = time.time() - t0
    train_set = ImageDataset(path)
    sampler = torch.utils.data.DistributedSampler(train_set, world, rank, shuffle=True, seed=cfg.seed) \
        if world > 1 else None
    g = torch.Generator().manual_seed(cfg.seed)
    loader = torch.utils.data.DataLoader(train_set, batch_size=cfg.batch_size, shuffle=sampler is None,
                                         sampler=sampler, drop_last=True, generator=g)
    return loader, sampler, seconds


def val_loader(cfg, rank: int = 0, world: int = 1, progress: bool = False):
    """The validation loader (``val_set`` at ``val_seed``, in order), rendered first if it is not cached."""
    from .data import ImageDataset

    path = _on_rank0_first(lambda: val_set_path(cfg, _workers(world), progress and rank == 0), rank, world)
    return torch.utils.data.DataLoader(ImageDataset(path), batch_size=cfg.batch_size, shuffle=False)


def step_losses(net, model, batch: dict, cfg: TrainConfig, phase: str, w_beta: float, w_pose: float) -> dict:
    """Forward one batch through network, ARE and (outside pre-training) PLIKS; the loss terms and total.

    Returns:
        dict with ``loss`` (scalar to back-propagate), ``mesh``, ``are_<term>`` and ``pliks_<term>``.
    """
    S = cfg.image_size
    core = net.module if hasattr(net, "module") else net  # the PliksNet inside a DistributedDataParallel
    ids = core.vertex_ids
    with torch.no_grad():
        gt = targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], S, ids)
    out = net(batch["image"])
    lw = cfg.loss_weights
    if set(lw) - set(LOSS_WEIGHTS):
        raise ValueError(f"loss_weights: unknown terms {sorted(set(lw) - set(LOSS_WEIGHTS))}; the terms are "
                         f"{sorted(LOSS_WEIGHTS)}")
    terms = {"mesh": mesh_loss(out["uvd"], gt["uvd"])}
    loss = lw["mesh"] * terms["mesh"]
    if lw.get("heatmap", 0.0) > 0:
        hm = [heatmap_loss(out["logits_u"], gt["uvd"][..., 0], cfg.heatmap_sigma),
              heatmap_loss(out["logits_v"], gt["uvd"][..., 1], cfg.heatmap_sigma)]
        D = core.mesh_head.depth_range
        if D:  # the depth heatmap P^d over [-D, D] (learn.models.heads: depth_range)
            hm.append(heatmap_loss(out["logits_d"], gt["uvd"][..., 2] / D, cfg.heatmap_sigma))
        terms["heatmap"] = 0.5 * sum(hm)  # the mean of u and v; d (when on) weighs as one more axis
        loss = loss + lw["heatmap"] * terms["heatmap"]
    are = are_stage(model, out["uvd"], out["w"], out["betas"], out["cam"], S, ids)
    are_t = body_losses(are, gt)
    loss = loss + weighted_sum(are_t, lw)
    terms.update({f"are_{k}": v for k, v in are_t.items()})
    if phase != "pre":
        pk = pliks_stage(model, out["uvd"], out["w"], out["betas"], out["cam"], S, ids, are.R_world, batch["K"],
                         w_beta=w_beta, w_pose=w_pose)
        pk_t = body_losses(pk, gt)
        loss = loss + weighted_sum(pk_t, lw)
        terms.update({f"pliks_{k}": v for k, v in pk_t.items()})
    terms["loss"] = loss
    return terms


def train(config: str | TrainConfig = "tiny", out_dir: str | Path | None = None, device: str = "cpu",
          resume: bool = True, progress: bool = True, max_epochs: int | None = None, verbose: bool = True,
          force: bool = False, **overrides) -> dict:
    """Train a config end to end (module docstring); returns the final validation metrics.

    The config is checked (:meth:`TrainConfig.validate`) before anything is rendered; ``out_dir`` is locked for the
    run (:class:`~pliks_ref.learn.runfiles.RunLock`) and every file in it is written atomically. A run whose
    ``model.pt`` already holds this config's final epoch is left as it is (one line says so) unless ``force``.

    Args:
        config: a name in :data:`CONFIGS` or a :class:`TrainConfig`.
        out_dir: output folder (default ``runs/<name>``).
        device: ``"cpu"`` or ``"cuda"`` (with torchrun: ``cuda:<local_rank>``).
        resume: continue from ``out_dir/last.pt`` when it exists (same config required).
        progress: tqdm progress bars (rank 0).
        max_epochs: stop after this many epochs in total (>= 1; the schedule is unchanged; for tests).
        verbose: print one summary line per epoch (rank 0).
        force: train again from scratch even when ``out_dir`` holds the finished run.
        overrides: TrainConfig fields to replace (e.g. ``n_train=256``).

    Returns:
        dict: ``epoch``, ``val`` (per mode ``are`` / ``known``: mpjpe, pa_mpjpe, pve, mrpe), ``seconds``, and
        ``finished: True`` when the run was already finished (nothing was done).

    Raises:
        ValueError / TypeError: a config field or ``max_epochs`` out of range (before any work).
        CheckpointError: ``last.pt`` (on resume) or ``model.pt`` is damaged.
        RunLockedError: another process trains in ``out_dir``.
        RunFolderError: ``out_dir`` holds files a run did not write (before any work).
    """
    cfg = CONFIGS[config] if isinstance(config, str) else config
    for k, v in overrides.items():
        check_field(k, v)
    cfg = replace(cfg, **overrides) if overrides else cfg
    cfg.validate()
    if max_epochs is not None and not (isinstance(max_epochs, int) and max_epochs >= 1):
        raise ValueError(f"max_epochs must be an int >= 1, got {max_epochs!r}")
    rank, world, local = _dist_info()
    if cfg.n_train // world < cfg.batch_size:
        raise ValueError(f"n_train ({cfg.n_train}) over {world} processes leaves fewer than batch_size "
                         f"({cfg.batch_size}) crops per process")
    out_dir = Path(out_dir or Path("runs") / cfg.name)
    check_run_folder(out_dir)  # before any rendering: never write into a folder of someone else's files
    end_epoch = cfg.epochs if max_epochs is None else min(cfg.epochs, max_epochs)
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
        with RunLock(out_dir):
            done = None if force else _finished(out_dir, cfg, end_epoch, verbose)
            return done or _train(cfg, out_dir, device, resume and not force, progress, end_epoch, verbose,
                                  rank, world, local)
    done = None if force else _finished(out_dir, cfg, end_epoch, False)
    return done or _train(cfg, out_dir, device, resume and not force, progress, end_epoch, verbose, rank, world, local)


def _finished(out_dir: Path, cfg: TrainConfig, end_epoch: int, verbose: bool) -> dict | None:
    """The result of the finished run in ``out_dir`` (its ``model.pt`` holds ``cfg`` at ``end_epoch`` with metrics),
    printing one line about it when ``verbose``; None when there is none."""
    path = out_dir / "model.pt"
    if not path.exists():
        return None
    ck = load_checked(path, need=("network", "config", "epoch"), hint="use --force to train it afresh")
    if not ck.get("metrics") or ck["epoch"] < end_epoch or not same_config(ck["config"], cfg):
        return None
    if verbose:
        m = ck["metrics"]
        mm = lambda mode: f"{m[mode]['mpjpe']:.1f}" if (m.get(mode) or {}).get("mpjpe") is not None else "n/a"  # noqa
        print(f"[{cfg.name}] {out_dir} is finished ({ck['epoch']}/{cfg.epochs} epochs): val MPJPE ARE {mm('are')} / "
              f"PLIKS {mm('known')} mm; left as it is (--force trains it again)", flush=True)
    return {"epoch": ck["epoch"], "val": ck["metrics"], "seconds": ck.get("seconds", 0.0), "finished": True}


def _train(cfg: TrainConfig, out_dir: Path, device: str, resume: bool, progress: bool, end_epoch: int, verbose: bool,
           rank: int, world: int, local: int) -> dict:
    """:func:`train`'s work, once the config is checked and (rank 0) the folder locked."""
    from tqdm.std import tqdm  # the plain-text bar: tqdm.auto warns in a kernel without ipywidgets

    from ..body_model import BodyModel
    from .data import flip_batch
    from .evaluate import evaluate

    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    if device.startswith("cuda") and world > 1:
        device = f"cuda:{local}"
        torch.cuda.set_device(device)
    if device == "cpu":
        torch.set_num_threads(max(1, (os.cpu_count() or 1) // world))
    torch.manual_seed(cfg.seed)

    model = BodyModel.load(num_betas=cfg.num_betas, kid=True, device=device)
    net = build(asdict(cfg), model).to(device)
    net.prepare_backbone(torch.device(device).type)
    flip_gen = torch.Generator().manual_seed(cfg.seed + 7919 * rank)
    # fused Adam (one kernel for all parameters: measured 17 % faster per CPU step for `small`); denormals flushed
    # (Adam's second moments of rarely-used weights decay into denormals, whose arithmetic is ~100x slower on x86)
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr_pre, fused=True)
    torch.set_flush_denormal(True)
    start_epoch, t_used, val, rows = 0, 0.0, None, []
    last = out_dir / "last.pt"
    log_path = out_dir / "log.csv"
    if resume and last.exists():
        hint = "use --no-resume to start afresh"
        ck = load_checked(last, need=("network", "optimizer", "epoch", "config"), hint=hint, map_location=device)
        if not same_config(ck["config"], cfg):
            raise ValueError(f"{last} was written by another config; use another --out or --no-resume")
        try:
            net.load_state_dict(ck["network"])
            opt.load_state_dict(ck["optimizer"])
        except (RuntimeError, KeyError, ValueError, TypeError) as e:
            raise CheckpointError(f"{last} does not fit this config's network / optimiser ({type(e).__name__}: "
                                  f"{str(e).strip().splitlines()[0][:200]}); {hint}") from None
        start_epoch, t_used, val = ck["epoch"], ck.get("seconds", 0.0), ck.get("metrics")
        # the log as of the checkpoint: its own record, else log.csv's rows up to its epoch
        rows = ck["log"] if "log" in ck else [r for r in read_csv(log_path) if int(r["epoch"]) <= start_epoch]
        if rank == 0:
            write_csv(log_path, rows)
    elif cfg.init_from:
        if not Path(cfg.init_from).is_file():
            raise FileNotFoundError(f"config {cfg.name!r} starts from {cfg.init_from}, which does not exist: train that "
                                    f"run first (docs/results/training.md gives the commands)")
        load_init(net, cfg.init_from)
    ddp = torch.nn.parallel.DistributedDataParallel(net) if world > 1 else net
    val_data = val_loader(cfg, rank, world, progress)
    for epoch in range(start_epoch, end_epoch):
        data_s = 0.0
        if epoch == start_epoch:  # render (or find) the training set
            loader, sampler, data_s = train_loader(cfg, rank, world, progress)
            steps = len(loader)
        t0 = time.time()
        if sampler is not None:
            sampler.set_epoch(epoch)
        ddp.train()
        sums, count, skipped = {}, 0, 0
        bar = tqdm(loader, desc=f"{cfg.name} epoch {epoch + 1}/{cfg.epochs}", disable=not (progress and rank == 0),
                   leave=False)
        for i, batch in enumerate(bar):
            phase, w_beta, w_pose = regularisers(cfg, epoch + i / steps)
            lr = learning_rate(cfg, epoch + i / steps)
            for grp in opt.param_groups:
                grp["lr"] = lr
            if cfg.flip > 0:
                batch = flip_batch(batch, cfg.flip, flip_gen)
            terms = step_losses(ddp, model, _to(batch, device), cfg, phase, w_beta, w_pose)
            loss = terms["loss"]
            opt.zero_grad(set_to_none=True)
            if not torch.isfinite(loss):
                skipped += 1  # every rank sees its own loss; all must still take part in the all-reduce
                loss = loss.nan_to_num(0.0, 0.0, 0.0) * 0.0
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
            bad_grad = any(p.grad is not None and not torch.isfinite(p.grad).all() for p in net.parameters())
            if bad_grad:
                skipped += 1
                opt.zero_grad(set_to_none=True)
            else:
                opt.step()
            for k, v in terms.items():
                if torch.isfinite(v):
                    sums[k] = sums.get(k, 0.0) + float(v.detach())
            count += 1
            if rank == 0 and progress:
                bar.set_postfix(loss=f"{float(loss.detach()):.3f}", phase=phase)
        t_epoch = time.time() - t0
        t_used += t_epoch
        if world > 1:
            dist.barrier()
        if rank == 0:
            t_val = time.time()
            val = evaluate(net, model, val_data, cfg.image_size, modes=("are", "known"), w_beta=cfg.w_beta,
                           device=device)
            t_val = time.time() - t_val
            row = {"epoch": epoch + 1, "phase": phase, "lr": opt.param_groups[0]["lr"], "w_beta": w_beta,
                   "w_pose": w_pose, "steps": count, "skipped": skipped, "seconds": round(t_epoch, 1),
                   "data_seed": cfg.data_seed, "data_s": round(data_s, 3), "val_s": round(t_val, 3),
                   **{k: v / max(count, 1) for k, v in sorted(sums.items())},
                   **{f"val_{m}_{k}": val[m][k] for m in val if m != "pixels"
                      for k in ("mpjpe", "pa_mpjpe", "pve", "mrpe")},
                   **{f"val_px_{k}": val["pixels"][k] for k in ("median", "p90", "mirror", "depth_mm")}}
            rows = rows + [{k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()}]
            ck = {"network": net.state_dict(), "optimizer": opt.state_dict(), "epoch": epoch + 1,
                  "config": _plain(asdict(cfg)), "seconds": t_used, "metrics": _plain(val), "log": rows}
            atomic_save(ck, last)  # first the checkpoint, then the log (rewritten from its record on resume)
            write_csv(log_path, rows)
            if verbose:
                print(f"[{cfg.name}] epoch {epoch + 1}/{cfg.epochs} {phase}: loss {row.get('loss', float('nan')):.4f}, "
                      f"val MPJPE ARE {val['are']['mpjpe']:.1f} / PLIKS {val['known']['mpjpe']:.1f} mm, "
                      f"{t_epoch:.0f} s", flush=True)
        if world > 1:
            dist.barrier()
    result = {"epoch": end_epoch, "val": val, "seconds": t_used}
    if rank == 0:
        final = {"network": net.state_dict(), "config": _plain(asdict(cfg)), "epoch": end_epoch,
                 "metrics": _plain(val) if val is not None else {}, "seconds": t_used, "world_size": world}
        atomic_save(final, out_dir / "model.pt")
    if world > 1:
        dist.barrier()
        dist.destroy_process_group()
    return result

