"""``make demo``, parts 1 and 2: the embedded open body model, then ARE + PLIKS on synthetic scenes.

Part 1 poses and shapes the model and writes ``outputs/demo_body_model.png``. Part 2 generates
AGORA-like scenes (wide FOV, off-centre people), gives ARE the back-projected 2D vertices at a
fixed root depth (the paper's Table 2 protocol, no network yet), runs PLIKS for four passes
from ARE's rotations, prints the errors per pass and writes ``outputs/demo_pliks.png``. Part 3 is
:mod:`pliks_ref.demo.network`; :func:`pliks_ref.demo.run` runs all three.
"""
from __future__ import annotations

from pathlib import Path

import torch

from ..are import estimate_rotations
from ..body_model import BodyModel
from ..camera import backproject, project
from ..metrics import mpjpe, pve
from ..pliks import solve
from ..poses import named_poses
from ..synth import make_scenes
from ..viz import draw_mesh, segment_colors

__all__ = ["DEMO_POSES", "body_height", "body_model_figure", "pliks_figure"]

DEMO_POSES = ("t_pose", "a_pose", "walk", "sit", "wave", "squat")


def body_height(verts: torch.Tensor) -> torch.Tensor:
    """``[B]`` height (extent along Y, metres) of rest-pose meshes ``[B, N, 3]``."""
    return verts[..., 1].amax(-1) - verts[..., 1].amin(-1)


def body_model_figure(model: BodyModel, out: Path) -> Path:
    import matplotlib.pyplot as plt

    print(f"model: {model.source}")
    print(f"  vertices {model.num_verts}, faces {model.faces.shape[0]}, joints {model.num_joints}, "
          f"betas {model.num_betas}{' (last = kid direction)' if model.kid else ''}")
    shapes = {"mean": 0.0, "beta1=-2": -2.0, "beta1=+2": 2.0}
    betas = torch.zeros(len(shapes) + int(model.kid), model.num_betas)
    for i, v in enumerate(shapes.values()):
        betas[i, 0] = v
    names = list(shapes)
    if model.kid:
        betas[-1, -1] = 1.0
        names.append("kid (alpha=1)")
    rest = model(betas=betas).verts
    heights = body_height(rest)
    for name, h in zip(names, heights):
        print(f"  height {name:>14}: {h.item():.3f} m")
    posed = model(betas=torch.zeros(len(DEMO_POSES), model.num_betas), pose=named_poses(DEMO_POSES))
    colors = segment_colors()[model.segments.numpy()]
    fig, axes = plt.subplots(2, 1, figsize=(16, 8))
    for i, name in enumerate(DEMO_POSES):
        draw_mesh(axes[0], posed.verts[i], model.faces, vert_colors=colors, azimuth=25, offset=(1.9 * i, 0))
        axes[0].text(1.9 * i, 1.1, name, ha="center")
    for i, name in enumerate(names):
        draw_mesh(axes[1], rest[i], model.faces, offset=(2.2 * i, 0))
        axes[1].text(2.2 * i, 1.2, f"{name}\n{heights[i]:.2f} m", ha="center")
    for ax in axes:
        ax.axis("off")
    fig.suptitle("pliks_ref open body model: sample poses (24 segments coloured) and shapes")
    path = out / "demo_body_model.png"
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {path}")
    return path


