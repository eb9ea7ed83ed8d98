r"""Triangle-mesh geometry shared by the synthetic scenes and the renderer: input checks and vertex normals.

A base module (it imports nothing of ``pliks_ref``): :mod:`pliks_ref.synth` uses :func:`vertex_normals` for its
synthetic pose correctives, :mod:`pliks_ref.learn.data.render` for shading.

.. math::
    n_i = \frac{\sum_{f \ni i} (x_{f,1} - x_{f,0}) \times (x_{f,2} - x_{f,0})}{\lVert \cdot \rVert}

(area-weighted: each face contributes its unnormalised right-handed normal, outward for SMPL-format meshes).
"""
from __future__ import annotations

import math

import numba
import numpy as np
import torch

__all__ = ["as_numpy", "check_mesh", "vertex_normals"]


@numba.njit(cache=True)
def _vertex_normals_kernel(verts, faces):  # pragma: no cover (compiled)
    """Area-weighted vertex normals: sum of unnormalised face normals, then normalised. [N, 3]."""
    n = np.zeros_like(verts)
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        e1 = verts[b] - verts[a]
        e2 = verts[c] - verts[a]
        nx = e1[1] * e2[2] - e1[2] * e2[1]
        ny = e1[2] * e2[0] - e1[0] * e2[2]
        nz = e1[0] * e2[1] - e1[1] * e2[0]
        for k in (a, b, c):
            n[k, 0] += nx
            n[k, 1] += ny
            n[k, 2] += nz
    for i in range(n.shape[0]):
        s = math.sqrt(n[i, 0] ** 2 + n[i, 1] ** 2 + n[i, 2] ** 2)
        if s > 0:
            n[i] /= s
    return n


def as_numpy(x, dtype=np.float64) -> np.ndarray:
    """A torch tensor or array-like as a contiguous numpy array of ``dtype``."""
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.ascontiguousarray(np.asarray(x, dtype=dtype))


def check_mesh(verts, faces) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``verts [N, 3]`` (finite) and ``faces [F, 3]`` (integer indices in ``[0, N)``).

    Returns:
        ``(verts float64 [N, 3], faces int64 [F, 3])`` as contiguous numpy arrays.

    Raises:
        ValueError: naming ``verts`` or ``faces`` and the expected shape or range.
    """
    v = as_numpy(verts)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"verts must have shape [N, 3], got {list(v.shape)}")
    if not np.isfinite(v).all():
        raise ValueError("verts contains NaN or inf")
    f_raw = faces.detach().cpu().numpy() if isinstance(faces, torch.Tensor) else np.asarray(faces)
    if f_raw.ndim != 2 or f_raw.shape[1] != 3 or not np.issubdtype(f_raw.dtype, np.integer):
        raise ValueError(f"faces must be an integer array of shape [F, 3], got {list(f_raw.shape)} {f_raw.dtype}")
    if f_raw.size and (f_raw.min() < 0 or f_raw.max() >= v.shape[0]):
        raise ValueError(f"faces must index vertices in [0, {v.shape[0]}), got range "
                         f"[{f_raw.min()}, {f_raw.max()}]")
    return v, np.ascontiguousarray(f_raw, dtype=np.int64)


def vertex_normals(verts, faces) -> np.ndarray:
    r"""Area-weighted per-vertex unit normals of a triangle mesh (module docstring).

    Args:
        verts: ``[N, 3]`` vertices (numpy or torch).
        faces: ``[F, 3]`` integer vertex indices.

    Returns:
        ``[N, 3]`` float64 unit normals (zero for isolated vertices).
    """
    v, f = check_mesh(verts, faces)
    return _vertex_normals_kernel(v, f)
