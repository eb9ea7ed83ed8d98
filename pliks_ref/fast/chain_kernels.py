r"""Numba kernels of :mod:`pliks_ref.fast.chain`: the temporal chain's twisted elimination and solve (CPU, float64).

Frame ``f``'s scaled blocks are read straight from the frames' normal matrices ``Nf [T, P, P]`` (public order; rows
``loc [m]`` the (omega, t) unknowns, from column ``o_b`` the ``nb`` shape ones), the smoothness blocks ``diag [T, k,
3, 3]`` and ``off [T-1, k, 3, 3]`` (``off[f-1]``: frame f rows, f-1 columns) and the Jacobi scales ``dy [T, m]``,
``dz [nb]``: no [T, m, m] copy of them is formed. A frame is eliminated after its already eliminated neighbours
``p`` (one in a sweep, two at the twist frame):

.. math::
    S_f = A_f - \textstyle\sum_p N_{fp} S_p^{-1} N_{pf},\quad \hat C_f = C_f - \sum_p N_{fp} S_p^{-1} \hat C_p,\quad
    \hat D \mathrel{-}= \hat C_f^\top S_f^{-1} \hat C_f

(:math:`N_{fp}` block diagonal in 3 x 3 blocks; :math:`S_f^{-1}` from the blocked Cholesky factor and its inverse,
:func:`pliks_ref.fast.cholesky.factor_blocked` and :func:`~pliks_ref.fast.cholesky.inverse_from_factor`: no BLAS
call, whose threads would fight the two sweeps'). The right-hand side and the back substitution run the same
sweeps.
"""
import numpy as np
from numba import njit, prange

from .cholesky import FM, factor_blocked, inverse_from_factor


@njit(inline="always")
def _cpl(off, dy, f, p, kk, a, c):  # pragma: no cover
    """Entry ``(3 kk + a, 3 kk + c)`` of the scaled coupling block :math:`N_{fp}` of neighbouring frames f, p."""
    v = off[f - 1, kk, a, c] if p == f - 1 else off[f, kk, c, a]
    return v / (dy[f, 3 * kk + a] * dy[p, 3 * kk + c])


@njit(inline="always")
def _mv(A, x, out, acc=0.0):  # pragma: no cover
    """``out = A x`` (``A [r, c]``, contiguous rows), or ``out += acc A x`` for ``acc != 0``."""
    for r in range(A.shape[0]):
        s = 0.0
        for c in range(A.shape[1]):
            s += A[r, c] * x[c]
        out[r] = s if acc == 0.0 else out[r] + acc * s


@njit(inline="always")
def _border(Sinv, Ch, f, v, w, g):  # pragma: no cover
    """``g -= Ch_f^T S_f^-1 v`` (``w [m]``: scratch)."""
    _mv(Sinv[f], v, w)
    _mv(Ch[f], w, g, -1.0)


@njit(inline="always")
def _pivot(Nf, loc, o_b, diag, off, dy, dz, f, p1, p2, Sinv, Ch, Dh, X, S, Li, iy, G):  # pragma: no cover
    """Eliminate frame ``f`` after its neighbours ``p1``, ``p2`` (-1: none): ``Sinv[f]``, ``Ch[f]``, ``Dh -= ...``.
    Returns False (and leaves them) when the pivot block is not positive definite. ``X``, ``S``, ``Li [m, m]``,
    ``iy [m]``, ``G [m/3, 3, 3]``: the sweep's scratch."""
    m, nb, k = loc.shape[0], Ch.shape[1], loc.shape[0] // 3
    for r in range(m):
        iy[r] = 1.0 / dy[f, r]
    for r in range(m):
        for c in range(m):
            S[r, c] = Nf[f, loc[r], loc[c]] * (iy[r] * iy[c])
    for l in range(nb):
        for r in range(m):
            Ch[f, l, r] = Nf[f, o_b + l, loc[r]] * (iy[r] / dz[l])
    for kk in range(k):
        for a in range(3):
            for c in range(3):
                S[3 * kk + a, 3 * kk + c] += diag[f, kk, a, c] / (dy[f, 3 * kk + a] * dy[f, 3 * kk + c])
    for p in (p1, p2):
        if p < 0:
            continue
        P = Sinv[p]
        for kk in range(k):  # G: the scaled 3 x 3 blocks of N_fp
            for a in range(3):
                for c in range(3):
                    G[kk, a, c] = _cpl(off, dy, f, p, kk, a, c)
        for kk in range(k):  # X = N_fp S_p^-1 (row operations)
            for a in range(3):
                g0, g1, g2 = G[kk, a, 0], G[kk, a, 1], G[kk, a, 2]
                for c in range(m):
                    X[3 * kk + a, c] = g0 * P[3 * kk, c] + g1 * P[3 * kk + 1, c] + g2 * P[3 * kk + 2, c]
        for r in range(m):  # S -= X N_pf (N_pf = N_fp^T), row by row
            for ll in range(k):
                x0, x1, x2 = X[r, 3 * ll], X[r, 3 * ll + 1], X[r, 3 * ll + 2]
                for d in range(3):
                    S[r, 3 * ll + d] -= x0 * G[ll, d, 0] + x1 * G[ll, d, 1] + x2 * G[ll, d, 2]
        for l in range(nb):  # Ch_f -= X Ch_p (transposed: dot products of contiguous rows)
            for r in range(m):
                sv = 0.0
                for c in range(m):
                    sv += X[r, c] * Ch[p, l, c]
                Ch[f, l, r] -= sv
    if factor_blocked(S, m):  # in place; not positive definite: the caller names the frames
        return False
    P = Sinv[f]
    inverse_from_factor(S, Li, P, m)
    for l in range(nb):  # Dh -= Ch_f^T S_f^-1 Ch_f: X[l] = S_f^-1 Ch_f[l] (S_f^-1 symmetric: row dot products)
        _mv(P, Ch[f, l], X[l])
    for l in range(nb):
        for l2 in range(nb):
            sv = 0.0
            for r in range(m):
                sv += Ch[f, l, r] * X[l2, r]
            Dh[l, l2] -= sv
    return True


