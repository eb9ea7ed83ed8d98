"""The reprojection objective on the structured path: its start and its rows, fused (numba) or in torch.

:func:`start_rows` and :func:`gauss_newton_inputs` are :mod:`pliks_ref.reprojection`'s
:func:`~pliks_ref.reprojection.rigid_translation` (with the posing) and
:func:`~pliks_ref.reprojection.gauss_newton_rows`, and :func:`rotate` its
:func:`~pliks_ref.reprojection.chord_rotations`, with the per-vertex loops in :mod:`pliks_ref.fast.gn_kernels` when
``fused`` (the torch functions are the reference and the autograd / CUDA path; the same numbers,
``tests/test_reprojection.py``). The fused path hands ``D`` on in the kernels' group order, ``[B, 3, n]``; the torch
path as ``[B, n, 3]``. :func:`add_joint_rows` is :func:`pliks_ref.system.joint_normal` with the scatter of the blocks
into the normal equations in numba.
"""
from __future__ import annotations

import numpy as np
import torch

from ..reprojection import chord_joint_gaps, chord_rotations, gauss_newton_rows, rigid_moments, rigid_solve
from ..system import blocks_residual, joint_normal, unpack
from .plan import _np, buffer

__all__ = ["start_rows", "gauss_newton_inputs", "rotate", "chord_points", "add_joint_rows", "joint_chord_residual"]


def _w(w, B: int, dtype):
    return torch.zeros(B, 0, dtype=dtype) if w is None else w  # [B, 0]: all ones


def start_rows(model, plan, R: torch.Tensor, beta: torch.Tensor, vertex_ids, uv: torch.Tensor, K: torch.Tensor,
               w: torch.Tensor | None, fused: bool, xg: torch.Tensor | None = None, skin_groups: bool = False):
    """The first pass's :func:`gauss_newton_inputs` ``(uv_hat, w_gn, D, z_ref)``: the used vertices posed at ``R [B, 24,
    3, 3]`` (world), ``beta [B, nb]`` and the root translation :math:`t_0` of their rigid fit to ``uv [B, n, 2]``
    under ``K [B, 3, 3]`` with confidences ``w [B, n]`` (:func:`pliks_ref.reprojection.rigid_translation`).

    Fused (outputs in group order, as :func:`gauss_newton_inputs`'s) with ``skin_groups`` (``plan``, the used vertices',
    has the skinning weights: ``linear_model="blended"``): one numba kernel (``gn_kernels.start_rows``) on the shaped
    rest vertices ``xg`` (``plan._xg(plan, beta)``). Else posed (``posing.pose_report`` fused, ``posing._pose``
    not), then :func:`~pliks_ref.reprojection.rigid_solve` and :func:`gauss_newton_inputs`. Same numbers up to
    rounding.
    """
    from .posing import _pose, pose_report

    B, n = uv.shape[:2]
    if not (fused and skin_groups):
        z = torch.zeros(B, 3, dtype=R.dtype)
        P = (pose_report(model, R, beta, z, vertex_ids, uv, w, K) if fused else _pose(model, R, beta, z, R.dtype))[0]
        P = P if vertex_ids is None else P[:, vertex_ids]
        return gauss_newton_inputs(P, uv, K, w, fused, plan.groups[2] if fused else None,
                                   offset=rigid_solve(K, *rigid_moments(P, uv, w)))
    from . import gn_kernels
    from .plan import _plan

    full, gr = _plan(model, None, "blended", R.dtype, weights="full"), plan.groups
    uvh, wg = buffer(B, n, 2, dtype=R.dtype), buffer(B, n, dtype=R.dtype)
    D, zref, zmin = buffer(B, 3, n, dtype=R.dtype), torch.empty(B, dtype=R.dtype), torch.empty(B, dtype=R.dtype)
    gn_kernels.start_rows(*full.rest_joints, _np(R), _np(beta), _np(xg), gr[2], gr[3], gr[4], gr[5], gr[10], gr[11],
                          _np(uv), _np(K), _np(torch.linalg.inv(K[:, :2, :2])), _np(_w(w, B, R.dtype)), uvh.numpy(),
                          wg.numpy(), D.numpy(), zref.numpy(), zmin.numpy())
    if (zmin <= 0).any():  # raises, naming the batch elements
        return start_rows(model, plan, R, beta, vertex_ids, uv, K, w, False)
    return uvh, wg, D, zref


