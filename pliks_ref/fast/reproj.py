"""The reprojection objective on the structured path: its start and its rows, fused (numba) or in torch.

:func:`start_vertices` and :func:`gauss_newton_inputs` are :mod:`pliks_ref.reprojection`'s
:func:`~pliks_ref.reprojection.rigid_translation` and :func:`~pliks_ref.reprojection.gauss_newton_rows` with the
per-vertex loops in :mod:`pliks_ref.fast.gn_kernels` when ``fused`` (the torch functions are the reference and the
autograd / CUDA path; the same numbers, ``tests/test_reprojection.py``).
"""
from __future__ import annotations

import numpy as np
import torch

from ..reprojection import gauss_newton_rows, rigid_moments, rigid_solve

__all__ = ["start_vertices", "gauss_newton_inputs"]


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().contiguous().numpy()


def _w(w, B: int, dtype):
    return torch.zeros(B, 0, dtype=dtype) if w is None else w  # [B, 0]: all ones


def start_vertices(P: torch.Tensor, uv: torch.Tensor, K: torch.Tensor, w: torch.Tensor | None,
                   fused: bool) -> torch.Tensor:
    """The first pass's current vertices ``[B, n, 3]``: ``P [B, n, 3]`` (the used vertices posed at :math:`t_0 = 0`)
    shifted by the rigid translation fit to ``uv [B, n, 2]`` under ``K [B, 3, 3]`` with confidences ``w [B, n]``."""
    if fused:
        from . import gn_kernels

        B = P.shape[0]
        s, sp = torch.empty(B, 5, dtype=P.dtype), torch.empty(B, 5, 3, dtype=P.dtype)
        gn_kernels.rigid_moments(_np(P), _np(uv), _np(_w(w, B, P.dtype)), s.numpy(), sp.numpy())
    else:
        s, sp = rigid_moments(P, uv, w)
    return P + rigid_solve(K, s, sp)[:, None]


def gauss_newton_inputs(X: torch.Tensor, uv: torch.Tensor, K: torch.Tensor, w: torch.Tensor | None, fused: bool):
    """:func:`pliks_ref.reprojection.gauss_newton_rows` ``(uv_hat, w_gn, D, z_ref)`` (fused: numba ``gn_rows``)."""
    if not fused:
        return gauss_newton_rows(X, uv, K, w)
    from . import gn_kernels

    if (X[..., 2] <= 0).any():
        return gauss_newton_rows(X, uv, K, w)  # raises, naming the batch elements
    B, n = X.shape[:2]
    uvh, wg = torch.empty(B, n, 2, dtype=X.dtype), torch.empty(B, n, dtype=X.dtype)
    D, zref = torch.empty(B, n, 3, dtype=X.dtype), torch.empty(B, dtype=X.dtype)
    gn_kernels.gn_rows(_np(X), _np(uv), _np(K), _np(torch.linalg.inv(K[:, :2, :2])), _np(_w(w, B, X.dtype)),
                       uvh.numpy(), wg.numpy(), D.numpy(), zref.numpy())
    return uvh, wg, D, zref
