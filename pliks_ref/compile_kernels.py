"""Compile the fused PLIKS kernels into numba's cache: ``python -m pliks_ref.compile_kernels``.

A few solves that compile (and cache) every main kernel of :mod:`pliks_ref.fast` (~90 s on 2 cores; later processes
load them in about a second). :mod:`pliks_ref.fast.warmup` runs it in a child process when a solve meets a cold
cache; run it yourself to prepare an environment ahead of use (an image build, a fresh machine).
"""
from __future__ import annotations

import os
from pathlib import Path

import torch

from . import BodyModel, solve
from .rotations import random_rotations
from .synth import make_scenes


def main() -> None:
    """The solves (both presets, one body and a split batch, two passes; the differentiable path), then the
    warm-up lock named by ``PLIKS_WARMUP_LOCK`` (if any) is removed."""
    try:
        model = BodyModel.load(dtype=torch.float64)
        B = 16  # at least the fused path's split size (pliks_ref.fast.solver.SPLIT_MIN = 8)
        s = make_scenes(model, B, seed=0)
        R = random_rotations((B, 24), 0.17, generator=torch.Generator().manual_seed(1), dtype=torch.float64) @ s.R_world
        with torch.no_grad():
            for preset in ("robust", "dlt"):
                for b in (1, B):  # one body (numba's threads), a split batch (single-threaded parts)
                    solve(model, s.uv[:b], s.K_crop[:b], R[:b], preset=preset, iters=2)
        uv = s.uv[:2].clone().requires_grad_(True)  # the differentiable fast path
        solve(model, uv, s.K_crop[:2], R[:2], preset="dlt", w_beta=1.0).verts.sum().backward()
    finally:
        lock = os.environ.get("PLIKS_WARMUP_LOCK")
        if lock:
            Path(lock).unlink(missing_ok=True)


if __name__ == "__main__":
    main()
