"""Compile the fused PLIKS kernels into numba's cache: ``python -m pliks_ref.compile_kernels``.

A few solves that compile (and cache) every main kernel of :mod:`pliks_ref.fast` (~3 min on 2 cores; later processes
load them in about a second). :mod:`pliks_ref.fast.warmup` runs it in a child process when a solve meets a cold
cache; run it yourself to prepare an environment ahead of use (an image build, a fresh machine).
"""
from __future__ import annotations

import os
from pathlib import Path

import torch

from . import BodyModel, multiview, solve, temporal
from .rotations import random_rotations
from .synth import make_scenes


def main() -> None:
    """The solves (both presets, one body and a split batch, two passes; the differentiable path; a multi-view and a
    temporal solve), then the warm-up lock named by ``PLIKS_WARMUP_LOCK`` (if any) is removed."""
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
        with torch.no_grad():  # multi-view (two views of each body: the camera frame and a turned one) and temporal
            Rc = torch.stack([torch.eye(3, dtype=torch.float64), random_rotations((), 0.3, dtype=torch.float64,
                              generator=torch.Generator().manual_seed(2))])  # [2, 3, 3]
            tc = torch.zeros(2, 3, dtype=torch.float64)
            Xc = torch.einsum("cij,bnj->bcni", Rc, s.verts) + tc[:, None]  # [B, 2, N, 3]: both views' points
            p = torch.einsum("bij,bcnj->bcni", s.K_crop, Xc)
            Kv = s.K_crop[:, None].expand(B, 2, 3, 3)
            multiview.solve(model, p[..., :2] / p[..., 2:], Kv, Rc, tc, R, iters=1, check_front=False)
            temporal.solve(model, s.uv[:3], s.K_crop[:3], R[:3], lambda_pose=1.0, lambda_transl=1.0, w_beta=0.01,
                           iters=1, check_front=False)
    finally:
        lock = os.environ.get("PLIKS_WARMUP_LOCK")
        if lock:
            Path(lock).unlink(missing_ok=True)


if __name__ == "__main__":
    main()
