r"""The bordered block-tridiagonal solve of :mod:`pliks_ref.temporal`: block Thomas in time, Schur on the shape.

The normal matrix of T frames with one shared shape (derived in :mod:`pliks_ref.temporal`'s docstring) is

.. math::
    N = \begin{bmatrix} A_0 & B_1^\top & & C_0\\ B_1 & A_1 & \ddots & C_1\\ & \ddots & \ddots & \vdots\\
    C_0^\top & C_1^\top & \cdots & D\end{bmatrix}

with dense frame blocks :math:`A_f [m, m]`, block-diagonal couplings :math:`B_f` (3x3 blocks) and the dense
border :math:`C_f [m, n_\beta]`, :math:`D`. :func:`chain_solve` solves :math:`N [y; z] = [r; r_z]` in
:math:`O(T m^3)` without forming :math:`N`; every step is a torch op (differentiable). When nothing needs a
gradient, :func:`pliks_ref.temporal.solve` runs the same solve in numba (:func:`pliks_ref.fast.chain.chain_frames`).
"""
from __future__ import annotations

import torch

from .checks import RankDeficientError

__all__ = ["chain_solve", "chain_factor", "chain_matvec"]


def _bmv(Bk: torch.Tensor, v: torch.Tensor, transpose: bool = False) -> torch.Tensor:
    """Block-diagonal ``Bk [k, 3, 3]`` (or its transpose) times ``v [3k]`` or ``[3k, c]``."""
    M = Bk.transpose(-1, -2) if transpose else Bk
    return (M @ v.reshape(Bk.shape[0], 3, -1)).reshape(v.shape)  # [k, 3, c] -> like v


# ---------------------------------------------------------------- the chain solver
def _factor(A, Bb, C, D):
    r"""Block elimination of the bordered block-tridiagonal matrix (module docstring); returns the factors.

    Per frame :math:`S_f = A_f - B_f S_{f-1}^{-1} B_f^\top` by Cholesky and its inverse (B is block diagonal, so
    :math:`B S^{-1} B^\top` costs :math:`O(m^2)` given :math:`S^{-1}`; the inverse costs one :math:`m^3` per frame).

    Args:
        A: ``[T, m, m]``; Bb: ``[T-1, m/3, 3, 3]`` sub-diagonal blocks (``Bb[f-1]``: frame f rows, f-1 columns);
        C: ``[T, m, nb]``; D: ``[nb, nb]``.

    Returns:
        ``(Sinv [T, m, m], Ch [T, m, nb] the carried border, LD [nb, nb] Cholesky of the Schur complement,
        bad frames, info of LD)``.
    """
    T, m = A.shape[:2]
    k = m // 3
    Sinvs, Chs, bad = [], [C[0]], []
    S = A[0]
    for f in range(T):
        if f:
            Bk, Sp = Bb[f - 1], Sinvs[-1]
            X = (Bk @ Sp.view(k, 3, m)).view(k, 3, k, 3)  # [k, 3, k, 3]: (B S^-1)
            BSB = (X.permute(2, 0, 1, 3).reshape(k, m, 3) @ Bk.transpose(-1, -2))  # [l, (k a), d]
            S = A[f] - BSB.permute(1, 0, 2).reshape(m, m)  # [(k a), (l d)]
            Chs.append(C[f] - X.reshape(m, m) @ Chs[-1])
        L, info = torch.linalg.cholesky_ex(S)
        if int(info):
            bad.append(f)
        Sinvs.append(torch.cholesky_inverse(L))
    Sinv, Ch = torch.stack(Sinvs), torch.stack(Chs)
    Dh = D - torch.einsum("tmk,tml->kl", Ch, Sinv @ Ch)  # Schur complement on beta
    LD, info = torch.linalg.cholesky_ex(Dh)
    return Sinv, Ch, LD, bad, int(info)


def _chain_apply(factors, Bb, r, rz):
    """Solve with the factors of :func:`_factor`: ``r [T, m]`` frame right-hand sides, ``rz [nb]`` -> ``(y, z)``."""
    Sinv, Ch, LD = factors[:3]
    T = Sinv.shape[0]
    rh = [r[0]]
    for f in range(1, T):  # r^_f = r_f - B_f S_{f-1}^-1 r^_{f-1}
        rh.append(r[f] - _bmv(Bb[f - 1], Sinv[f - 1] @ rh[-1]))
    rh = torch.stack(rh)  # [T, m]
    Sr = (Sinv @ rh[..., None])[..., 0]  # [T, m]: S_f^-1 r^_f
    z = torch.cholesky_solve((rz - torch.einsum("tmk,tm->k", Ch, Sr))[:, None], LD)[:, 0]  # [nb]
    u = rh - Ch @ z  # [T, m]
    ys = [Sinv[-1] @ u[-1]]
    for f in range(T - 2, -1, -1):  # y_f = S_f^-1 (u_f - B_{f+1}^T y_{f+1})
        ys.append(Sinv[f] @ (u[f] - _bmv(Bb[f], ys[-1], transpose=True)))
    return torch.stack(ys[::-1]), z


