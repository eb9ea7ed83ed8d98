"""Benchmark multi-view PLIKS: fits/s of ``multiview.solve`` for C = 1, 2, 4 views beside single-view ``solve``.

One process, the open body model in float64, seeded ``make_scenes`` bodies ("agora" preset) seen by a ring of C
cameras (1280x720, 60 deg horizontal FOV, 3-6 m around the pelvis), exact pixels of all 6,890 vertices in every view,
``R_init`` the true world rotations each turned by 10 degrees, 1 pass, ``multiview.solve``'s defaults (the algebraic
rows, fused numba kernels where available). A fit is one body (all its views). Each timing repeats the call for at
least ``--min-time`` s (at most 20 times) and keeps the best; every configuration runs once untimed first (compiling
the kernels). The single-view row (``pliks_ref.solve``, ``preset="dlt"``, camera 0's crop-free image) is the same
bodies in one view, for the ratio.

Usage::

    python benchmarks/bench_multiview.py                 # batch 64, C = 1, 2, 4 (~1 min on 2 cores)
    python benchmarks/bench_multiview.py --batch 1 64
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import time

import torch


def _best(fn, min_time: float) -> float:
    times, t_all = [], time.perf_counter()
    while not times or (time.perf_counter() - t_all < min_time and len(times) < 20):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[64])
    ap.add_argument("--views", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--min-time", type=float, default=2.0)
    a = ap.parse_args()
    from pliks_ref import BodyModel, solve
    from pliks_ref import multiview as mv
    from pliks_ref.camera import intrinsics_from_fov
    from pliks_ref.rotations import random_rotations
    from pliks_ref.synth import make_scenes

    torch.set_grad_enabled(False)
    model = BodyModel.load(dtype=torch.float64)
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} "
          f"({torch.get_num_threads()} threads); N = {model.num_verts}, 1 pass, float64")
    print("| batch | views | solver | fits/s | ms/fit | view-fits/s |\n|---|---|---|---|---|---|")
    for B in a.batch:
        s = make_scenes(model, B, seed=0, preset="agora")
        g = torch.Generator().manual_seed(1)
        R0 = random_rotations((B, 24), math.radians(10), generator=g, dtype=torch.float64) @ s.R_world
        root = s.joints[:, 0]
        Cmax = max(a.views)
        az = torch.rand(B, 1, generator=g, dtype=torch.float64) * 2 * math.pi + torch.arange(Cmax) * (
            2 * math.pi / Cmax)
        radius = torch.rand(B, 1, generator=g, dtype=torch.float64) * 3 + 3
        off = torch.stack([radius * torch.sin(az), torch.full_like(az, -0.3), -radius * torch.cos(az)], -1)
        R_cam, t_cam = mv.look_at(root[:, None] + off, root[:, None].expand(B, Cmax, 3))
        K = intrinsics_from_fov(1280, 720, math.radians(60), dtype=torch.float64).expand(B, Cmax, 3, 3).contiguous()
        uv, _ = mv.project_views(s.verts, K, R_cam, t_cam)
        # single view: the bodies in camera 0's frame, R_init turned into it
        Rc0 = R_cam[:, 0]
        R0c = Rc0[:, None] @ R0
        u0, K0 = uv[:, 0].contiguous(), K[:, 0].contiguous()
        solve(model, u0, K0, R0c, preset="dlt", check_front=False)
        t = _best(lambda: solve(model, u0, K0, R0c, preset="dlt", check_front=False), a.min_time)
        print(f"| {B} | 1 | `solve`, dlt | {B / t:,.0f} | {t / B * 1000:.2f} | {B / t:,.0f} |", flush=True)
        for C in a.views:
            args = (model, uv[:, :C].contiguous(), K[:, :C].contiguous(), R_cam[:, :C].contiguous(),
                    t_cam[:, :C].contiguous(), R0)
            mv.solve(*args, iters=1, check_front=False)
            t = _best(lambda: mv.solve(*args, iters=1, check_front=False), a.min_time)
            print(f"| {B} | {C} | `multiview.solve` | {B / t:,.0f} | {t / B * 1000:.2f} | {B * C / t:,.0f} |",
                  flush=True)


if __name__ == "__main__":
    main()
