r"""Experiment 3, appendix Fig. 1 ("Focal Length", appendix Sec. 2.2): PLIKS with an assumed focal length instead of the true one.

Protocol: the Table 2 inputs (GT crop pixels ``uv``, GT root-relative depths, ARE at 7 m with GT
betas) but the crop intrinsics built from an *assumed* full-image focal :math:`f_a` (principal
point and box unchanged: the pixels are what was observed): :math:`\hat K_a = H K(f_a)`. ARE lifts
with :math:`\hat K_a`, PLIKS solves with it (``passes`` passes, converged by default, so what is
left is the focal error alone). Assumed focals: ratios :math:`f_a / f` of the true focal, and three
fixed guesses per image, :math:`f = \sqrt{W^2 + H^2}` (the common "diagonal" default) and
1000 px / 5000 px. Sets: narrow (3DPW-like, ~50° FOV, 1920x1080) and wide (MPI-INF-3DHP-like,
66–90°, 2048x2048). Errors: MPJPE (root-aligned, the body's articulation and size) and MRPE
(absolute root position, mostly depth).
"""
from __future__ import annotations

import math

import torch

from ..camera import crop_intrinsics
from ..synth import make_scenes
from .common import pliks_solve as solve, are_init, errors, load_model, machine_note, markdown_table

RATIOS = (0.5, 0.67, 0.8, 0.9, 1.0, 1.12, 1.25, 1.5, 2.0)
FIXED = ("diag", 1000.0, 5000.0)


def assumed_crop_K(s, focal: torch.Tensor) -> torch.Tensor:
    """Crop intrinsics ``[B, 3, 3]`` of scenes ``s`` if the full-image focal were ``focal`` ``[B]`` (px)."""
    K = s.K.clone()
    K[:, 0, 0] = focal
    K[:, 1, 1] = focal
    return crop_intrinsics(K, s.bbox_center, s.bbox_size, s.crop_size)


def run(n: int = 32, seed: int = 0, presets=("narrow", "wide"), ratios=RATIOS, fixed=FIXED, passes: int = 3) -> dict:
    """MPJPE / PVE / MRPE per (set, assumed focal); returns ``{"rows", "config", "markdown"}``."""
    model = load_model()
    rows = []
    for preset in presets:
        s = make_scenes(model, n, seed=seed, preset=preset)
        f_true = s.K[:, 0, 0]
        W, H = s.image_size
        fovs = 2 * torch.atan(W / 2 / f_true) * 180 / math.pi
        cases = [(f"{r:g} f", f_true * r) for r in ratios]
        for f in fixed:
            val = math.hypot(W, H) if f == "diag" else float(f)
            cases.append((f"√(W²+H²) = {val:.0f} px" if f == "diag" else f"{val:.0f} px",
                          torch.full_like(f_true, val)))
        for name, fa in cases:
            Ka = assumed_crop_K(s, fa)
            R0 = are_init(model, s.verts, s.joints[:, 0], s.K_crop, s.betas, 7.0, K_lift=Ka)
            r = solve(model, s.uv, Ka, R0, iters=passes)
            e = errors(model, r.verts, r.joints, s.verts, s.joints)
            dz = ((r.joints[:, 0, 2] - s.joints[:, 0, 2]) / s.joints[:, 0, 2]).mean().item() * 100
            rows.append(dict(set=preset, assumed=name, ratio=(fa / f_true).mean().item(), mpjpe=e["mpjpe"],
                             pve=e["pve"], mrpe=e["mrpe"], depth_bias_pct=dz,
                             hfov_deg=f"{fovs.min().item():.0f}–{fovs.max().item():.0f}"))
    cols = ["set", "hfov_deg", "assumed", "ratio", "mpjpe", "pve", "mrpe", "depth_bias_pct"]
    md = (f"Focal length: n = {n} per set, seed {seed}, {passes} PLIKS passes from ARE at 7 m, the crop K built "
          f"from the assumed focal; ratio = mean f_assumed / f_true; depth_bias_pct = mean signed root-depth error "
          f"(% of the true depth). Machine: {machine_note()}.\n\n" + markdown_table(rows, cols))
    return {"rows": rows, "config": dict(n=n, seed=seed, presets=list(presets), ratios=list(ratios),
                                         fixed=[str(f) for f in fixed], passes=passes), "markdown": md}


def plot(result: dict, axes=None):
    """MPJPE and MRPE vs f_assumed / f_true (log y), one curve per set; the fixed-focal guesses as open markers."""
    import matplotlib.pyplot as plt

    if axes is None:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    nr = len(result["config"]["ratios"])
    for preset in result["config"]["presets"]:
        rr = [r for r in result["rows"] if r["set"] == preset]
        for ax, key in zip(axes, ("mpjpe", "mrpe")):
            line, = ax.semilogy([r["ratio"] for r in rr[:nr]], [max(r[key], 1e-6) for r in rr[:nr]], "o-",
                                label=f"{preset} set ({rr[0]['hfov_deg']}° FOV)")
            for r, m in zip(rr[nr:], "sD^v"):
                ax.semilogy(r["ratio"], max(r[key], 1e-6), m, color=line.get_color(), mfc="none", ms=9,
                            label=f"{preset}: fixed {r['assumed']}")
    for ax, key in zip(axes, ("MPJPE (mm, root-aligned)", "root position error MRPE (mm)")):
        ax.set_xlabel("assumed focal / true focal")
        ax.set_xticks([0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0])
        ax.axvline(1.0, color="k", lw=0.6, ls=":")
        ax.set_ylabel(key)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("root-relative error")
    axes[1].set_title("absolute position (depth scales with the focal)")
    axes[0].figure.tight_layout()
    return axes[0].figure
