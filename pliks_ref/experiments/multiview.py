r"""Multi-view PLIKS on synthetic rigs: MPJPE and root error vs number of views under pixel noise.

Protocol. Bodies from :func:`pliks_ref.synth.make_scenes` (open model, ``"agora"`` preset, sampled poses and
shapes, no pose correctives); the scene's camera frame is the world frame (y down). Rigs, per scene:

* ``ring``: 4 cameras on a horizontal circle around the pelvis, radius uniform in 3-6 m, azimuths
  :math:`\phi_0 + k\,90°` (:math:`\phi_0` random), 0.3 m above the pelvis, looking at it; 1280x720 images,
  horizontal FOV 60°. Subsets: 1 view (camera 0: single-view PLIKS, the baseline row), 2 views (cameras 0
  and 1, 90° apart), 4 views.
* ``stereo``: two parallel cameras 0.3 m apart (baseline along the left camera's x axis), the left one on
  the same circle looking at the pelvis. Subsets: the left view alone, both.

The exact projections get i.i.d. Gaussian pixel noise :math:`\sigma` (per coordinate and view; the same
noise for every view subset of a rig). Robustness rows (``half``): in camera 0, the body's left half
(template :math:`x > 0`) is occluded, :math:`w = 0`. ``R_init``: the ground-truth world rotations each
turned by a random rotation of exactly 15° (``--init perturb``, default), or ARE at 7 m (the Table 2
protocol: exact crop-free :math:`(u, v, d)` lifted with a 7 m root depth) on every view, combined by
:func:`pliks_ref.multiview.are_init` (``--init are``: the view with the largest confidence, ``are-mean``:
the chordal mean), with the true betas. 3 passes, no regulariser (``--w-beta`` adds the shape prior),
``check_front`` off (a single-view fit that diverges shows in the errors instead of stopping the run).
Errors: MPJPE (24 joints, root-aligned), and the absolute root (pelvis) error split in camera 0's frame: x, y
in its image plane, z along its optical axis (depth).

``python -m pliks_ref.experiments.multiview --n 32 --seed 0`` prints the Markdown table.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import torch

from .. import multiview as mv
from ..camera import intrinsics_from_fov
from ..metrics import mpjpe
from ..rotations import random_rotations
from ..synth import make_scenes
from .common import are_init as are_single, load_model, machine_note, markdown_table

__all__ = ["ring_rig", "stereo_rig", "run", "main"]

IMAGE, FOV = (1280, 720), math.radians(60.0)


def ring_rig(target: torch.Tensor, C: int, radius: torch.Tensor, az0: torch.Tensor, height: float = 0.3):
    """``C`` cameras on a circle of ``radius [B]`` around ``target [B, 3]`` (world y down), looking at it.

    Returns ``(K [B, C, 3, 3], R_cam [B, C, 3, 3], t_cam [B, C, 3])``.
    """
    B, dt = target.shape[0], target.dtype
    az = az0[:, None] + torch.arange(C, dtype=dt) * (2 * math.pi / C)  # [B, C]
    off = torch.stack([radius[:, None] * torch.sin(az), torch.full_like(az, -height),
                       -radius[:, None] * torch.cos(az)], -1)  # [B, C, 3]
    R, t = mv.look_at(target[:, None] + off, target[:, None].expand(B, C, 3))
    K = intrinsics_from_fov(*IMAGE, FOV, dtype=dt).expand(B, C, 3, 3)
    return K, R, t


def stereo_rig(target: torch.Tensor, radius: torch.Tensor, az0: torch.Tensor, baseline: float = 0.3):
    """A parallel stereo pair: the left camera on the ring looking at ``target``, the right one ``baseline`` m
    along the left camera's x axis with the same orientation. Returns ``(K, R_cam, t_cam)`` with C = 2."""
    K, R, t = ring_rig(target, 1, radius, az0)
    centre_r = -(R[:, 0].transpose(-1, -2) @ t[:, 0, :, None])[..., 0] + baseline * R[:, 0, 0]  # [B, 3]
    t_r = -(R[:, 0] @ centre_r[..., None])[..., 0]
    return K.expand(-1, 2, 3, 3), R.expand(-1, 2, 3, 3), torch.stack([t[:, 0], t_r], 1)


def _init(model, s, K, R, t, init: str, g, w):
    """World ``R_init [B, 24, 3, 3]`` for one rig (module docstring)."""
    if init == "perturb":
        return random_rotations((len(s), 24), math.radians(15.0), generator=g) @ s.R_world
    Xc = torch.einsum("bcij,bnj->bcni", R, s.verts) + t[:, :, None]  # [B, C, N, 3] camera frames
    root_c = torch.einsum("bcij,bj->bci", R, s.joints[:, 0]) + t  # [B, C, 3]
    R_views = torch.stack([are_single(model, Xc[:, c], root_c[:, c], K[:, c], s.betas)
                           for c in range(R.shape[1])], 1)  # [B, C, 24, 3, 3] camera-frame ARE (GT betas, 7 m)
    return mv.are_init(R_views, R, w.sum(-1), "best" if init == "are" else "mean")