def gauss_newton_inputs(X: torch.Tensor, uv: torch.Tensor, K: torch.Tensor, w: torch.Tensor | None, fused: bool,
                        order: np.ndarray | None = None, offset: torch.Tensor | None = None):
    """:func:`pliks_ref.reprojection.gauss_newton_rows` ``(uv_hat, w_gn, D, z_ref)`` of the current vertices ``X [B, n,
    3]`` (plus ``offset [B, 3]`` when given), with ``D``'s z (zero) replaced by the current depth :math:`Z_i`
    (:func:`chord_points` needs it). Fused (numba ``gn_rows``), all come in the kernels' group order ``order`` (the
    plan's), as the fused moments read them: ``uv_hat [B, n, 2]``, ``w_gn [B, n]``, ``D [B, 3, n]``; else in input
    order, ``D`` as ``[B, n, 3]``."""
    if not fused:
        X = X if offset is None else X + offset[:, None]
        uv_hat, w_gn, D, z_ref = gauss_newton_rows(X, uv, K, w)
        return uv_hat, w_gn, torch.cat([D[..., :2], X[..., 2:]], -1), z_ref
    from . import gn_kernels

    B, n = X.shape[:2]
    uvh, wg = buffer(B, n, 2, dtype=X.dtype), buffer(B, n, dtype=X.dtype)
    D, zref, zmin = buffer(B, 3, n, dtype=X.dtype), torch.empty(B, dtype=X.dtype), torch.empty(B, dtype=X.dtype)
    off = torch.zeros(B, 3, dtype=X.dtype) if offset is None else offset
    gn_kernels.gn_rows(_np(X), _np(off), _np(uv), _np(K), _np(torch.linalg.inv(K[:, :2, :2])), _np(_w(w, B, X.dtype)),
                       order, uvh.numpy(), wg.numpy(), D.numpy(), zref.numpy(), zmin.numpy())
    if (zmin <= 0).any():
        return gauss_newton_rows(X + off[:, None], uv, K, w)  # raises, naming the batch elements
    return uvh, wg, D, zref


def chord_points(X: torch.Tensor, D: torch.Tensor) -> torch.Tensor:
    r"""The chord step's points: the model's vertices at ``x`` carried along their rays to the current depth, shifted.

    .. math::
        X_i' = X_i^{\exp}(x)\, \frac{Z_i}{e_3^\top X_i^{\exp}(x)} + D_i

    With the Gauss-Newton rows :math:`q_{ir} = w'_i (\hat K_r - \hat u_{ir} e_3)` (:mod:`pliks_ref.reprojection`),
    :math:`q_{ir}^\top X_i' = w'_i Z_i (p_{ir} - u_{ir})`, :math:`p_i = \pi(X_i^{\exp}(x))`: the row's residual is the
    pixel error at ``x`` (:func:`pliks_ref.reprojection.chord_verts`), not its first-order model
    :math:`q_{ir}^\top (X_i(x) + D_i)`. Args: ``X [..., 3]`` the chord vertices; ``D [..., 3]`` the shift in
    ``[..., :2]`` and :math:`Z_i` in ``[..., 2]`` (:func:`gauss_newton_inputs`). Returns ``[..., 3]``.
    """
    sc = D[..., 2:] / X[..., 2:]
    return torch.cat([X[..., :2] * sc + D[..., :2], X[..., 2:] * sc], -1)


