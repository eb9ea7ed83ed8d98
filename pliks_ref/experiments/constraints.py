r"""Experiment 4, appendix Sec. 3.2 ("Inference Modification"): dynamic (kid) shape and the translation constraint.

**Dynamic shape.** Children (the open model with its kid direction, ``num_betas=11``; kid factor
uniform in [0, 1], betas N(0, 1)) seen under narrow-FOV cameras; PLIKS gets their crop
projections and an ARE init (7 m, zero betas: the shape is unknown) and solves with (a) the adult
basis (10 betas, the model the network was trained with) or (b) the kid basis (11 betas: only
the shape block of the system changes, the paper's "only modification"). ``passes`` passes.

**Translation constraint.** The same children, with vertex noise (uniform ±a per coordinate of the
3D vertices, as in :mod:`.regulariser`) and λ_β = ``w_beta``, solved with the kid basis; the
root depth is tied to a nearby adult's, :math:`z_{prior} = z_{child} + \delta`,
:math:`\delta \sim U(-0.3, 0.3)` m (the adult stands close), by the row
:math:`\sqrt{\omega_t}(z_{root} - z_{prior})` (:func:`pliks_ref.pliks.solve`'s ``w_depth``,
``depth_target="joint"``). Reported: the root-depth error, MPJPE and the kid-factor error for a
sweep of λ_t. As for λ_β, our λ_t is relative to image rows in metres x crop pixels.
"""
from __future__ import annotations

import torch

from ..synth import make_scenes
from .common import pliks_solve as solve, are_init, errors, load_model, machine_note, markdown_table, uniform_noise

W_DEPTH = (0.0, 1e3, 1e4, 3e4, 1e5, 1e6, 1e8)


def _project(verts, K):
    return (K[:, None, :2] @ verts[..., None])[..., 0] / verts[..., 2:]  # [B, N, 2]


def run(n: int = 32, seed: int = 0, passes: int = 3, noise_mm=(0, 10, 20), w_beta: float = 3e4,
        w_depth=W_DEPTH, adult_offset_m: float = 0.3, shape: bool = True) -> dict:
    """Both constraint experiments; returns ``{"shape_rows", "depth_rows", "config", "markdown"}``
    (``shape=False``: the translation constraint only, ``shape_rows`` empty)."""
    kid_model, adult_model = load_model(11), load_model(10)
    s = make_scenes(kid_model, n, seed=seed, preset="narrow")
    alpha = s.betas[:, -1]
    g = torch.Generator().manual_seed(seed + 7)
    z_adult = s.joints[:, 0, 2] + (torch.rand(n, generator=g, dtype=s.verts.dtype) * 2 - 1) * adult_offset_m
    shape_rows, depth_rows = [], []
    for a in noise_mm:
        noisy = s.verts + uniform_noise(s.verts.shape, a / 1000, seed + 200 + a) if a else s.verts
        uv = _project(noisy, s.K_crop)
        R0 = are_init(adult_model, noisy, s.joints[:, 0], s.K_crop, None, 7.0)
        wb = 0.0 if a == 0 else w_beta
        for basis, m in (("adult (10 betas)", adult_model), ("kid (11 betas)", kid_model)) if shape else ():
            r = solve(m, uv, s.K_crop, R0, iters=passes, w_beta=wb)
            e = errors(m, r.verts, r.joints, s.verts, s.joints)
            dz = (r.joints[:, 0, 2] - s.joints[:, 0, 2]).abs().mean().item() * 1000
            kid_err = (r.betas[:, -1] - alpha).abs().mean().item() if m.kid else float("nan")
            shape_rows.append(dict(noise_mm=a, w_beta=wb, basis=basis, mpjpe=e["mpjpe"], pve=e["pve"],
                                   mrpe=e["mrpe"], depth_err_mm=dz, kid_factor_err=kid_err))
        for wd in w_depth:
            r = solve(kid_model, uv, s.K_crop, R0, iters=passes, w_beta=wb, w_depth=wd, depth_prior=z_adult)
            e = errors(kid_model, r.verts, r.joints, s.verts, s.joints)
            dz = (r.joints[:, 0, 2] - s.joints[:, 0, 2]).abs().mean().item() * 1000
            depth_rows.append(dict(noise_mm=a, w_beta=wb, w_depth=wd, depth_err_mm=dz, mpjpe=e["mpjpe"], pve=e["pve"],
                                   kid_factor_err=(r.betas[:, -1] - alpha).abs().mean().item()))
    prior_err = (z_adult - s.joints[:, 0, 2]).abs().mean().item() * 1000
    md = (f"Constraints at inference: {n} children (kid factor U[0, 1], mean {alpha.mean().item():.2f}), "
          f"narrow preset, "
          f"seed {seed}, {passes} PLIKS passes from ARE at 7 m (zero betas); noise uniform ±a mm on the 3D vertices; "
          f"λ_β = 0 without noise, {w_beta:g} with. Machine: {machine_note()}.\n\n"
          + ("**Dynamic shape** (adult basis vs kid basis):\n\n" + markdown_table(shape_rows) + "\n\n" if shape else "")
          + f"**Translation constraint** (kid basis; depth prior = a nearby adult's root depth, "
          f"mean |z_prior − z| = "
          f"{prior_err:.0f} mm):\n\n" + markdown_table(depth_rows))
    return {"shape_rows": shape_rows, "depth_rows": depth_rows, "prior_err_mm": prior_err,
            "config": dict(n=n, seed=seed, passes=passes, noise_mm=list(noise_mm), w_beta=w_beta,
                           w_depth=list(w_depth), adult_offset_m=adult_offset_m), "markdown": md}


def plot(result: dict, axes=None):
    """Left: MPJPE and depth error, adult vs kid basis. Right: root-depth error vs λ_t per noise level."""
    import matplotlib.pyplot as plt
    import numpy as np

    if axes is None:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    noise = result["config"]["noise_mm"]
    x = np.arange(len(noise))
    for i, basis in enumerate(("adult (10 betas)", "kid (11 betas)")):
        rr = [r for r in result["shape_rows"] if r["basis"] == basis]
        axes[0].bar(x + 0.2 * (2 * i - 1), [max(r["depth_err_mm"], 1e-4) for r in rr], 0.4, label=basis)
    axes[0].set_yscale("log")
    axes[0].set_xticks(x, [f"±{a} mm noise" for a in noise])
    axes[0].set_ylabel("root depth error (mm)")
    axes[0].set_title("children: adult vs kid shape basis")
    axes[0].legend(fontsize=9, title="shape basis", title_fontsize=9)
    for a in noise:
        rr = [r for r in result["depth_rows"] if r["noise_mm"] == a]
        ws = [max(r["w_depth"], 1e2) for r in rr]
        axes[1].loglog(ws, [max(r["depth_err_mm"], 1e-4) for r in rr], "o-", label=f"vertex noise ±{a} mm")
    axes[1].axhline(result["prior_err_mm"], color="k", ls=":", lw=1, label="the prior's own error |z_adult − z_child|")
    axes[1].set_xlabel("depth-row weight λ_t (leftmost point: λ_t = 0)")
    axes[1].set_ylabel("root depth error (mm)")
    axes[1].set_title("translation constraint (kid basis)")
    axes[1].legend(fontsize=9)
    axes[0].grid(True, axis="y", which="major", alpha=0.3)
    axes[1].grid(True, which="both", alpha=0.3)
    axes[0].figure.tight_layout()
    return axes[0].figure
