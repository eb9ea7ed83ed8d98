"""``pliks-ref fit``'s outputs: parameters, meshes, an animation, and the overlay of the fit on the image plane."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..camera import project
from ..export import body_mesh, save_mesh, save_params
from ..export_anim import save_animated_glb, save_bvh
from ..multiview import project_views

__all__ = ["write_outputs", "overlay_figure", "project_fit"]


def project_fit(X: torch.Tensor, K: torch.Tensor, R_cam: torch.Tensor | None = None,
                t_cam: torch.Tensor | None = None) -> torch.Tensor:
    r"""Pixels of points ``X [B, n, 3]``: :func:`pliks_ref.camera.project` with ``K [B, 3, 3]`` (``[B, n, 2]``), or in
    every camera of a rig, :func:`pliks_ref.multiview.project_views` with ``K``, ``R_cam [B, C, 3, 3]``, ``t_cam [B, C,
    3]`` (``[B, C, n, 2]``)."""
    if R_cam is not None:
        return project_views(X, K, R_cam, t_cam)[0]
    return project(X, K[:, None])


def overlay_figure(inp, fit, points: torch.Tensor, max_panels: int = 8):
    """The input points (circles, coloured by confidence) and the fit's projection of them (crosses), over the
    fitted mesh's projected vertices (grey) and the image when one is given; one panel per body, frame or camera.

    Args:
        inp: the :class:`~pliks_ref.fit.inputs.FitInput`; fit: the solve's result; points: ``[B, n, 3]`` the fit's
            posed points (its vertices at the input's points); max_panels: at most this many panels.
    """
    import matplotlib.pyplot as plt

    rig = inp.mode == "rig"
    uv_fit = project_fit(points, inp.K, inp.R_cam, inp.t_cam)
    mesh = project_fit(fit.verts[:, ::7], inp.K, inp.R_cam, inp.t_cam)
    if rig:  # body 0 in every camera
        panels = [(0, c) for c in range(inp.uv.shape[1])][:max_panels]
    else:
        B = inp.uv.shape[0]
        panels = [(int(b), None) for b in np.unique(np.linspace(0, B - 1, min(B, max_panels)).round())]
    cols = min(len(panels), 4)
    rows = (len(panels) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.4 * rows), squeeze=False)
    image = None
    if inp.image is not None:
        import cv2

        image = cv2.cvtColor(cv2.imread(str(inp.image)), cv2.COLOR_BGR2RGB)
    for ax, (b, c) in zip(axes.flat, panels):
        sel = (lambda x: x[b, c]) if rig else (lambda x: x[b])  # noqa: E731
        if image is not None and (inp.mode == "frame" or inp.uv.shape[0] == 1):
            ax.imshow(image)
        m = sel(mesh).numpy()
        ax.scatter(m[:, 0], m[:, 1], s=1, c="0.7", lw=0)
        u = sel(inp.uv).numpy()
        wc = None if inp.w is None else sel(inp.w).numpy()
        edge = "tab:blue" if wc is None else plt.get_cmap("viridis")(wc / max(float(wc.max()), 1e-12))
        ax.scatter(u[:, 0], u[:, 1], s=14, facecolors="none", edgecolors=edge, lw=0.8, label="input")
        f = sel(uv_fit).numpy()
        ax.scatter(f[:, 0], f[:, 1], s=10, marker="x", c="tab:red", lw=0.8, label="fit")
        if inp.image_size is not None:
            ax.set_xlim(0, inp.image_size[0])
            ax.set_ylim(inp.image_size[1], 0)
        else:
            ax.invert_yaxis()
        ax.set_aspect("equal")
        ww = np.ones(len(u)) if wc is None else wc
        rms = float(np.sqrt((ww * ((f - u) ** 2).sum(-1)).sum() / max(ww.sum(), 1e-12)))
        what = f"camera {c}" if rig else ("frame" if inp.mode == "sequence" else "body") + f" {b}"
        ax.set_title(f"{what}: {rms:.2f} px RMS", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def write_outputs(out: Path, model, inp, fit, points: torch.Tensor, *, mesh_formats=("glb", "obj"),
                  frames: bool = False, overlay: bool = True, progress=None) -> list[Path]:
    """Write the parameters (``params.npz``, ``params.json``), the meshes, the sequence's ``motion.bvh`` and
    ``motion.glb``, and ``overlay.png`` into ``out``; returns the written paths.

    Meshes are in the viewers' frame (``frame="y_up"``: the camera frame turned 180 deg about x, so the person stands
    upright); the parameters stay in the solver's frame (the camera's; a rig's world frame), as their
    ``conventions`` entry says. A batch writes ``body_000.*`` .., a frame or a rig ``body.*``, a sequence its
    animation and, with ``frames``, ``frame_0000.*`` per frame.
    """
    out.mkdir(parents=True, exist_ok=True)
    written = []
    extra = {"mode": inp.mode, "reprojection_rms_px": fit.residuals[:, -1].detach().double().numpy(),
             "camera": inp.camera_note}
    K = inp.K if inp.mode != "rig" else None
    if inp.mode == "rig":
        extra.update(K_rig=inp.K[0].numpy(), R_cam=inp.R_cam[0].numpy(), t_cam=inp.t_cam[0].numpy())
    for suffix in (".npz", ".json"):
        written.append(save_params(out / f"params{suffix}", fit, model, K=K,
                                   fps=inp.fps if inp.mode == "sequence" else None, extra=extra))
    B = fit.verts.shape[0]
    if inp.mode == "sequence":
        written.append(save_bvh(out / "motion.bvh", model, fit, fps=inp.fps))
        written.append(save_animated_glb(out / "motion.glb", model, fit, fps=inp.fps))
    bodies = range(B) if inp.mode != "sequence" else (range(B) if frames else ())
    names = {"frame": "body", "rig": "body"}
    it = progress(bodies, desc="meshes") if progress is not None and len(bodies) > 8 else bodies
    for b in it:
        stem = names.get(inp.mode) if B == 1 and inp.mode in names else (
            f"frame_{b:04d}" if inp.mode == "sequence" else f"body_{b:03d}")
        mesh = body_mesh(model, fit, b, color_by="segment")
        for fmt in mesh_formats:
            written.append(save_mesh(out / f"{stem}.{fmt}", **mesh, frame="y_up"))
    if overlay:
        import matplotlib.pyplot as plt

        fig = overlay_figure(inp, fit, points)
        fig.savefig(out / "overlay.png", dpi=110)
        plt.close(fig)
        written.append(out / "overlay.png")
    return written
