r"""The training run's data: which rendered set an epoch trains on, and its loaders (:func:`pliks_ref.learn.train`).

**Data rounds** (``TrainConfig.data_rounds`` = :math:`R`). A run of :math:`E` epochs (every phase counted) splits them
into :math:`R` consecutive blocks of (nearly) equal length; epoch :math:`e \in [0, E)` trains on round

.. math::  r(e) = \lfloor e R / E \rfloor,

the ``n_train`` crops rendered at seed ``data_seed + r``. With :math:`R = 1` (the default) every epoch sees the same
set. With more rounds a run spends the same steps on :math:`R` times as many distinct crops, each seen
:math:`E / R` times, for the price of rendering each set once (``docs/results/training.md`` measures what unseen crops
give). The schedule (learning rate, regularisers) and the optimiser run on across rounds unchanged.
"""
from __future__ import annotations

import os
import time

import torch

__all__ = ["data_round", "dataset_paths", "train_loader", "train_set_path", "val_loader", "val_set_path"]


def data_round(cfg, epoch: int) -> int:
    r"""The data round of 0-based ``epoch``: :math:`\lfloor e R / E \rfloor` (module docstring), in ``[0, R)``.

    Raises ``ValueError`` when ``cfg.data_rounds`` is not an integer in ``[1, cfg.epochs]`` or ``epoch`` is not in
    ``[0, cfg.epochs)``.
    """
    R, E = cfg.data_rounds, cfg.epochs
    if not isinstance(R, int) or isinstance(R, bool) or not 1 <= R <= max(E, 1):
        raise ValueError(f"data_rounds must be an integer in [1, epochs = {E}], got {R!r}")
    if not 0 <= epoch < E:
        raise ValueError(f"epoch must be in [0, {E}), got {epoch}")
    return epoch * R // E


def _generate_kw(cfg, workers: int, progress: bool) -> dict:
    return dict(size=cfg.image_size, progress=progress, workers=workers, spread=cfg.pose_spread,
                max_heading=cfg.max_heading)


def train_set_path(cfg, data_round: int = 0, workers: int = 1, progress: bool = False):
    """Render, or find in the cache, round ``data_round``'s training set: ``n_train`` crops at seed
    ``data_seed + data_round``, in the config's pose distribution (``pose_spread``, ``max_heading``)."""
    from .data import generate

    return generate(n=cfg.n_train, seed=cfg.data_seed + data_round, kid_fraction=cfg.kid_fraction,
                    **_generate_kw(cfg, workers, progress))


def val_set_path(cfg, workers: int = 1, progress: bool = False):
    """Render, or find in the cache, the validation set: ``n_val`` crops of the ``val_set`` preset at ``val_seed``,
    without crop jitter, in the config's pose distribution (the test sets always use the defaults)."""
    from .data import generate

    return generate(n=cfg.n_val, seed=cfg.val_seed, presets=(cfg.val_set,), jitter=False,
                    **_generate_kw(cfg, workers, progress))


def dataset_paths(cfg, workers: int = 1, progress: bool = False, data_round: int = 0):
    """``(train_set_path, val_set_path)`` of a config (round ``data_round``'s training set)."""
    return train_set_path(cfg, data_round, workers, progress), val_set_path(cfg, workers, progress)


def _on_rank0_first(fn, rank: int, world: int):
    """``fn()`` on rank 0 (which renders), then on the other ranks (which find its output in the cache)."""
    import torch.distributed as dist

    out = fn() if rank == 0 else None
    if world > 1:
        dist.barrier()
    return fn() if rank != 0 else out


def _workers(world: int) -> int:
    return max(1, min(2, (os.cpu_count() or 1) // world))


def train_loader(cfg, data_round: int, rank: int = 0, world: int = 1, progress: bool = False):
    """The shuffled training loader of round ``data_round`` (rendered first if it is not cached).

    Returns:
        ``(loader, sampler, seconds)``: the ``DataLoader`` (``batch_size``, ``drop_last``; shuffled by a generator
        seeded ``cfg.seed + data_round``), its ``DistributedSampler`` (``None`` on one process), and the wall seconds
        spent rendering or finding the set (a part of the recipe's time).
    """
    from .data import ImageDataset

    t0 = time.time()
    path = _on_rank0_first(lambda: train_set_path(cfg, data_round, _workers(world), progress and rank == 0),
                           rank, world)
    seconds = time.time() - t0
    train_set = ImageDataset(path)
    sampler = torch.utils.data.DistributedSampler(train_set, world, rank, shuffle=True, seed=cfg.seed + data_round) \
        if world > 1 else None
    g = torch.Generator().manual_seed(cfg.seed + data_round)
    loader = torch.utils.data.DataLoader(train_set, batch_size=cfg.batch_size, shuffle=sampler is None,
                                         sampler=sampler, drop_last=True, generator=g)
    return loader, sampler, seconds


def val_loader(cfg, rank: int = 0, world: int = 1, progress: bool = False):
    """The validation loader (``val_set`` at ``val_seed``, in order), rendered first if it is not cached."""
    from .data import ImageDataset

    path = _on_rank0_first(lambda: val_set_path(cfg, _workers(world), progress and rank == 0), rank, world)
    return torch.utils.data.DataLoader(ImageDataset(path), batch_size=cfg.batch_size, shuffle=False)
