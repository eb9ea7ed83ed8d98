"""``make demo``, part 3: image -> mesh with the shipped checkpoint on the sample images in ``data_samples/``.

The sample images (``data_samples/sample_images.npz``, written by ``tools/make_sample_images.py``; installed, the
package data: :func:`pliks_ref.resources.data_path`)
are rendered crops with their ground truth (the same generator as the training set, held-out
seeds, no jitter). The network predicts pixel-aligned vertices and confidences; ARE gives the
initial rotations; PLIKS solves pose, shape and translation with the crop's known intrinsics.
Prints the errors per image and writes ``outputs/demo_image_to_mesh.png`` (the PLIKS mesh rendered
over the input, and a 3D view next to the ground truth).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ..metrics import mpjpe, pa_mpjpe, pve
from ..resources import CHECKPOINTS, data_path

__all__ = ["SAMPLES_PATH", "CHECKPOINT_PATH", "CHECKPOINT_SHA256_PATH", "load_samples", "image_to_mesh", "run"]

# the installed package data, else the checkout's data_samples/ (pliks_ref.resources.data_path)
SAMPLES_PATH = data_path("sample_images.npz", required=False)
CHECKPOINT_PATH = data_path(CHECKPOINTS["small"], required=False)
#: the shipped checkpoint's sha256 (``sha256sum`` format), checked whenever it is loaded
#: (:func:`pliks_ref.learn.evaluate.load_checkpoint`); written by ``tools/ship_checkpoint.py``
CHECKPOINT_SHA256_PATH = data_path(CHECKPOINTS["small"] + ".sha256", required=False)


def load_samples(path: str | Path = SAMPLES_PATH) -> dict[str, torch.Tensor]:
    """The sample images and their ground truth as a batch (``allow_pickle=False``).

    Returns:
        dict ``image [k, 3, S, S]`` float in [0, 1], ``pose [k,24,3]``, ``betas [k,11]``, ``transl``, ``K``,
        ``joints``, ``K_full``, ``bbox_center``, ``bbox_size``, ``rotation`` (float32 tensors).
    """
    with np.load(path, allow_pickle=False) as z:
        d = {k: torch.from_numpy(np.asarray(z[k])) for k in z.files}
    d["image"] = d.pop("images").permute(0, 3, 1, 2).float() / 255.0  # [k, 3, S, S]
    return d


def image_to_mesh(net, model, batch: dict, size: int, w_beta: float, w_pose: float = 0.0, flip: bool = False,
                  w_joint: float = 0.0) -> dict:
    """Network -> ARE -> PLIKS (known K) on a batch; returns the stages and per-image errors (mm).

    ``flip``: the network's outputs averaged over the image and its mirror (:mod:`pliks_ref.learn.flip_test`);
    ``w_joint``: PLIKS's joint-consistency weight (:func:`pliks_ref.learn.pipeline.pliks_stage`).

    Returns:
        dict ``are`` / ``pliks`` (:class:`~pliks_ref.learn.pipeline.StageOutput`), ``net`` outputs, ``gt``
        (:func:`~pliks_ref.learn.pipeline.targets`), ``errors``: mode -> metric -> ``[k]``.
    """
    from ..learn.evaluate import predict
    from ..learn.pipeline import targets

    res = predict(net, model, batch, size, modes=("are", "known"), w_beta=w_beta, w_pose=w_pose, flip=flip,
                  w_joint=w_joint)
    gt = targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], size, net.vertex_ids)
    errors = {}
    for mode in ("are", "known"):
        s = res[mode]
        errors[mode] = {"mpjpe": mpjpe(s.joints, gt["joints"]), "pa_mpjpe": pa_mpjpe(s.joints, gt["joints"]),
                        "pve": pve(s.verts, gt["verts"], s.joints[:, 0], gt["joints"][:, 0]),
                        "root_mm": (s.joints[:, 0] - gt["joints"][:, 0]).norm(dim=-1) * 1000}
    return {"are": res["are"], "pliks": res["known"], "net": res["net"], "gt": gt, "errors": errors}


def _figure(model, batch, out, size, path: Path) -> Path:
    import matplotlib.pyplot as plt

    from ..learn.data.render import render_mesh
    from ..viz import draw_mesh

    k = batch["image"].shape[0]
    faces = model.faces.numpy()
    fig, axes = plt.subplots(3, k, figsize=(2.6 * k, 8.2), squeeze=False)
    flip = torch.tensor([1.0, -1.0, -1.0])  # camera (y down) -> display (y up)
    for i in range(k):
        img = (batch["image"][i].permute(1, 2, 0).numpy() * 255).astype(np.uint8)
        axes[0, i].imshow(img)
        uv = (out["net"]["uvd"][i, :, :2].numpy() + 1) * size / 2
        axes[0, i].scatter(uv[:, 0], uv[:, 1], s=1.5, c=out["net"]["w"][i].numpy(), cmap="viridis", vmin=0, vmax=1)
        axes[0, i].set_title("input + predicted uv\n(colour = w)", fontsize=8)
        v = out["pliks"].verts[i].double().numpy()
        col = np.tile([0.55, 0.75, 1.0], (v.shape[0], 1))
        over, mask, _ = render_mesh(v, faces, batch["K"][i].double().numpy(), (size, size), col, background=img,
                                    light_dir=(0.0, -0.3, -1.0))
        axes[1, i].imshow((0.45 * img + 0.55 * over).astype(np.uint8) if mask.any() else img)
        e = out["errors"]["known"]
        axes[1, i].set_title(f"PLIKS mesh: MPJPE {e['mpjpe'][i]:.0f} mm\n(ARE {out['errors']['are']['mpjpe'][i]:.0f})",
                             fontsize=8)
        gt_v = (out["gt"]["verts"][i] - out["gt"]["joints"][i, 0]) * flip
        pr_v = (out["pliks"].verts[i] - out["pliks"].joints[i, 0]) * flip
        draw_mesh(axes[2, i], gt_v, model.faces, azimuth=60, offset=(0, 0))
        draw_mesh(axes[2, i], pr_v, model.faces, vert_colors=np.tile([0.4, 0.65, 1.0], (gt_v.shape[0], 1)),
                  azimuth=60, offset=(1.1, 0))
        axes[2, i].set_title("3D, side view: GT | PLIKS", fontsize=8)
    for ax in axes.flat:
        ax.axis("off")
    fig.suptitle("image -> mesh with the shipped `small` checkpoint (network -> ARE -> PLIKS, known K)")
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path


def run(out_dir: str | Path = "outputs", ckpt: str | Path = CHECKPOINT_PATH,
        samples: str | Path = SAMPLES_PATH) -> tuple[Path | None, dict]:
    """Image -> mesh on the sample images; prints errors, writes the figure. Skips (returns None) without a checkpoint.

    Raises:
        CheckpointError: the checkpoint is corrupted (sha256 against :data:`CHECKPOINT_SHA256_PATH` for the shipped
            one), damaged or holds non-finite weights.
    """
    from ..learn.evaluate import inference_flip, inference_joint, inference_params, load_checkpoint

    ckpt, samples = Path(ckpt), Path(samples)
    if not ckpt.exists() or not samples.exists():
        print(f"image -> mesh: skipped ({ckpt if not ckpt.exists() else samples} not found)")
        return None, {}
    net, model, info = load_checkpoint(ckpt)
    size = info["config"]["image_size"]
    batch = load_samples(samples)
    out = image_to_mesh(net, model, batch, size, *inference_params(info), flip=inference_flip(info),
                        w_joint=inference_joint(info))
    print(f"image -> mesh on {batch['image'].shape[0]} sample images ({samples.name}), checkpoint {ckpt.name} "
          f"(config {info['config']['name']}, {info['epoch']} epochs):")
    print(f"  {'image':>5s} {'ARE MPJPE':>10s} {'PLIKS MPJPE':>12s} {'PA-MPJPE':>9s} {'PVE':>7s} {'root err':>9s}  (mm)")
    e_a, e_p = out["errors"]["are"], out["errors"]["known"]
    for i in range(batch["image"].shape[0]):
        print(f"  {i:5d} {e_a['mpjpe'][i]:10.1f} {e_p['mpjpe'][i]:12.1f} {e_p['pa_mpjpe'][i]:9.1f} "
              f"{e_p['pve'][i]:7.1f} {e_p['root_mm'][i]:9.1f}")
    print(f"  {'mean':>5s} {e_a['mpjpe'].mean():10.1f} {e_p['mpjpe'].mean():12.1f} {e_p['pa_mpjpe'].mean():9.1f} "
          f"{e_p['pve'].mean():7.1f} {e_p['root_mm'].mean():9.1f}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = _figure(model, batch, out, size, out_dir / "demo_image_to_mesh.png")
    print(f"wrote {path}")
    summary = {m: {k: float(v.mean()) for k, v in d.items()} for m, d in out["errors"].items()}
    return path, summary
