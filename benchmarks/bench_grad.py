"""Benchmark the differentiable solve: autograd through pure torch vs the fused solve with implicit gradients.

The training shape of ``pliks_ref.learn``: the network's vertex subset (``vertex_subset(model, 40)``: 930 vertices on
the open model), float32 inputs that require grad (``uv``, ``w``, ``R_init``, ``betas_init``), solved in float64
with the algebraic rows (``preset="dlt"``, one pass) and the shipped regularisers' structure (``w_beta`` per body,
``beta_prior = betas_init``, ``w_pose``, ``w_joint`` per body). One ``solve`` forward plus ``backward`` of a loss on
its vertices, joints and shape; the two paths (``pliks_ref.fast.implicit.FUSED_GRAD`` False / True) alternate in one
process, ``--repeats`` times each, best kept. Seeded ``make_scenes`` bodies (agora preset), 10 degree-perturbed
``R_init``, 1 px noise on ``uv``.

Usage::

    python benchmarks/bench_grad.py                  # batch 32 (~1 min on 2 cores)
    python benchmarks/bench_grad.py --batches 8 32 128 --repeats 10
"""
from __future__ import annotations

import argparse
import math
import os
import time

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[32])
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--per-segment", type=int, default=40, help="vertex_subset's per_segment (40: the network's)")
    a = ap.parse_args()
    from pliks_ref import BodyModel, solve
    from pliks_ref.fast import implicit
    from pliks_ref.learn.models.subset import vertex_subset
    from pliks_ref.rotations import random_rotations
    from pliks_ref.synth import make_scenes

    model = BodyModel.load(dtype=torch.float32)
    ids = vertex_subset(model, a.per_segment)
    Bmax = max(a.batches)
    s = make_scenes(model, Bmax, seed=0)
    g = torch.Generator().manual_seed(1)
    R0 = (random_rotations((Bmax, 24), 10 * math.pi / 180, generator=g, dtype=torch.float64)
          @ s.R_world.double()).float()
    uv0 = (s.uv[:, ids] + torch.randn(s.uv[:, ids].shape, generator=g, dtype=s.uv.dtype)).float()
    w0 = (0.5 + 0.5 * torch.rand(Bmax, len(ids), generator=g)).float()
    b0 = (0.7 * s.betas).float()
    K = s.K_crop.float()

    def step(B: int):
        uv, w, R, b = (t[:B].clone().requires_grad_(True) for t in (uv0, w0, R0, b0))
        out = solve(model, uv, K[:B], R, w=w, betas_init=b, vertex_ids=ids, preset="dlt", solve_dtype=torch.float64,
                    w_beta=torch.full((B,), 30.0), beta_prior=b, w_pose=3.0, w_joint=torch.full((B,), 0.3),
                    check_front=False)
        loss = out.verts[:, ids].square().mean() + out.joints.square().mean() + out.betas.square().mean()
        loss.backward()
        return [t.grad for t in (uv, w, R, b)]

    paths = {"autograd (pure torch)": False, "implicit (fused)": True}
    print(f"vertices {len(ids)}, float32 inputs, float64 solve, preset dlt, 1 pass; "
          f"torch threads {torch.get_num_threads()}")
    print("| batch | " + " | ".join(f"{p} ms" for p in paths) + " | speed-up | max rel. grad diff | load |")
    print("|---|---|---|---|---|---|")
    for B in a.batches:
        best, grads = {}, {}
        for p, on in paths.items():  # warm-up: kernels compiled / loaded, plans built
            implicit.FUSED_GRAD = on
            grads[p] = step(B)
        for _ in range(a.repeats):
            for p, on in paths.items():
                implicit.FUSED_GRAD = on
                t0 = time.perf_counter()
                step(B)
                best[p] = min(best.get(p, math.inf), time.perf_counter() - t0)
        diff = max(float((x - y).norm() / y.norm()) for x, y in zip(*grads.values()))
        t = list(best.values())
        print(f"| {B} | " + " | ".join(f"{v * 1e3:.1f}" for v in t) + f" | {t[0] / t[1]:.1f}x | {diff:.1e} | "
              f"{os.getloadavg()[0]:.1f} |", flush=True)


if __name__ == "__main__":
    main()
