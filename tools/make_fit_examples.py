"""Write the example inputs of ``pliks-ref fit`` into ``data_samples/fit_examples/`` (seeded synthetic bodies).

One file per job the command knows, each in the documented schema (``python -m pliks_ref fit --schema``):

* ``frame.npz``: one body in a 1280x720 wide-FOV frame, every 10th vertex, 1 px noise, root-relative depth (2 cm
  noise), the camera's K;
* ``batch.npz``: 8 bodies in their 224 px crops, every 10th vertex, 1 px noise, per-body K, no depth (the heading
  search starts them);
* ``sequence.npz``: 60 frames (30 fps) of one person walking, every 10th vertex, 1 px noise, depth;
* ``rig.npz``: one body seen by a ring of 4 calibrated cameras, every 10th vertex, 1 px noise, depth per view;
* ``coco17.json`` + ``coco17.png``: the 17 COCO keypoints of the first sample image's body (the image is
  ``data_samples/sample_images.npz``'s first, 128 px), 0.5 px noise, its crop's K.

``truth.npz`` holds the ground truth (camera-frame joints per example, ``<name>_joints``; a rig's in the world
frame) and the zero-pose oracle's joints (``<name>_oracle``) for the tests and ``experiments fit_examples``.
Run from the repository root: ``.venv/bin/python tools/make_fit_examples.py``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import torch

from pliks_ref import BodyModel
from pliks_ref import multiview as mv
from pliks_ref.camera import intrinsics_from_fov
from pliks_ref.keypoints import keypoint_ids, project_keypoints
from pliks_ref.learn.evaluate import zero_pose_oracle
from pliks_ref.synth import make_scenes, make_sequence

OUT = Path(__file__).resolve().parent.parent / "data_samples" / "fit_examples"


def _oracle(model, pose, betas, transl) -> np.ndarray:
    """Joints of the zero-pose oracle (:func:`pliks_ref.learn.evaluate.zero_pose_oracle`) as a numpy array."""
    return zero_pose_oracle(model, pose, betas, transl).joints.numpy()


def _noisy(x: torch.Tensor, sigma: float, seed: int) -> np.ndarray:
    g = torch.Generator().manual_seed(seed)
    return (x + sigma * torch.randn(x.shape, generator=g, dtype=x.dtype)).numpy().astype(np.float32)


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    model = BodyModel.load(dtype=torch.float64)
    ids = torch.arange(0, model.num_verts, 10)
    truth = {}
    # one frame, full image
    s = make_scenes(model, 1, seed=11, preset="agora")
    d = s.verts[:, ids, 2] - s.joints[:, :1, 2]
    np.savez_compressed(OUT / "frame.npz", uv=_noisy(s.uv_full[0, ids], 1.0, 1), vertex_ids=ids.numpy(),
                        depth=_noisy(d[0], 0.02, 2), K=s.K[0].numpy(), image_size=np.array(s.image_size))
    truth["frame_joints"], truth["frame_oracle"] = s.joints.numpy(), _oracle(model, s.pose, s.betas, s.transl)
    # a batch of crops, no depth
    s = make_scenes(model, 8, seed=12, preset="narrow")
    np.savez_compressed(OUT / "batch.npz", uv=_noisy(s.uv[:, ids], 1.0, 3), vertex_ids=ids.numpy(),
                        K=s.K_crop.numpy())
    truth["batch_joints"], truth["batch_oracle"] = s.joints.numpy(), _oracle(model, s.pose, s.betas, s.transl)
    # a sequence
    q = make_sequence(model, T=60, seed=13)
    Xc, Jc = q.verts, q.joints  # the camera frame of each frame
    np.savez_compressed(OUT / "sequence.npz", uv=_noisy(q.uv[:, ids], 1.0, 4), vertex_ids=ids.numpy(),
                        depth=_noisy(Xc[:, ids, 2] - Jc[:, :1, 2], 0.02, 5), K=q.K.numpy(), sequence=True,
                        fps=q.fps, image_size=np.array(q.image_size))
    truth["sequence_joints"] = Jc.numpy()
    truth["sequence_oracle"] = _oracle(model, q.pose, q.betas.reshape(1, -1).expand(len(q.pose), -1), q.transl)
    # a ring of 4 cameras around one body
    s = make_scenes(model, 1, seed=14, preset="narrow")
    C, target = 4, s.joints[:, 0]
    az = torch.arange(C, dtype=torch.float64) * (2 * math.pi / C) + 0.3
    off = torch.stack([3.0 * torch.sin(az), torch.full_like(az, -0.3), -3.0 * torch.cos(az)], -1)[None]
    R_cam, t_cam = mv.look_at(target[:, None] + off, target[:, None].expand(1, C, 3))
    K = intrinsics_from_fov(1280, 720, math.radians(60.0), dtype=torch.float64).expand(1, C, 3, 3)
    uv, _ = mv.project_views(s.verts[:, ids], K, R_cam, t_cam)  # [1, C, n, 2]
    Xc = torch.einsum("bcij,bnj->bcni", R_cam, s.verts[:, ids]) + t_cam[:, :, None]
    root = torch.einsum("bcij,bj->bci", R_cam, s.joints[:, 0]) + t_cam
    np.savez_compressed(OUT / "rig.npz", uv=_noisy(uv[0], 1.0, 6), vertex_ids=ids.numpy(),
                        depth=_noisy(Xc[0, ..., 2] - root[0, :, None, 2], 0.02, 7), K=K[0].numpy(),
                        R_cam=R_cam[0].numpy(), t_cam=t_cam[0].numpy(), image_size=np.array([1280, 720]))
    truth["rig_joints"], truth["rig_oracle"] = s.joints.numpy(), _oracle(model, s.pose, s.betas, s.transl)  # world
    # COCO-17 keypoints of the first sample image
    import cv2

    from pliks_ref.resources import data_path

    with np.load(data_path("sample_images.npz"), allow_pickle=False) as z:
        img, pose, betas, transl, Kc = z["images"][0], z["pose"][:1], z["betas"][:1], z["transl"][:1], z["K"][0]
    kid = BodyModel.load(num_betas=11, dtype=torch.float64)
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    out = kid(betas=t(betas), pose=t(pose), transl=t(transl))
    kp = project_keypoints(kid, out.verts, out.joints, t(Kc)[None], keypoint_ids(kid, "coco17"))
    cv2.imwrite(str(OUT / "coco17.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    (OUT / "coco17.json").write_text(json.dumps({
        "keypoints": "coco17", "uv": np.round(_noisy(kp[0], 0.5, 8).astype(np.float64), 2).tolist(),
        "w": [1.0] * 17, "K": np.asarray(Kc, np.float64).round(4).tolist(), "image": "coco17.png"}, indent=1))
    truth["coco17_joints"], truth["coco17_oracle"] = out.joints.numpy(), _oracle(kid, t(pose), t(betas), t(transl))
    np.savez_compressed(OUT / "truth.npz", **truth)
    print("\n".join(f"{p.name}: {p.stat().st_size / 1024:.0f} KB" for p in sorted(OUT.iterdir())))


if __name__ == "__main__":
    main()
