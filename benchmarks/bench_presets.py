"""Benchmark solve's presets side by side: the default (robust) vs the algebraic rows (``preset="dlt"``), one process.

The open body model in float64, seeded ``make_scenes`` bodies (agora preset, crop intrinsics), exact uv,
``R_init`` = the true world rotations each perturbed by 10 degrees (the scenes of ``bench_solver.py``). For every
batch size and pass count the two presets' whole ``solve`` calls alternate, ``--repeats`` times each, and the best
of each is kept: the ratio is measured in the same process, on the same warm caches, at the same load, which
separate processes (``bench_solver.py``'s rows) do not give to better than ~25 %.

Usage::

    python benchmarks/bench_presets.py                     # batch 1, 64, 1024; 1 and 3 passes (~2 min on 2 cores)
    python benchmarks/bench_presets.py --batches 64 --passes 1
"""
from __future__ import annotations

import argparse
import os
import time

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024])
    ap.add_argument("--passes", type=int, nargs="+", default=[1, 3])
    ap.add_argument("--presets", nargs="+", default=["dlt", "robust"])
    ap.add_argument("--repeats", type=int, default=None, help="calls per preset (default: 40 / 8 / 2 by batch size)")
    a = ap.parse_args()
    from pliks_ref import BodyModel, solve
    from pliks_ref.rotations import random_rotations
    from pliks_ref.synth import make_scenes

    torch.set_grad_enabled(False)
    model = BodyModel.load(dtype=torch.float64)
    Bmax = max(a.batches)
    s = make_scenes(model, Bmax, seed=0)
    g = torch.Generator().manual_seed(1)
    R = random_rotations((Bmax, 24), 10 * torch.pi / 180, generator=g, dtype=torch.float64) @ s.R_world
    ref = a.presets[0]
    print("| batch | passes | " + " | ".join(f"{p} fits/s" for p in a.presets)
          + " | " + " | ".join(f"{p} / {ref}" for p in a.presets[1:]) + " | load |")
    print("|" + "---|" * (3 + 2 * len(a.presets) - 1))
    for B in a.batches:
        for iters in a.passes:
            uv, K, RB = s.uv[:B], s.K_crop[:B], R[:B]
            best = {p: float("inf") for p in a.presets}
            for p in a.presets:  # warm-up: kernels compiled / loaded, caches built
                solve(model, uv, K, RB, preset=p, iters=iters)
            for _ in range(a.repeats or (40 if B < 16 else 8 if B < 256 else 2)):
                for p in a.presets:
                    t0 = time.perf_counter()
                    solve(model, uv, K, RB, preset=p, iters=iters)
                    best[p] = min(best[p], time.perf_counter() - t0)
            fps = {p: B / t for p, t in best.items()}
            print(f"| {B} | {iters} | " + " | ".join(f"{fps[p]:,.0f}" for p in a.presets) + " | "
                  + " | ".join(f"{fps[p] / fps[ref]:.2f}" for p in a.presets[1:]) + f" | {os.getloadavg()[0]:.1f} |",
                  flush=True)


if __name__ == "__main__":
    main()
