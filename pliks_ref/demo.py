"""``make demo``: load the embedded open body model, pose and shape it, print a summary, save a figure."""
from __future__ import annotations

from pathlib import Path

import torch

from .body_model import BodyModel
from .poses import named_poses
from .viz import draw_mesh, segment_colors

DEMO_POSES = ("t_pose", "a_pose", "walk", "sit", "wave", "squat")


def body_height(verts: torch.Tensor) -> torch.Tensor:
    """``[B]`` height (extent along Y, metres) of rest-pose meshes ``[B, N, 3]``."""
    return verts[..., 1].amax(-1) - verts[..., 1].amin(-1)


def run(model_path: str | None = None, out_dir: str = "outputs") -> Path:
    """Pose the model in :data:`DEMO_POSES` with a few shapes; print a summary and write ``demo_body_model.png``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = BodyModel.load(model_path, num_betas=11 if model_path is None else 10)
    print(f"model: {model.source}")
    print(f"  vertices {model.num_verts}, faces {model.faces.shape[0]}, joints {model.num_joints}, "
          f"betas {model.num_betas}{' (last = kid direction)' if model.kid else ''}")
    shapes = {"mean": torch.zeros(model.num_betas), "beta1=+2": torch.zeros(model.num_betas),
              "beta1=-2": torch.zeros(model.num_betas)}
    shapes["beta1=+2"][0], shapes["beta1=-2"][0] = 2.0, -2.0
    if model.kid:
        shapes["kid (alpha=1)"] = torch.zeros(model.num_betas)
        shapes["kid (alpha=1)"][-1] = 1.0
    betas = torch.stack(list(shapes.values()))
    heights = body_height(model(betas=betas).verts)
    for name, h in zip(shapes, heights):
        print(f"  height {name:>14}: {h.item():.3f} m")

    poses = named_poses(DEMO_POSES)
    posed = model(betas=torch.zeros(len(DEMO_POSES), model.num_betas), pose=poses)
    colors = segment_colors()[model.segments.numpy()]
    fig, axes = plt.subplots(2, 1, figsize=(16, 8))
    for i, name in enumerate(DEMO_POSES):
        draw_mesh(axes[0], posed.verts[i], model.faces, vert_colors=colors, azimuth=25, offset=(1.9 * i, 0))
        axes[0].text(1.9 * i, 1.2, name, ha="center")
    rest = model(betas=betas).verts
    for i, name in enumerate(shapes):
        draw_mesh(axes[1], rest[i], model.faces, azimuth=0, offset=(1.9 * i, 0))
        axes[1].text(1.9 * i, 1.2, f"{name}\n{heights[i]:.2f} m", ha="center")
    for ax in axes:
        ax.axis("off")
    fig.suptitle("pliks_ref open body model: sample poses (segments coloured) and shapes")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "demo_body_model.png"
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    print(f"wrote {path}")
    return path