def chain_matvec(A, Bb, C, D, y, z):
    """``N [y; z]`` of the bordered block-tridiagonal matrix: ``(N_yy y + C z [T, m], C^T y + D z [nb])``."""
    out = (A @ y[..., None])[..., 0] + C @ z
    if A.shape[0] > 1:
        k = Bb.shape[1]
        low = (Bb @ y[:-1].reshape(-1, k, 3, 1)).reshape(-1, 3 * k)  # [T-1, m]: B_f y_{f-1}
        up = (Bb.transpose(-1, -2) @ y[1:].reshape(-1, k, 3, 1)).reshape(-1, 3 * k)  # B_{f+1}^T y_{f+1}
        out = out + torch.cat([torch.zeros_like(low[:1]), low]) + torch.cat([up, torch.zeros_like(up[:1])])
    return out, torch.einsum("tmk,tm->k", C, y) + D @ z


def chain_solve(A, Bb, C, D, r, rz):
    r"""Solve the bordered block-tridiagonal SPD system (module docstring) by block Thomas + Schur on the border.

    Jacobi-scaled (:math:`d = \sqrt{\mathrm{diag}\,N}`), one step of iterative refinement with the residual of the
    assembled N (differentiable: torch ops).

    Args:
        A: ``[T, m, m]`` diagonal blocks; Bb: ``[T-1, m/3, 3, 3]`` the block-diagonal sub-diagonal blocks
            (frame f rows, f-1 columns); C: ``[T, m, nb]`` border; D: ``[nb, nb]``; r: ``[T, m]``, rz: ``[nb]``.

    Returns:
        ``(y [T, m], z [nb])``.

    Raises:
        RankDeficientError: naming the frames with a zero diagonal or a pivot block that is not positive definite
            (cause None: :func:`pliks_ref.temporal.solve` diagnoses it with :func:`pliks_ref.checks.rank_cause`).
    """
    return chain_factor(A, Bb, C, D)(r, rz)


def jacobi_scales(dy2: torch.Tensor, dz2: torch.Tensor):
    """The Jacobi scales ``(sqrt(dy2) [T, m], sqrt(dz2) [nb])`` of the diagonal ``dy2`` of the frames' blocks and
    ``dz2`` of the shape's; raises ``RankDeficientError`` naming the frames with a zero (or negative) diagonal."""
    if (dy2 <= 0).any() or (dz2 <= 0).any():
        raise RankDeficientError((dy2 <= 0).any(-1).nonzero().flatten().tolist() or [0])
    return dy2.sqrt(), dz2.sqrt()


def schur_error() -> RankDeficientError:
    """The error of a singular shared-shape Schur complement."""
    return RankDeficientError([0], "the shared-shape Schur complement is singular (use w_beta > 0 for a shape space "
                              "that holds rigid motions)")


def check_finite(y: torch.Tensor, z: torch.Tensor):
    """``(y, z)``, or ``RankDeficientError`` naming the frames whose solution is not finite."""
    if not (torch.isfinite(y).all() and torch.isfinite(z).all()):
        raise RankDeficientError((~torch.isfinite(y)).any(-1).nonzero().flatten().tolist() or [0])
    return y, z


def chain_factor(A, Bb, C, D):
    """Jacobi-scale and factor :func:`chain_solve`'s matrix; returns ``solve(r, rz, refine=True) -> (y, z)`` (one step
    of iterative refinement with the assembled matrix, unless ``refine`` is False).

    Raises ``RankDeficientError`` (cause None: the caller diagnoses) for a zero diagonal or a failed pivot. The same
    solve in numba, without the dense blocks: :func:`pliks_ref.fast.chain.chain_frames`.
    """
    T, m = A.shape[:2]
    dy, dz = jacobi_scales(torch.diagonal(A, dim1=-2, dim2=-1), torch.diagonal(D))
    As = A / (dy[:, :, None] * dy[:, None, :])
    dk = dy.view(T, m // 3, 3)  # [T, k, 3]
    Bs = Bb / (dk[1:, :, :, None] * dk[:-1, :, None, :])
    Cs = C / (dy[:, :, None] * dz)
    Ds = D / (dz[:, None] * dz)
    factors = _factor(As, Bs, Cs, Ds)
    if factors[3]:
        raise RankDeficientError(factors[3])
    if factors[4]:
        raise schur_error()

    def solve(r, rz, refine: bool = True):
        y, z = _chain_apply(factors, Bs, r / dy, rz / dz)
        if not refine:  # (a correction step: its own rounding is second order)
            return check_finite(y / dy, z / dz)
        ry, rzz = chain_matvec(As, Bs, Cs, Ds, y, z)
        y2, z2 = _chain_apply(factors, Bs, r / dy - ry, rz / dz - rzz)
        return check_finite((y + y2) / dy, (z + z2) / dz)
    return solve
