"""Measure the fused solve in float32 against float64: how far the float32 solution lies from the float64 one.

Seeded ``make_scenes`` bodies (agora preset, crop intrinsics, the open model, all 6,890 vertices), ``R_init`` the true
world rotations perturbed by 10 degrees, i.i.d. Gaussian noise of sigma px on ``uv`` (one draw, scaled). For each
preset and sigma: ``solve(..., solve_dtype=torch.float64)`` on float64 inputs and ``solve(..., solve_dtype=
torch.float32)`` on the same inputs cast to float32; the table gives the mean distance between the two solutions'
joints (mm) beside the float64 solution's own root-aligned MPJPE against the ground truth (its error: the scale a
float32 difference must stay well below to be harmless). The first float32 call compiles the float32 kernels.

Usage::

    python benchmarks/bench_float32.py            # 32 bodies, sigma 0 / 1 / 2 / 4 px (~2 min on 2 cores, cold)
"""
from __future__ import annotations

import argparse

import torch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--sigmas", type=float, nargs="+", default=[0.0, 1.0, 2.0, 4.0])
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    from pliks_ref import BodyModel, solve
    from pliks_ref.rotations import random_rotations
    from pliks_ref.synth import make_scenes

    torch.set_grad_enabled(False)
    m = BodyModel.load(dtype=torch.float64)
    s = make_scenes(m, a.n, seed=a.seed)
    g = torch.Generator().manual_seed(a.seed + 1)
    R = random_rotations((a.n, 24), 10 * torch.pi / 180, generator=g, dtype=torch.float64) @ s.R_world
    noise = torch.randn(s.uv.shape, generator=g, dtype=torch.float64)
    gt = m(s.betas, s.pose, s.transl, pose_blendshapes=False).joints
    print("| preset | σ px | float32 − float64, joints mm | float64 MPJPE vs GT mm (root-aligned) |")
    print("|---|---|---|---|")
    for preset in ("robust", "dlt"):
        for sig in a.sigmas:
            uv = s.uv + sig * noise
            r64 = solve(m, uv, s.K_crop, R, preset=preset, check_front=False)
            r32 = solve(m, uv.float(), s.K_crop.float(), R.float(), preset=preset, solve_dtype=torch.float32,
                        check_front=False)
            d = 1000 * (r32.joints.double() - r64.joints).norm(dim=-1).mean()
            ra = lambda j: j - j[:, :1]  # noqa: E731
            e = 1000 * (ra(r64.joints) - ra(gt)).norm(dim=-1).mean()
            print(f"| {preset} | {sig:g} | {float(d):.3g} | {float(e):.3g} |", flush=True)


if __name__ == "__main__":
    main()