def run(n: int = 32, seed: int = 0, noise_px=(1.0, 2.0, 4.0), init: str = "perturb", iters: int = 3,
        w_beta: float = 0.0, model=None) -> dict:
    """MPJPE and root errors per (rig, views, occlusion, noise); returns ``{"rows", "config", "markdown"}``."""
    model = load_model() if model is None else model
    s = make_scenes(model, n, seed=seed, preset="agora")
    g = torch.Generator().manual_seed(seed + 1)
    root = s.joints[:, 0]
    radius = torch.rand(n, generator=g, dtype=root.dtype) * 3 + 3
    az0 = torch.rand(n, generator=g, dtype=root.dtype) * 2 * math.pi
    rigs = {"ring": ring_rig(root, 4, radius, az0), "stereo": stereo_rig(root, radius, az0)}
    subsets = [("ring", (0,), False), ("ring", (0, 1), False), ("ring", (0, 1, 2, 3), False),
               ("stereo", (0,), False), ("stereo", (0, 1), False),
               ("ring", (0, 1), True), ("ring", (0, 1, 2, 3), True), ("stereo", (0, 1), True)]
    left = model.v_template[:, 0] > 0  # [N] the body's left half
    rows = []
    for sigma in noise_px:
        noisy = {}
        for name, (K, R, t) in rigs.items():
            uv, _ = mv.project_views(s.verts, K, R, t)  # [B, C, N, 2]
            gn = torch.Generator().manual_seed(seed + 100 + int(10 * sigma))
            noisy[name] = uv + sigma * torch.randn(uv.shape, generator=gn, dtype=uv.dtype)
        for name, views, half in subsets:
            K, R, t = (x[:, list(views)] for x in rigs[name])
            uv = noisy[name][:, list(views)]
            w = torch.ones(uv.shape[:3], dtype=uv.dtype)
            if half:
                w[:, 0, left] = 0.0
            gi = torch.Generator().manual_seed(seed + 7)  # the same R_init for every row
            R0 = _init(model, s, K, R, t, init, gi, w)
            t0 = time.perf_counter()
            r = mv.solve(model, uv, K, R, t, R0, w=w if half else None, iters=iters, w_beta=w_beta,
                         check_front=False)  # a single-view fit that diverges is counted, not raised
            wall = time.perf_counter() - t0
            d = (R[:, 0] @ (r.joints[:, 0] - root)[..., None])[..., 0].abs() * 1000  # [B, 3] mm, camera 0's frame
            rows.append(dict(rig=name, views=len(views), half=("view 0: left half w = 0" if half else "–"),
                             noise_px=sigma, mpjpe=mpjpe(r.joints, s.joints).mean().item(),
                             root_x=d[:, 0].mean().item(), root_y=d[:, 1].mean().item(),
                             root_z=d[:, 2].mean().item(), root=(r.joints[:, 0] - root).norm(dim=-1).mean().item()
                             * 1000, ms_per_body=wall / n * 1000))
    cols = ["rig", "views", "half", "noise_px", "mpjpe", "root_x", "root_y", "root_z", "root", "ms_per_body"]
    md = (f"Multi-view PLIKS: n = {n} scenes, seed {seed}, R_init = {init}, {iters} passes, w_beta = {w_beta:g}; "
          f"errors in mm "
          f"(mpjpe root-aligned; root_x/y/z = |root error| in camera 0's frame, z = its depth axis; root = norm). "
          f"The 1-view rows are single-view PLIKS (the baseline). {machine_note()}\n\n" + markdown_table(rows, cols))
    return {"rows": rows, "config": dict(n=n, seed=seed, noise_px=list(noise_px), init=init, iters=iters,
                                            w_beta=w_beta),
            "markdown": md}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pliks_ref.experiments.multiview", description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=32, help="scenes (default 32)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--init", choices=("perturb", "are", "are-mean"), default="perturb")
    p.add_argument("--noise", type=float, nargs="+", default=[1.0, 2.0, 4.0], help="pixel noise sigmas")
    p.add_argument("--w-beta", type=float, default=0.0, help="shape regulariser weight (default 0)")
    args = p.parse_args(argv)
    if args.n < 1:
        p.error("--n must be >= 1")
    t0 = time.perf_counter()
    res = run(n=args.n, seed=args.seed, noise_px=tuple(args.noise), init=args.init, w_beta=args.w_beta)
    print(res["markdown"], f"\n\n({time.perf_counter() - t0:.0f} s wall)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
