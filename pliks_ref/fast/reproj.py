"""The reprojection objective on the structured path: its start and its rows, fused (numba) or in torch.

:func:`start_vertices` and :func:`gauss_newton_inputs` are :mod:`pliks_ref.reprojection`'s
:func:`~pliks_ref.reprojection.rigid_translation` and :func:`~pliks_ref.reprojection.gauss_newton_rows` with the
per-vertex loops in :mod:`pliks_ref.fast.gn_kernels` when ``fused`` (the torch functions are the reference and the
autograd / CUDA path; the same numbers, ``tests/test_reprojection.py``). The fused path hands ``D`` on in the kernels'
group order, ``[B, 3, n]``; the torch path as ``[B, n, 3]``. :func:`add_joint_rows` is
:func:`pliks_ref.system.joint_normal` with the scatter of the blocks into the normal equations in numba.
"""
from __future__ import annotations

import numpy as np
import torch

from ..reprojection import gauss_newton_rows, rigid_moments, rigid_solve
from ..system import joint_normal, weighted_joint_blocks
from .plan import _np

__all__ = ["start_vertices", "gauss_newton_inputs", "add_joint_rows"]


def _w(w, B: int, dtype):
    return torch.zeros(B, 0, dtype=dtype) if w is None else w  # [B, 0]: all ones


def start_vertices(P: torch.Tensor, uv: torch.Tensor, K: torch.Tensor, w: torch.Tensor | None,
                   fused: bool) -> torch.Tensor:
    """The first pass's current vertices ``[B, n, 3]``: ``P [B, n, 3]`` (the used vertices posed at :math:`t_0 = 0`)
    shifted by the rigid translation fit to ``uv [B, n, 2]`` under ``K [B, 3, 3]`` with confidences ``w [B, n]``."""
    if fused:
        from . import gn_kernels

        t = torch.empty(P.shape[0], 3, dtype=P.dtype)
        gn_kernels.rigid_fit(_np(P), _np(uv), _np(K), _np(_w(w, P.shape[0], P.dtype)), t.numpy())
    else:
        t = rigid_solve(K, *rigid_moments(P, uv, w))
    return P + t[:, None]


def gauss_newton_inputs(X: torch.Tensor, uv: torch.Tensor, K: torch.Tensor, w: torch.Tensor | None, fused: bool,
                        order: np.ndarray | None = None):
    """:func:`pliks_ref.reprojection.gauss_newton_rows` ``(uv_hat, w_gn, D, z_ref)``; fused (numba ``gn_rows``), ``D``
    comes as ``[B, 3, n]`` in the kernels' group order ``order`` (the plan's), as the fused moments read it."""
    if not fused:
        return gauss_newton_rows(X, uv, K, w)
    from . import gn_kernels

    if (X[..., 2] <= 0).any():
        return gauss_newton_rows(X, uv, K, w)  # raises, naming the batch elements
    B, n = X.shape[:2]
    uvh, wg = torch.empty(B, n, 2, dtype=X.dtype), torch.empty(B, n, dtype=X.dtype)
    D, zref = torch.empty(B, 3, n, dtype=X.dtype), torch.empty(B, dtype=X.dtype)
    gn_kernels.gn_rows(_np(X), _np(uv), _np(K), _np(torch.linalg.inv(K[:, :2, :2])), _np(_w(w, B, X.dtype)), order,
                       uvh.numpy(), wg.numpy(), D.numpy(), zref.numpy())
    return uvh, wg, D, zref


def add_joint_rows(model, R: torch.Tensor, bl: torch.Tensor, w_joint, N: torch.Tensor, rhs: torch.Tensor,
                   fused: bool) -> tuple:
    """:func:`pliks_ref.system.joint_normal` ``(N, rhs, blocks)``; fused: the blocks' products scattered in numba
    (``add_blocks``), in place."""
    if not fused:
        return joint_normal(model, R, bl, w_joint, N, rhs)
    from . import gn_kernels

    cols, A, b = weighted_joint_blocks(model, R, bl, w_joint)
    A, b = A.contiguous(), b.contiguous()
    N, rhs = N.contiguous(), rhs.contiguous()
    gn_kernels.add_blocks(cols.numpy(), A.numpy(), b.numpy(), N.numpy(), rhs.numpy())
    return N, rhs, (cols, A, b)