def pliks_figure(model: BodyModel, out: Path, n: int = 4, seed: int = 0) -> tuple[Path, dict]:
    import matplotlib.pyplot as plt

    m64 = BodyModel.load(model.source, dtype=torch.float64)
    s = make_scenes(m64, n, seed=seed, preset="agora")
    # ARE from the 2D projections and root-relative depths (what the network predicts), back-projected
    # with the root at a fixed depth of 7 m instead of the true one (the paper's Table 2 protocol)
    d = s.verts[..., 2:] - s.joints[:, None, 0, 2:]  # [n, N, 1] root-relative depth
    uvd = torch.cat([s.uv, d], -1)
    X = backproject(uvd, s.K_crop, 7.0)
    R0 = estimate_rotations(m64, X, s.betas)
    rows = [("ARE (7 m, GT betas)", None)]
    results = []
    for iters in (1, 2, 3, 4):
        results.append(solve(m64, s.uv, s.K_crop, R0, iters=iters))
        rows.append((f"PLIKS, {iters} pass{'es' if iters > 1 else ''}", results[-1]))
    are_out = m64(betas=s.betas, pose=_relative(R0, m64.parents), pose_blendshapes=False)
    print(f"ARE + PLIKS on {n} AGORA-like scenes (1280x720, FOV 60-90 deg, off-centre, 2-8 m), exact (u, v, d):")
    table = {}
    print(f"  {'':24s} {'MPJPE':>9s} {'PVE':>9s} {'MRPE':>9s}   (mm; MPJPE/PVE root-aligned, MRPE = root position)")
    for name, r in rows:
        o = are_out if r is None else r
        e = (mpjpe(o.joints, s.joints).mean(), pve(o.verts, s.verts, o.joints[:, 0], s.joints[:, 0]).mean(),
             (o.joints[:, 0] - s.joints[:, 0]).norm(dim=-1).mean() * 1000 if r is not None else float("nan"))
        print(f"  {name:24s} {e[0]:9.4f} {e[1]:9.4f} {e[2]:9.4f}")
        table[name] = {"mpjpe": float(e[0]), "pve": float(e[1]), "mrpe": float(e[2])}
    from ..export import body_mesh, save_mesh
    glb = save_mesh(out / "demo_pliks.glb", **body_mesh(m64, results[-1], 0, color_by="segment"), frame="y_up")
    print(f"  scene 0's fitted body (4 passes) as a mesh that Blender, MeshLab or a web viewer opens: {glb}")
    import matplotlib.cm as cm

    fig = plt.figure(figsize=(4 * n, 8))
    for i in range(n):
        ax = fig.add_subplot(2, n, i + 1)
        ax.scatter(s.uv_full[i, ::5, 0], s.uv_full[i, ::5, 1], s=0.5, c="k")
        ax.set_xlim(0, s.image_size[0]); ax.set_ylim(s.image_size[1], 0); ax.set_aspect("equal")
        ax.set_title(f"input: 2D vertices, scene {i}\n(root at {s.joints[i, 0, 2]:.1f} m)", fontsize=9)
    flip = torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)  # camera (y down) -> display (y up)
    shown = [("ARE init", are_out)] + [(f"PLIKS {k} pass{'es' if k > 1 else ''}", r) for k, r in zip((1, 2, 3), results)]
    ax = fig.add_subplot(2, 1, 2)
    for j, (name, o) in enumerate(shown):
        err = ((o.verts[0] - o.joints[0, 0]) - (s.verts[0] - s.joints[0, 0])).norm(dim=-1) * 1000  # [N] mm
        v = (o.verts[0] - o.joints[0, 0]) * flip
        draw_mesh(ax, v, m64.faces, vert_colors=cm.viridis((err / 30.0).clamp(0, 1).numpy())[:, :3],
                  offset=(2.0 * j, 0))
        ax.text(2.0 * j, 1.2, f"{name}\nmean {err.mean():.3g} mm", ha="center")
    ax.axis("off")
    fig.colorbar(cm.ScalarMappable(norm=plt.Normalize(0, 30), cmap="viridis"), ax=ax, shrink=0.6,
                 label="per-vertex error, root-aligned (mm)")
    fig.suptitle("ARE + PLIKS on AGORA-like frames: the fit of scene 0 per pass")
    path = out / "demo_pliks.png"
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {path}")
    return path, table


def _relative(R_world: torch.Tensor, parents) -> torch.Tensor:
    from ..are import world_to_relative
    return world_to_relative(R_world, parents)

