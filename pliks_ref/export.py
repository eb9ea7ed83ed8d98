r"""A fit for other tools: meshes (OBJ, PLY, GLB), per-vertex colours, and parameter files (npz, json).

.. code-block:: python

    from pliks_ref.export import body_mesh, save_mesh, save_params, load_params
    save_mesh("fit.glb", **body_mesh(model, fit, 0, color_by="segment"), frame="y_up")
    save_params("fit.npz", fit, model, K=K)      # pose, global_orient, body_pose, betas, transl, joints, K
    p = load_params("fit.npz")                   # dict of float64 arrays (+ names, conventions)

Frames. The solver works in the OpenCV camera frame (x right, y down, z forward). ``frame="camera"``
writes coordinates as they are; ``frame="y_up"`` rotates them 180° about x,
:math:`F = \mathrm{diag}(1, -1, -1)` (:func:`frame_matrix`), so that Y-up viewers (Blender, MeshLab,
glTF viewers) show a camera-frame body upright. :math:`F` is a rotation, so face winding is kept.

Skeletal motion (BVH, animated glTF) is in :mod:`pliks_ref.export_anim`.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch

from .mesh import as_numpy, check_mesh
from .skeleton import JOINT_NAMES, PARENTS

__all__ = ["FORMAT", "FORMAT_VERSION", "CONVENTIONS", "frame_matrix", "vertex_colors", "save_mesh", "body_mesh",
           "save_params", "load_params"]

#: Name and version written into every parameter file.
FORMAT = "pliks_ref.params"
FORMAT_VERSION = 1

#: The conventions string written into every parameter file.
CONVENTIONS = (
    "units: metres. pose [B, 24, 3]: relative axis-angle rotations in radians, SMPL joint order (joint_names, "
    "parents; root first); global_orient = pose[:, 0], body_pose = pose[:, 1:] flattened to [B, 69] (smplx). "
    "betas [B, nb]: shape coefficients; when kid is true the last one is the kid blend direction. "
    "transl [B, 3]: SMPL's global translation, added after posing. joints, transl and K are in the solver's "
    "frame, the OpenCV camera frame (x right, y down, z forward); the model (rest) frame is Y up, +Z forward "
    "(the body faces +Z), +X the body's left. verts = model(betas, pose, transl) posed without pose blend shapes "
    "(the simplified SMPL that pliks_ref.solve inverts; joints do not depend on them).")

_SUFFIXES = (".obj", ".ply", ".glb")
_NAN_COLOR = (0.5, 0.5, 0.5)


def frame_matrix(frame: str) -> np.ndarray:
    r"""The ``[3, 3]`` rotation from the camera frame to the output ``frame``.

    Args:
        frame: ``"camera"`` (identity) or ``"y_up"`` (:math:`F = \mathrm{diag}(1, -1, -1)`, 180° about x).

    Returns:
        ``[3, 3]`` float64 rotation matrix.
    """
    if frame == "camera":
        return np.eye(3)
    if frame == "y_up":
        return np.diag([1.0, -1.0, -1.0])
    raise ValueError(f"frame must be 'camera' or 'y_up', got {frame!r}")


def _values_rgb(values: np.ndarray, cmap: str, vmin, vmax) -> np.ndarray:
    """``[N, 3]`` colormap colours of a per-vertex scalar, min-max normalised over its finite entries."""
    import matplotlib

    finite = np.isfinite(values)
    lo = float(np.min(values[finite])) if vmin is None and finite.any() else float(vmin or 0.0)
    hi = float(np.max(values[finite])) if vmax is None and finite.any() else float(1.0 if vmax is None else vmax)
    x = np.where(finite, values, lo)
    x = np.full_like(x, 0.5) if hi <= lo else np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    rgb = np.asarray(matplotlib.colormaps[cmap](x))[:, :3]
    rgb[~finite] = _NAN_COLOR
    return rgb


def vertex_colors(n: int, *, colors=None, values=None, segments=None, cmap: str = "viridis", vmin=None,
                  vmax=None) -> np.ndarray | None:
    r"""Per-vertex RGBA colours from at most one of explicit colours, a scalar or segment labels.

    ``values`` are mapped through the matplotlib colormap ``cmap`` after min-max normalisation
    :math:`(v - v_{min}) / (v_{max} - v_{min})` over the finite entries (NaN/inf vertices are grey; a constant
    scalar maps to the colormap's middle). ``segments`` take :func:`pliks_ref.viz.segment_colors`
    (label ``k`` gets colour ``k mod 24``).

    Args:
        n: number of vertices N.
        colors: ``[N, 3]`` or ``[N, 4]``, uint8 (0-255) or float in [0, 1].
        values: ``[N]`` per-vertex scalar, e.g. the confidence ``w`` or a residual.
        segments: ``[N]`` non-negative integer labels, e.g. ``model.segments``.
        cmap: matplotlib colormap name for ``values``.
        vmin, vmax: optional fixed range for ``values``.

    Returns:
        ``[N, 4]`` uint8 RGBA, or None when no colouring is given.
    """
    given = [k for k, v in (("colors", colors), ("values", values), ("segments", segments)) if v is not None]
    if len(given) > 1:
        raise ValueError(f"give at most one of colors, values, segments, got {given}")
    if not given:
        return None
    if colors is not None:
        c = colors.detach().cpu().numpy() if isinstance(colors, torch.Tensor) else np.asarray(colors)
        if c.ndim != 2 or c.shape[0] != n or c.shape[1] not in (3, 4):
            raise ValueError(f"colors must have shape [{n}, 3] or [{n}, 4], got {list(c.shape)}")
        if c.dtype == np.uint8:
            rgba = c
        elif np.issubdtype(c.dtype, np.floating):
            if not (np.isfinite(c).all() and c.min() >= 0 and c.max() <= 1):
                raise ValueError("colors given as floats must be finite and in [0, 1]")
            rgba = np.round(c * 255).astype(np.uint8)
        else:
            raise ValueError(f"colors must be uint8 or float in [0, 1], got dtype {c.dtype}")
    elif values is not None:
        v = as_numpy(values)
        if v.shape != (n,):
            raise ValueError(f"values must have shape [{n}], got {list(v.shape)}")
        rgba = np.round(_values_rgb(v, cmap, vmin, vmax) * 255).astype(np.uint8)
    else:
        s = segments.detach().cpu().numpy() if isinstance(segments, torch.Tensor) else np.asarray(segments)
        if s.shape != (n,) or not np.issubdtype(s.dtype, np.integer) or (s.size and s.min() < 0):
            raise ValueError(f"segments must be non-negative integers of shape [{n}], got {list(s.shape)} {s.dtype}")
        from .viz import segment_colors

        rgba = np.round(segment_colors(24)[s % 24] * 255).astype(np.uint8)
    if rgba.shape[1] == 3:
        rgba = np.concatenate([rgba, np.full((n, 1), 255, np.uint8)], axis=1)
    return np.ascontiguousarray(rgba)


def save_mesh(path: str | os.PathLike, verts, faces, *, colors=None, values=None, segments=None,
              cmap: str = "viridis", frame: str = "camera") -> Path:
    r"""Write a triangle mesh as OBJ, PLY or GLB (by the suffix) with trimesh, optionally coloured per vertex.

    Written vertices: :math:`x' = F x` (:func:`frame_matrix`). Colours (:func:`vertex_colors`) are stored as
    vertex colours: PLY ``red green blue alpha`` properties, glTF ``COLOR_0``; OBJ has no standard vertex
    colour, so it gets trimesh's widespread extension ``v x y z r g b`` (RGB floats, alpha dropped; read by
    MeshLab, Blender and trimesh, ignored by strict readers).

    Args:
        path: output file, ending in ``.obj``, ``.ply`` or ``.glb``.
        verts: ``[N, 3]`` vertices (metres; torch or numpy).
        faces: ``[F, 3]`` integer vertex indices (e.g. ``model.faces``).
        colors, values, segments, cmap: at most one colouring (see :func:`vertex_colors`).
        frame: ``"camera"`` (as is) or ``"y_up"`` (180° about x).

    Returns:
        The written path.
    """
    try:
        import trimesh
    except ImportError as e:  # not a dependency of the solver itself (environment.txt pins it)
        raise ImportError("save_mesh needs trimesh (pip install trimesh)") from e
    path = Path(path)
    if path.suffix.lower() not in _SUFFIXES:
        raise ValueError(f"path must end in one of {list(_SUFFIXES)}, got {path.name!r}")
    v, f = check_mesh(verts, faces)
    v = v @ frame_matrix(frame).T
    rgba = vertex_colors(v.shape[0], colors=colors, values=values, segments=segments, cmap=cmap)
    mesh = trimesh.Trimesh(vertices=v, faces=f, vertex_colors=rgba, process=False)
    mesh.export(str(path), file_type=path.suffix.lower()[1:])
    return path


def body_mesh(model, result, index: int = 0, *, color_by: str | None = None) -> dict:
    """One body of a fit as keyword arguments for :func:`save_mesh`.

    Args:
        model: the :class:`~pliks_ref.BodyModel` (its ``faces`` and ``segments``).
        result: a :class:`~pliks_ref.system.PliksResult` (or ``TemporalResult``) or a
            :class:`~pliks_ref.BodyOutput`: anything with ``verts [B, N, 3]``.
        index: which body of the batch.
        color_by: None, or ``"segment"`` (``model.segments``, one colour per body segment).

    Returns:
        ``{"verts": [N, 3], "faces": [F, 3]}`` numpy arrays, plus ``"segments": [N]`` for ``color_by="segment"``.
    """
    verts = getattr(result, "verts", None)
    if not isinstance(verts, torch.Tensor) or verts.dim() != 3 or verts.shape[1:] != (model.num_verts, 3):
        got = list(verts.shape) if isinstance(verts, torch.Tensor) else type(result).__name__
        raise ValueError(f"result.verts must be a tensor of shape [B, {model.num_verts}, 3], got {got}")
    if not -verts.shape[0] <= index < verts.shape[0]:
        raise ValueError(f"index must be in [0, {verts.shape[0]}), got {index}")
    if color_by not in (None, "segment"):
        raise ValueError(f"color_by must be None or 'segment', got {color_by!r}")
    out = {"verts": as_numpy(verts[index]), "faces": model.faces.cpu().numpy()}
    if color_by == "segment":
        out["segments"] = model.segments.cpu().numpy()
    return out


# ---------------------------------------------------------------------------------------------- parameters
_FLOAT_KEYS = ("pose", "global_orient", "body_pose", "betas", "transl", "joints", "K")
_META_KEYS = ("joint_names", "parents", "kid", "fps", "conventions", "format", "format_version")


def _array(name: str, x, shape: tuple) -> np.ndarray:
    """``x`` as float64 of ``shape`` (str entries are free sizes), else a ValueError naming it and the shape."""
    a = as_numpy(x) if x is not None else None
    want = "[" + ", ".join(map(str, shape)) + "]"
    if a is None or a.ndim != len(shape) or any(isinstance(s, int) and s != g for s, g in zip(shape, a.shape)):
        raise ValueError(f"{name} must have shape {want}, got {None if a is None else list(a.shape)}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains NaN or inf")
    return a


def _get(result, key):
    return result.get(key) if isinstance(result, dict) else getattr(result, key, None)


def save_params(path: str | os.PathLike, result, model=None, *, K=None, fps: float | None = None,
                kid: bool | None = None, extra: dict | None = None) -> Path:
    r"""Write a fit's parameters as ``.npz`` or ``.json`` (by the suffix), float64, with names and conventions.

    Keys: ``pose [B, 24, 3]``, ``global_orient [B, 3]`` (``pose[:, 0]``), ``body_pose [B, 69]``
    (``pose[:, 1:]`` flattened, smplx's split), ``betas [B, nb]``, ``transl [B, 3]``, ``joints [B, 24, 3]``,
    ``joint_names [24]``, ``parents [24]``, ``K`` (when given), ``fps`` (when given), ``kid`` (when known: the
    last of ``betas`` is the kid direction), ``conventions`` (:data:`CONVENTIONS`), ``format``
    (:data:`FORMAT`), ``format_version``, and the entries of ``extra``.

    Args:
        path: output file, ending in ``.npz`` or ``.json``.
        result: a :class:`~pliks_ref.system.PliksResult` / ``TemporalResult``, or a dict with ``pose``,
            ``betas``, ``transl`` and (unless ``model`` is given) ``joints``.
        model: optional :class:`~pliks_ref.BodyModel`: gives ``kid`` and the joints a dict lacks.
        K: optional ``[3, 3]`` or ``[B, 3, 3]`` intrinsics.
        fps: optional frame rate of a sequence.
        kid: whether the last shape coefficient is the kid direction (default: ``model.kid``).
        extra: optional further entries (names not among the keys above; arrays, numbers or strings).

    Returns:
        The written path.
    """
    path = Path(path)
    if path.suffix.lower() not in (".npz", ".json"):
        raise ValueError(f"path must end in '.npz' or '.json', got {path.name!r}")
    pose = _array("pose", _get(result, "pose"), ("B", 24, 3))
    B = pose.shape[0]
    betas = _array("betas", _get(result, "betas"), (B, "nb"))
    transl = _array("transl", _get(result, "transl"), (B, 3))
    joints = _get(result, "joints")
    if joints is None and model is not None:
        t = lambda a: torch.as_tensor(a, dtype=model.dtype, device=model.device)  # noqa: E731
        joints = model(betas=t(betas), pose=t(pose), transl=t(transl)).joints
    d = {"pose": pose, "global_orient": pose[:, 0].copy(), "body_pose": pose[:, 1:].reshape(B, 69),
         "betas": betas, "transl": transl, "joints": _array("joints", joints, (B, 24, 3)),
         "joint_names": list(JOINT_NAMES), "parents": np.asarray(PARENTS, np.int64)}
    if K is not None:
        d["K"] = _array("K", K, (3, 3)) if np.ndim(as_numpy(K)) == 2 else _array("K", K, (B, 3, 3))
    if fps is not None:
        if not (isinstance(fps, (int, float)) and fps > 0):
            raise ValueError(f"fps must be a positive number, got {fps!r}")
        d["fps"] = float(fps)
    kid = model.kid if kid is None and model is not None else kid
    if kid is not None:
        d["kid"] = bool(kid)
    d.update(conventions=CONVENTIONS, format=FORMAT, format_version=FORMAT_VERSION)
    for k, v in (extra or {}).items():
        if k in d or k in _FLOAT_KEYS or k in _META_KEYS:
            raise ValueError(f"extra must not reuse the reserved key {k!r}")
        d[k] = as_numpy(v, None) if isinstance(v, torch.Tensor) else v
    if path.suffix.lower() == ".npz":
        np.savez(path, **{k: np.asarray(v) for k, v in d.items()})
    else:
        plain = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}
        path.write_text(json.dumps(plain, allow_nan=False, separators=(",", ":")))
    return path


def load_params(path: str | os.PathLike) -> dict:
    """Read a parameter file written by :func:`save_params` (npz or json give the same dict).

    Args:
        path: a ``.npz`` or ``.json`` file.

    Returns:
        ``{"pose": [B, 24, 3], "global_orient": [B, 3], "body_pose": [B, 69], "betas": [B, nb],
        "transl": [B, 3], "joints": [B, 24, 3], "parents": [24] int64, ...}`` float64 arrays,
        ``"joint_names"`` a list of str, ``"fps"`` float, ``"kid"`` bool, ``"conventions"`` / ``"format"`` str,
        ``"format_version"`` int; ``extra`` entries as arrays or Python scalars / strings.
    """
    path = Path(path)
    if path.suffix.lower() == ".npz":
        with np.load(path, allow_pickle=False) as z:
            raw = {k: (z[k].item() if z[k].ndim == 0 else z[k]) for k in z.files}
    elif path.suffix.lower() == ".json":
        raw = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in json.loads(path.read_text()).items()}
    else:
        raise ValueError(f"path must end in '.npz' or '.json', got {path.name!r}")
    if raw.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} file (format: {raw.get('format')!r})")
    out = dict(raw)
    for k in _FLOAT_KEYS:
        if k in out:
            out[k] = np.asarray(out[k], np.float64)
    out["joint_names"] = [str(n) for n in raw["joint_names"]]
    out["parents"] = np.asarray(raw["parents"], np.int64)
    out["format_version"] = int(raw["format_version"])
    if "fps" in out:
        out["fps"] = float(out["fps"])
    if "kid" in out:
        out["kid"] = bool(out["kid"])
    return out
