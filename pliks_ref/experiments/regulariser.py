r"""Experiment 2, appendix Table 1 ("Regularizer", appendix Sec. 2.1): the shape regulariser :math:`\omega_\beta` under vertex noise.

Protocol: the Table 2 protocol (:mod:`.table2`) on the narrow (3DPW-like) set, with i.i.d. noise
uniform in :math:`\pm a` (a = 10, 20, 30 mm) added to every coordinate of the GT 3D vertices
*before* they become the network targets: PLIKS sees the noisy vertices' crop projections, ARE
their ``(u, v, d)`` lifted at 7 m (with the GT betas). One PLIKS pass (the paper's), betas start
at 0, prior 0, for a sweep of :math:`\omega_\beta`.

**Scale of ω.** Our rows are :math:`\sqrt{\omega_\beta}\,\beta` next to 2n = 13,780 image rows in
metres x crop pixels (:mod:`pliks_ref.pliks`), so ω is not the paper's number. To compare,
each row also gives :math:`\kappa = \omega_\beta / \overline{\mathrm{diag}}(A_\beta^\top A_\beta)`,
the regulariser's curvature relative to the data term's mean curvature along one beta
(:math:`\kappa = 1`: prior and data pull equally on an average beta).
"""
from __future__ import annotations


from ..pliks import build_system
from ..synth import make_scenes
from .common import pliks_solve as solve, are_init, errors, load_model, machine_note, markdown_table, uniform_noise

PAPER = {2.0: (17.3, 22.6, 34.9), 1.0: (18.4, 37.3, 64.0), 0.1: (122.0, 254.0, 322.1)}
WEIGHTS = (0.0, 1e2, 1e3, 1e4, 3e4, 1e5, 1e6, 1e7)


def data_curvature(model, s, R0) -> float:
    """Mean diagonal of :math:`A_\\beta^\\top A_\\beta` (the 10 beta columns of the image rows), over the batch."""
    A, _ = build_system(model, s.uv, s.K_crop, R0)
    Ab = A[:, :, 72:72 + model.num_betas]  # [B, 2n, nb]
    return (Ab ** 2).sum(1).mean().item()


def run(n: int = 32, seed: int = 0, preset: str = "narrow", weights=WEIGHTS, noise_mm=(10, 20, 30),
        passes: int = 1) -> dict:
    """MPJPE / PVE / MRPE and the shape error for every (λ_β, noise); returns ``{"rows", "config", "markdown"}``."""
    model = load_model()
    s0 = make_scenes(model, n, seed=seed, preset=preset)
    rows = []
    for a in noise_mm:
        noisy = s0.verts + uniform_noise(s0.verts.shape, a / 1000, seed + 100 + a)
        s = s0.subset(slice(None))
        s.uv = (s.K_crop[:, None, :2] @ noisy[..., None])[..., 0] / noisy[..., 2:]  # [B, N, 2] crop pixels
        R0 = are_init(model, noisy, s0.joints[:, 0], s0.K_crop, s0.betas, 7.0)
        curv = data_curvature(model, s, R0)
        for w in weights:
            r = solve(model, s.uv, s.K_crop, R0, iters=passes, w_beta=w)
            e = errors(model, r.verts, r.joints, s0.verts, s0.joints)
            rows.append(dict(noise_mm=a, w_beta=w, kappa=w / curv, mpjpe=e["mpjpe"], pve=e["pve"], mrpe=e["mrpe"],
                             beta_rmse=(r.betas - s0.betas).pow(2).mean().sqrt().item(),
                             beta_norm=r.betas.norm(dim=-1).mean().item()))
    # the paper's rows, beside ours
    for w, vals in PAPER.items():
        for a, v in zip((10, 20, 30), vals):
            rows.append(dict(noise_mm=a, w_beta=f"paper {w}", kappa=float("nan"), mpjpe=v))
    cols = ["noise_mm", "w_beta", "kappa", "mpjpe", "pve", "mrpe", "beta_rmse", "beta_norm"]
    md = (f"Regulariser under noise: preset {preset}, n = {n}, seed {seed}, {passes} PLIKS pass(es) from ARE at 7 m; "
          f"noise uniform ±a per coordinate of the 3D vertices; mean GT |β| = "
          f"{s0.betas.norm(dim=-1).mean().item():.2f}. Machine: {machine_note()}.\n\n" + markdown_table(rows, cols))
    return {"rows": rows, "config": dict(n=n, seed=seed, preset=preset, weights=list(weights),
                                         noise_mm=list(noise_mm), passes=passes), "markdown": md}


def plot(result: dict, axes=None):
    """MPJPE and shape error vs κ, one curve per noise level (the paper's three ω as horizontal ticks)."""
    import matplotlib.pyplot as plt

    if axes is None:
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    ours = [r for r in result["rows"] if not isinstance(r["w_beta"], str)]
    for a in result["config"]["noise_mm"]:
        rr = [r for r in ours if r["noise_mm"] == a and r["w_beta"] > 0]
        k = [r["kappa"] for r in rr]
        l0, = axes[0].loglog(k, [r["mpjpe"] for r in rr], "o-", label=f"±{a} mm")
        z = [r for r in ours if r["noise_mm"] == a and r["w_beta"] == 0]
        if z:
            axes[0].axhline(z[0]["mpjpe"], color=l0.get_color(), ls=":", lw=1)
        axes[1].semilogx(k, [r["beta_rmse"] for r in rr], "o-", label=f"±{a} mm")
    axes[0].set_xlabel(r"$\kappa = \omega_\beta$ / data curvature")
    axes[0].set_ylabel("MPJPE (mm)")
    axes[0].set_title("dotted: λ_β = 0")
    axes[1].set_xlabel(r"$\kappa$")
    axes[1].set_ylabel("β RMSE")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].figure.tight_layout()
    return axes[0].figure
