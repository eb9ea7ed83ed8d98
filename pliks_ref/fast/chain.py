r"""The temporal solver's chain in numba: a twisted block elimination in time with the shared-shape border (CPU,
float64, no autograd).

The same system as :func:`pliks_ref.temporal_chain.chain_factor` (derived there and in :mod:`pliks_ref.temporal`),
Jacobi-scaled the same way, read straight from the frames' normal matrices and the smoothness blocks (no
``[T, 144, 144]`` copies). The elimination is *twisted*: frames :math:`0 .. M-1` are eliminated forwards and frames
:math:`T-1 .. M+1` backwards, on two threads at once, and the twist frame :math:`M = \lfloor T/2 \rfloor` last,
after both its neighbours:

.. math::
    S_f = A_f - \textstyle\sum_p N_{fp} S_p^{-1} N_{pf},\quad \hat C_f = C_f - \sum_p N_{fp} S_p^{-1} \hat C_p,\quad
    \hat D = D - \textstyle\sum_f \hat C_f^\top S_f^{-1} \hat C_f

(p: the neighbours of f eliminated before it). The shape follows from :math:`\hat D`, then the frames by back
substitution from the twist outwards, again one thread per half; one step of iterative refinement, as the twin.
Kernels: :mod:`.chain_kernels`.
"""
from __future__ import annotations

import numpy as np
import torch

from ..system import J
from ..temporal_chain import check_finite, jacobi_scales, schur_error
from .split import pool

__all__ = ["chain_frames"]


def _both(f, a: tuple, b: tuple) -> None:
    """``f(*a)`` and ``f(*b)`` on two threads (the kernels release the GIL)."""
    fut = pool(2).submit(f, *b)
    f(*a)
    fut.result()


def chain_frames(Nf: torch.Tensor, loc: torch.Tensor, diag: torch.Tensor, off: torch.Tensor, D: torch.Tensor):
    r"""Factor the temporal chain's matrix; returns ``solve(r [T, m], rz [nb], refine=True) -> (y [T, m], z [nb])`` (as
    :func:`pliks_ref.temporal_chain.chain_factor`'s), or None when a frame's pivot block is not positive definite
    (the torch twin then names the frames).

    Args:
        Nf: ``[T, P, P]`` the frames' normal matrices (public order ``[omega, dbeta, t]``).
        loc: ``[m]`` the rows of the chain's unknowns in that order (the shape's are ``3 * 24 ..``, ``nb`` of them).
        diag: ``[T, m/3, 3, 3]`` smoothness blocks added to the frames' diagonal blocks; off: ``[T-1, m/3, 3, 3]``
            the couplings (``off[f-1]``: frame f rows, f-1 columns); D: ``[nb, nb]`` the shape block.

    Raises:
        RankDeficientError: a zero diagonal (naming the frames) or a singular shape Schur complement.
    """
    from .chain_kernels import back_sweep, factor_sweep, residual, rhs_sweep

    T, m, nb = Nf.shape[0], loc.shape[0], D.shape[0]
    o_b = 3 * J  # the shape's first column
    dy, dz = jacobi_scales(Nf.diagonal(dim1=1, dim2=2)[:, loc] + diag.diagonal(dim1=-2, dim2=-1).reshape(T, m),
                           D.diagonal())
    Ds = D / (dz[:, None] * dz)
    np_ = lambda t: t.detach().contiguous().numpy()  # noqa: E731
    Nn, ln, dn, on, dyn, dzn = np_(Nf), np_(loc.long()), np_(diag), np_(off), np_(dy), np_(dz)
    Sinv, Ch = np.empty((T, m, m)), np.empty((T, nb, m))  # Ch: the carried border, transposed
    Dh, bad = np.zeros((3, nb, nb)), np.zeros(T, dtype=np.int64)
    M = T // 2
    args = (Nn, ln, o_b, dn, on, dyn, dzn)
    _both(factor_sweep, args + (0, M, False, Sinv, Ch, Dh[0], bad), args + (T - 1, M, False, Sinv, Ch, Dh[1], bad))
    if not bad.any():  # the twist frame
        factor_sweep(*args, M, M + 1, True, Sinv, Ch, Dh[2], bad)
    if bad.any():
        return None
    LD, info = torch.linalg.cholesky_ex(Ds + torch.from_numpy(Dh.sum(0)))
    if int(info):
        raise schur_error()

    def apply(r: np.ndarray, rz: torch.Tensor):
        rh, g = np.empty((T, m)), np.zeros((3, nb))
        c = (Sinv, Ch, on, dyn, r)
        _both(rhs_sweep, c + (0, M, False, rh, g[0]), c + (T - 1, M, False, rh, g[1]))
        rhs_sweep(*c, M, M + 1, True, rh, g[2])  # the twist frame
        z = torch.cholesky_solve((rz + torch.from_numpy(g.sum(0)))[:, None], LD)[:, 0]
        zn, y = z.numpy(), np.empty((T, m))
        back_sweep(Sinv, Ch, on, dyn, rh, zn, M, M + 1, M, y)  # the twist frame
        _both(back_sweep, (Sinv, Ch, on, dyn, rh, zn, M - 1, -1, M, y), (Sinv, Ch, on, dyn, rh, zn, M + 1, T, M, y))
        return y, z

    def solve(r: torch.Tensor, rz: torch.Tensor, refine: bool = True):
        rs, rzs = np_(r / dy), rz / dz
        y, z = apply(rs, rzs)
        if not refine:  # (a correction step: its own rounding is second order)
            return check_finite(torch.from_numpy(y) / dy, z / dz)
        res, cz = np.empty((T, m)), np.empty((T, nb))
        residual(*args, y, z.numpy(), rs, res, cz)
        y2, z2 = apply(res, rzs - torch.from_numpy(cz.sum(0)) - Ds @ z)
        return check_finite(torch.from_numpy(y + y2) / dy, (z + z2) / dz)
    return solve