def rotate(R: torch.Tensor, omega: torch.Tensor, fused: bool) -> torch.Tensor:
    r""":math:`e^{[\omega_j]_\times} R_j` ``[B, 24, 3, 3]`` of ``R [B, 24, 3, 3]`` and ``omega [B, 24, 3]``
    (:func:`pliks_ref.reprojection.chord_rotations`, the rotation update); fused: one numba kernel (at batch 1 the
    torch ops' per-call cost is most of it)."""
    if not fused:
        return chord_rotations(R, omega)
    from . import gn_kernels

    out = torch.empty_like(R)
    gn_kernels.rotate(_np(omega), _np(R), out.numpy())
    return out


_COLS: dict = {}  # (parents, nb) -> (par [24], cols [23, 12 + nb]) of the fused joint-row kernels


def _joint_consts(model, dtype):
    """``(jt [24, 3], jB [24, 3, nb], par [24], cols [23, 12 + nb])`` of the fused joint-row kernels."""
    from ..system import joint_blocks_cols, regressed_joints

    jt, jB = regressed_joints(model, dtype, torch.device("cpu"))
    key = (tuple(int(p) for p in model.parents), jB.shape[-1])
    if key not in _COLS:
        _COLS[key] = (np.asarray(key[0], dtype=np.int64), joint_blocks_cols(model, key[1]).numpy())
    return (jt.contiguous(), jB.contiguous()) + _COLS[key]


def add_joint_rows(model, R: torch.Tensor, bl: torch.Tensor, w_joint, N: torch.Tensor, rhs: torch.Tensor,
                   fused: bool) -> tuple:
    """:func:`pliks_ref.system.joint_normal` ``(N, rhs, blocks)``; fused: the blocks built and their products
    scattered in numba (``joint_blocks``, ``add_blocks``), in place."""
    if not fused:
        return joint_normal(model, R, bl, w_joint, N, rhs)
    from . import gn_kernels

    jt, jB, par, cols = _joint_consts(model, bl.dtype)
    B, nb = bl.shape
    sw = torch.as_tensor(w_joint, dtype=bl.dtype).sqrt().reshape(-1).expand(B).contiguous()
    A, b = torch.zeros(B, 23, 3, 12 + nb, dtype=bl.dtype), torch.empty(B, 23, 3, dtype=bl.dtype)
    gn_kernels.joint_blocks(_np(R), jt.numpy(), jB.numpy(), _np(bl), par, sw.numpy(), A.numpy(), b.numpy())
    N, rhs = N.contiguous(), rhs.contiguous()
    gn_kernels.add_blocks(cols, A.numpy(), b.numpy(), N.numpy(), rhs.numpy())
    return N, rhs, (torch.from_numpy(cols), A, b)


def joint_chord_residual(model, R: torch.Tensor, Rx: torch.Tensor, bl: torch.Tensor, x: torch.Tensor, blocks,
                         w_joint, fused: bool) -> torch.Tensor:
    r"""The joint rows' share ``[B, P]`` of the chord step's :math:`A^\top r`: :func:`pliks_ref.system.blocks_residual`
    of ``blocks`` (:func:`add_joint_rows`) at the gaps :func:`pliks_ref.reprojection.chord_joint_gaps` of ``x [B, P]``;
    ``R``, ``Rx [B, 24, 3, 3]`` the linearisation and the exact rotations, ``bl [B, nb]`` the linearisation shape."""
    sw = torch.as_tensor(w_joint, dtype=x.dtype).sqrt().reshape(-1)
    if not fused:
        return blocks_residual(blocks, x, -sw.reshape(-1, 1, 1) * chord_joint_gaps(model, R, bl, x))
    from . import gn_kernels

    jt, jB, par, cols = _joint_consts(model, x.dtype)
    B, nb = bl.shape
    omega, dbeta, t = unpack(x, nb)
    r = torch.zeros_like(x)
    gn_kernels.joint_chord(_np(Rx), jt.numpy(), jB.numpy(), _np(bl + dbeta), _np(t), par,
                           sw.expand(B).contiguous().numpy(), cols, _np(blocks[1]), r.numpy())
    return r