@njit(cache=True, fastmath=FM, nogil=True)
def factor_sweep(Nf, loc, o_b, diag, off, dy, dz, f0, f1, twist, Sinv, Ch, Dh, bad):  # pragma: no cover
    """Eliminate frames ``f0, f0 +- 1, ...`` up to ``f1`` (excluded), each after the one before, or (``twist``) the
    twist frame ``f0`` alone after both its neighbours (each eliminated by its sweep); ``bad[f] = 1`` at a pivot block
    that is not positive definite (the sweep stops there). ``f0 == f1``: nothing."""
    m, T = loc.shape[0], Nf.shape[0]
    X, S, Li = np.empty((m, m)), np.empty((m, m)), np.empty((m, m))
    iy, G = np.empty(m), np.empty((m // 3, 3, 3))
    step = 1 if f1 > f0 else -1
    for f in range(f0, f1, step):
        p1, p2 = (f - 1, f + 1 if f + 1 < T else -1) if twist else (f - step if f != f0 else -1, -1)
        if not _pivot(Nf, loc, o_b, diag, off, dy, dz, f, p1, p2, Sinv, Ch, Dh, X, S, Li, iy, G):
            bad[f] = 1
            return


@njit(inline="always")
def _coupled(off, dy, f, p, v, out):  # pragma: no cover
    """``out -= N_fp v`` (``v [m]``: frame p's vector)."""
    for kk in range(v.shape[0] // 3):
        for a in range(3):
            out[3 * kk + a] -= (_cpl(off, dy, f, p, kk, a, 0) * v[3 * kk] + _cpl(off, dy, f, p, kk, a, 1)
                                * v[3 * kk + 1] + _cpl(off, dy, f, p, kk, a, 2) * v[3 * kk + 2])


@njit(cache=True, fastmath=FM, nogil=True)
def rhs_sweep(Sinv, Ch, off, dy, r, f0, f1, twist, rh, g):  # pragma: no cover
    """The right-hand side's recursion along the sweep of :func:`factor_sweep` (frames ``f0`` to ``f1``, excluded, or
    the twist frame ``f0``): ``rh_f = r_f - sum_p N_fp S_p^-1 rh_p`` (p the frames eliminated before f);
    ``g -= Ch_f^T S_f^-1 rh_f`` for its frames."""
    T, w = r.shape[0], np.empty(r.shape[1])
    step = 1 if f1 > f0 else -1
    for f in range(f0, f1, step):
        rh[f] = r[f]
        for p in ((f - 1, f + 1) if twist else (f - step, -1)):
            if 0 <= p < T and (twist or f != f0):
                _mv(Sinv[p], rh[p], w)
                _coupled(off, dy, f, p, w, rh[f])
        _border(Sinv, Ch, f, rh[f], w, g)


@njit(cache=True, fastmath=FM, nogil=True)
def back_sweep(Sinv, Ch, off, dy, rh, z, f0, f1, M, y):  # pragma: no cover
    """The back substitution from the twist frame ``M`` outwards, frames ``f0`` to ``f1`` (excluded): ``y_f = S_f^-1
    (rh_f - Ch_f z - N_fp y_p)``, p the frame before f (towards the twist, solved already; none for f = M)."""
    m = y.shape[1]
    u = np.empty(m)
    step = 1 if f1 > f0 else -1
    for f in range(f0, f1, step):
        u[:] = rh[f]
        for l in range(z.shape[0]):  # u -= Ch_f z
            zl = z[l]
            for r in range(m):
                u[r] -= Ch[f, l, r] * zl
        if f != M:
            _coupled(off, dy, f, f - step, y[f - step], u)
        _mv(Sinv[f], u, y[f])


@njit(parallel=True, cache=True, fastmath=FM, nogil=True)
def residual(Nf, loc, o_b, diag, off, dy, dz, y, z, r, res, cz):  # pragma: no cover
    """The scaled system's residual ``res_f = r_f - (A_f y_f + C_f z + sum_p N_fp y_p)`` per frame and ``cz [T, nb] =
    C_f^T y_f`` (the caller forms ``r_z - sum_f cz_f - D z``)."""
    T, m, nb = y.shape[0], loc.shape[0], z.shape[0]
    for f in prange(T):
        for rr in range(m):
            s = 0.0
            for c in range(m):
                s += Nf[f, loc[rr], loc[c]] / dy[f, c] * y[f, c]
            for l in range(nb):
                s += Nf[f, loc[rr], o_b + l] / dz[l] * z[l]
            kk, a = rr // 3, rr % 3
            for c in range(3):
                s += diag[f, kk, a, c] / dy[f, 3 * kk + c] * y[f, 3 * kk + c]
            res[f, rr] = r[f, rr] - s / dy[f, rr]
        for p in (f - 1, f + 1):
            if 0 <= p < T:
                _coupled(off, dy, f, p, y[p], res[f])
        for l in range(nb):
            s = 0.0
            for rr in range(m):
                s += Nf[f, loc[rr], o_b + l] / dy[f, rr] * y[f, rr]
            cz[f, l] = s / dz[l]
