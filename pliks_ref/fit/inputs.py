r"""``pliks-ref fit``'s input file: read a ``.npz`` / ``.json``, check every field before any solving.

The schema is :data:`SCHEMA` (the package docstring of :mod:`pliks_ref.fit` prints it). Every check raises
:class:`FitInputError` naming the field, the shape it must have and what it got.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..checks import check_rotations

__all__ = ["SCHEMA", "FitInputError", "FitInput", "read_input", "default_intrinsics"]

#: field -> what it is (shapes: n points, B bodies, T frames, C cameras).
SCHEMA: dict[str, str] = {
    "uv": "[n, 2] one body | [B, n, 2] a batch | [T, n, 2] a sequence (sequence: true) | [C, n, 2] or "
          "[B, C, n, 2] a calibrated rig (with R_cam, t_cam): pixels (x right, y down)",
    "vertex_ids": "[n] ints: the model vertex of each point (give this or keypoints)",
    "keypoints": '"coco17" | "smpl24" | [n] names (COCO-17 or SMPL joint names): named keypoints',
    "w": "uv's shape without its last axis: confidences >= 0 (0 = not seen; default 1)",
    "depth": "uv's shape without its last axis: root-relative depth in metres (the network's d; ARE then "
             "initialises; vertex_ids input only)",
    "root_depth": "float, metres: the root depth depth is lifted at for ARE (default 7, the paper's Eq. 2 lift)",
    "R_init": "[24, 3, 3] | [B or T, 24, 3, 3]: initial world rotations per segment (camera frame; rig: world)",
    "K": "[3, 3] | [B or T, 3, 3] | rig [C, 3, 3]: intrinsics in pixels",
    "image_size": "[W, H] pixels: the image's size (when no K: with fov_deg, or the default f = sqrt(W^2 + H^2))",
    "fov_deg": "float: the horizontal field of view in degrees (with image_size, when no K)",
    "R_cam": "[C, 3, 3]: rig world-to-camera rotations (X_cam = R_cam X + t_cam)",
    "t_cam": "[C, 3]: rig world-to-camera translations, metres",
    "sequence": "bool: uv's first axis is time, T frames of one person (default false)",
    "fps": "float: frames per second of a sequence (default 30)",
    "image": "path (relative to the input file): the image, for the overlay; gives image_size when missing",
}


class FitInputError(ValueError):
    """A field of the input file is missing, of the wrong shape or value; the message names it."""


@dataclass
class FitInput:
    """A checked input, as tensors in float64 (the leading axis always present: B bodies, T frames or B rigs).

    Attributes:
        mode: ``"frame"``, ``"batch"``, ``"sequence"`` or ``"rig"``.
        uv: ``[B, n, 2]`` (rig: ``[B, C, n, 2]``); w, depth: uv's shape without the last axis, or None.
        vertex_ids: ``[n]`` model vertices, or None (keypoints); keypoints: their names' spec, or None.
        K: ``[B, 3, 3]`` (rig: ``[B, C, 3, 3]``); camera_note: how K was found, for the output.
        R_init: ``[B, 24, 3, 3]`` or None; R_cam ``[B, C, 3, 3]``, t_cam ``[B, C, 3]`` (rig) or None.
        root_depth, fps: floats; image: the image's path or None; image_size: ``(W, H)`` or None.
    """

    mode: str
    uv: torch.Tensor
    K: torch.Tensor
    camera_note: str
    w: torch.Tensor | None = None
    depth: torch.Tensor | None = None
    vertex_ids: torch.Tensor | None = None
    keypoints: object = None
    R_init: torch.Tensor | None = None
    R_cam: torch.Tensor | None = None
    t_cam: torch.Tensor | None = None
    root_depth: float = 7.0
    fps: float = 30.0
    image: Path | None = None
    image_size: tuple[int, int] | None = None


def default_intrinsics(W: float, H: float, fov_deg: float | None = None) -> tuple[np.ndarray, str]:
    r"""``K [3, 3]`` of a W x H image, principal point at the centre; f from the horizontal FOV, else the paper's
    default :math:`f = \sqrt{W^2 + H^2}`; and a sentence saying which."""
    if fov_deg is None:
        f = math.hypot(W, H)
        note = (f"K: no intrinsics given; f = sqrt(W^2 + H^2) = {f:.1f} px (the paper's default), principal point "
                f"at the image centre; give K or fov_deg when you know them")
    else:
        f = W / 2 / math.tan(math.radians(fov_deg) / 2)
        note = f"K: from image_size {int(W)}x{int(H)} and a horizontal FOV of {fov_deg:g} deg: f = {f:.1f} px"
    return np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1]], dtype=np.float64), note


def _load(path: Path) -> dict:
    if not path.is_file():
        raise FitInputError(f"input {path}: no such file")
    if path.suffix == ".json":
        try:
            d = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise FitInputError(f"input {path}: not valid JSON ({e})") from None
        if not isinstance(d, dict):
            raise FitInputError(f"input {path}: the JSON must be an object of the fields {sorted(SCHEMA)}")
        return d
    if path.suffix == ".npz":
        try:
            with np.load(path, allow_pickle=False) as z:  # never unpickle a user's file
                return {k: z[k] for k in z.files}
        except ValueError as e:
            raise FitInputError(f"input {path}: cannot be read without unpickling ({e}); store plain arrays "
                                f"(strings as a numpy unicode array)") from None
    raise FitInputError(f"input {path}: must be a .npz or .json file")


def _array(d: dict, name: str, dims: int | tuple[int, ...], integer: bool = False) -> np.ndarray | None:
    if name not in d or d[name] is None:
        return None
    try:
        a = np.asarray(d[name], dtype=np.int64 if integer else np.float64)
    except (TypeError, ValueError):
        raise FitInputError(f"{name} must be {'integers' if integer else 'numbers'}: {SCHEMA[name]}") from None
    if a.ndim not in ((dims,) if isinstance(dims, int) else dims):
        raise FitInputError(f"{name} must be {SCHEMA[name]}; got shape {list(a.shape)}")
    if not integer and not np.isfinite(a).all():
        raise FitInputError(f"{name} contains NaN or inf")
    return a


def _scalar(d: dict, name: str, default, lo: float, hi: float) -> float:
    if name not in d or d[name] is None:
        return default
    try:
        v = float(np.asarray(d[name]))
    except (TypeError, ValueError):
        raise FitInputError(f"{name} must be a number: {SCHEMA[name]}") from None
    if not (math.isfinite(v) and lo < v < hi):
        raise FitInputError(f"{name} must be in ({lo:g}, {hi:g}), got {v}")
    return v


def _lead(a: np.ndarray | None, B: int, tail: tuple, name: str, what: str) -> np.ndarray | None:
    """``a`` with the leading axis: ``tail`` -> ``[B, *tail]``; ``[B, *tail]`` kept; else an error."""
    if a is None:
        return None
    if a.shape == tail:
        return np.broadcast_to(a, (B,) + tail).copy()
    if a.shape == (B,) + tail:
        return a
    raise FitInputError(f"{name} must have shape {list(tail)} or {[B] + list(tail)} ({what}); got {list(a.shape)}")


def _check_rotations(R: np.ndarray, name: str, item: str) -> None:
    """:func:`pliks_ref.checks.check_rotations` on ``R [B, K, 3, 3]``, its error as a :class:`FitInputError`."""
    try:
        check_rotations(name, torch.as_tensor(R), item, hint="Give proper rotation matrices in the input file")
    except ValueError as e:
        raise FitInputError(f"{name} must hold rotation matrices: {e}") from None


def read_input(path: str | Path, num_verts: int) -> FitInput:
    """Read and check ``path`` (:data:`SCHEMA`); ``num_verts``: the model's vertex count (for ``vertex_ids``)."""
    path = Path(path)
    d = _load(path)
    unknown = sorted(set(d) - set(SCHEMA))
    if unknown:
        raise FitInputError(f"unknown field(s) {unknown}; the fields are {sorted(SCHEMA)}")
    if "uv" not in d:
        raise FitInputError(f"missing field 'uv': {SCHEMA['uv']}")
    rig = "R_cam" in d or "t_cam" in d
    sequence = bool(np.asarray(d.get("sequence", False)))
    uv = _array(d, "uv", (3, 4) if rig else (2, 3))
    if rig and uv.ndim == 3:
        uv = uv[None]
    elif not rig and uv.ndim == 2:
        uv = uv[None]
    if rig and sequence:
        raise FitInputError("sequence and a rig (R_cam, t_cam) together are not supported: fit the rig per frame")
    if uv.shape[-1] != 2 or uv.shape[-2] < 1:
        raise FitInputError(f"uv must be {SCHEMA['uv']}; got shape {list(np.asarray(d['uv']).shape)}")
    mode = "rig" if rig else "sequence" if sequence else "frame" if np.asarray(d["uv"]).ndim == 2 else "batch"
    B, n = uv.shape[0], uv.shape[-2]
    # the points: model vertices or named keypoints
    has_ids, has_kp = d.get("vertex_ids") is not None, d.get("keypoints") is not None
    if has_ids == has_kp:
        raise FitInputError("give exactly one of 'vertex_ids' (model vertices) and 'keypoints' (named keypoints)")
    ids, kp = None, None
    if has_ids:
        ids = _array(d, "vertex_ids", 1, integer=True)
        if ids.shape != (n,):
            raise FitInputError(f"vertex_ids must have shape [{n}] (one per point of uv); got {list(ids.shape)}")
        if ids.min() < 0 or ids.max() >= num_verts or len(np.unique(ids)) != n:
            raise FitInputError(f"vertex_ids must be distinct vertex indices in [0, {num_verts})")
    else:
        kp = d["keypoints"]
        kp = kp.tolist() if isinstance(kp, np.ndarray) else kp
        if isinstance(kp, str):
            if kp not in ("coco17", "smpl24"):
                raise FitInputError(f"keypoints must be 'coco17', 'smpl24' or a list of names, got {kp!r}")
            want = 17 if kp == "coco17" else 24
        elif isinstance(kp, list) and kp and all(isinstance(k, str) for k in kp):
            want = len(kp)
        else:
            raise FitInputError(f"keypoints must be {SCHEMA['keypoints']}")
        if n != want:
            raise FitInputError(f"uv has {n} points but keypoints {kp if isinstance(kp, str) else 'lists'} {want}")
        if rig or sequence:
            raise FitInputError("keypoints are fitted one image at a time (frame or batch): a sequence or a rig needs "
                                "vertex_ids input (their solvers have no joint rows to tie the unseen segments)")
    pts = uv.shape[:-1]
    lead = np.asarray(d["uv"]).ndim < uv.ndim  # uv came without its leading axis: so may w and depth

    def per_point(name: str) -> np.ndarray | None:
        a = _array(d, name, (len(pts) - 1, len(pts)) if lead else len(pts))
        if a is not None and lead and a.ndim == len(pts) - 1:
            a = a[None]
        if a is not None and a.shape != pts:
            raise FitInputError(f"{name} must have shape {list(pts[1:] if lead else pts)} (uv's without its last "
                                f"axis); got {list(np.asarray(d[name]).shape)}")
        return a

    w = per_point("w")
    if w is not None and (w < 0).any():
        raise FitInputError("w must be >= 0 (confidences)")
    if w is not None and (w.reshape(B, -1).sum(-1) == 0).any():
        raise FitInputError(f"w is all zero for bodies {np.nonzero(w.reshape(B, -1).sum(-1) == 0)[0].tolist()}")
    depth = per_point("depth")
    if depth is not None and kp is not None:
        raise FitInputError("depth goes with vertex_ids input (ARE needs the points of each segment), not keypoints")
    root_depth = _scalar(d, "root_depth", 7.0, 0.0, 1e4)
    if depth is not None and (depth + root_depth <= 0).any():
        bad = np.unique(np.nonzero((depth + root_depth <= 0).reshape(B, -1))[0]).tolist()
        raise FitInputError(f"points behind the camera: root_depth + depth <= 0 for bodies {bad} (depth is relative to "
                            f"the root, in metres; root_depth = {root_depth:g})")
    fps = _scalar(d, "fps", 30.0, 0.0, 1e5)
    image = None
    if d.get("image") is not None:
        image = (path.parent / str(np.asarray(d["image"]))).resolve()
        if not image.is_file():
            raise FitInputError(f"image {image}: no such file")
    size = _array(d, "image_size", 1)
    if size is not None and (size.shape != (2,) or (size <= 0).any()):
        raise FitInputError(f"image_size must be [W, H] > 0 pixels; got {size.tolist()}")
    if size is None and image is not None:
        import cv2

        img = cv2.imread(str(image))
        if img is None:
            raise FitInputError(f"image {image}: cannot be read as an image")
        size = np.array([img.shape[1], img.shape[0]], dtype=np.float64)
    C = uv.shape[1] if rig else 1
    K = _array(d, "K", (2, 3))
    fov = _scalar(d, "fov_deg", None, 0.0, 180.0)
    if K is None:
        if size is None:
            raise FitInputError("the camera: give K, or image_size (with fov_deg, or the default f = sqrt(W^2 + H^2)),"
                                " or an image")
        K, note = default_intrinsics(float(size[0]), float(size[1]), fov)
    else:
        note = "K: as given"
    if rig:
        K = _lead(K if K.shape != (3, 3) else np.broadcast_to(K, (C, 3, 3)), B, (C, 3, 3), "K", "rig intrinsics")
    else:
        K = _lead(K, B, (3, 3), "K", "intrinsics, one or one per body/frame")
    if np.abs(K[..., 2, :] - [0, 0, 1]).max() > 1e-9 or (K[..., 0, 0] <= 0).any() or (K[..., 1, 1] <= 0).any():
        raise FitInputError("K must be intrinsics: focal lengths K[0,0], K[1,1] > 0 and last row [0, 0, 1]")
    if size is not None:  # a camera that does not fit the image: its centre, or the points, far outside it
        W, H = float(size[0]), float(size[1])
        cx, cy = K[..., 0, 2], K[..., 1, 2]
        if (cx < 0).any() or (cx > W).any() or (cy < 0).any() or (cy > H).any():
            raise FitInputError(f"K's principal point ({float(cx.flat[0]):.1f}, {float(cy.flat[0]):.1f}) lies outside "
                                f"the {W:g}x{H:g} image: K is not this image's camera")
        out = (uv[..., 0] < -W) | (uv[..., 0] > 2 * W) | (uv[..., 1] < -H) | (uv[..., 1] > 2 * H)
        if out.any():
            raise FitInputError(f"uv has points far outside the {W:g}x{H:g} image (more than one image size beyond its "
                                f"border): are uv in this image's pixels?")
    R_init = _array(d, "R_init", (3, 4))
    if R_init is not None:
        R_init = _lead(R_init, B, (24, 3, 3), "R_init", "world rotations per segment")
        _check_rotations(R_init, "R_init", "joint")
    R_cam = t_cam = None
    if rig:
        if "R_cam" not in d or "t_cam" not in d:
            raise FitInputError("a rig needs both R_cam [C, 3, 3] and t_cam [C, 3]")
        R_cam = _lead(_array(d, "R_cam", (3, 4)), B, (C, 3, 3), "R_cam", "world-to-camera rotations per camera")
        t_cam = _lead(_array(d, "t_cam", (2, 3)), B, (C, 3), "t_cam", "world-to-camera translations per camera")
        _check_rotations(R_cam, "R_cam", "camera")
        if depth is None and R_init is None:
            raise FitInputError("a rig needs depth (per view, for ARE) or R_init to start from")
    if mode == "sequence" and depth is None and R_init is None:
        raise FitInputError("a sequence needs depth (for ARE) or R_init to start from")
    t = (lambda a: None if a is None else torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float64))  # noqa: E731
    return FitInput(mode=mode, uv=t(uv), K=t(K), camera_note=note, w=t(w), depth=t(depth),
                    vertex_ids=None if ids is None else torch.as_tensor(ids), keypoints=kp, R_init=t(R_init),
                    R_cam=t(R_cam), t_cam=t(t_cam), root_depth=root_depth, fps=fps, image=image,
                    image_size=None if size is None else (int(size[0]), int(size[1])))
