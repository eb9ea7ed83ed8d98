r"""Batched Jacobi-scaled Cholesky solves in numba for :mod:`pliks_ref.fast`'s fused path (CPU, no autograd).

Why not ``torch.linalg.cholesky_ex``: its batched CPU loop runs one LAPACK call after the other on
one thread (two threads make MKL oversubscribe: measured ~50x slower on 2 cores), so on a
2-core machine half the CPU sits idle during the factorisations. Here ``prange`` spreads the
bodies over numba's threads (the same pool as the moments kernels: no hand-off between
thread pools), and each factorisation is register-blocked (4 x 4 blocks of :math:`L`, see
:func:`chol_solve`).

For each body, with :math:`D = \mathrm{diag}(N)^{1/2}`:

.. math::
    \hat N = D^{-1} N D^{-1} = L L^\top, \qquad x = D^{-1} L^{-\top} L^{-1} D^{-1} r .

The factor is kept (padded to a multiple of 4 with an identity block) for the refinement step's
second solve (:func:`chol_resolve`). Same algorithm as :func:`pliks_ref.pliks.solve_least_squares`
``"cholesky"`` (Jacobi scaling, Cholesky), only a different order of the floating-point sums.
"""
import numpy as np
from numba import njit, prange

FM = {"contract", "reassoc"}  # FMA contraction and reassociation (vectorised dot products); no nnan/ninf


def padded(P: int) -> int:
    """The factor's size: ``P`` rounded up to a multiple of 4."""
    return (P + 3) // 4 * 4


@njit(inline="always")
def _solve_factor(Lb, y, n):  # pragma: no cover
    """In place ``y <- L^-T L^-1 y`` for the lower factor ``Lb [n, n]`` (contiguous rows: forward by dot products,
    backward by row axpys)."""
    for i in range(n):
        s = y[i]
        for k in range(i):
            s -= Lb[i, k] * y[k]
        y[i] = s / Lb[i, i]
    for i in range(n - 1, -1, -1):
        zi = y[i] / Lb[i, i]
        y[i] = zi
        for k in range(i):
            y[k] -= zi * Lb[i, k]


@njit(inline="always")
def _dots4(A, I, B, C, k0, k1):  # pragma: no cover
    """The 16 dot products ``sum_{k0 <= k < k1} A[I + r, k] B[C + c, k]`` (rows r, c < 4; contiguous rows: vectorised
    along k), as a tuple in row-major order."""
    s00 = s01 = s02 = s03 = s10 = s11 = s12 = s13 = 0.0
    s20 = s21 = s22 = s23 = s30 = s31 = s32 = s33 = 0.0
    for k in range(k0, k1):
        a0, a1, a2, a3 = A[I, k], A[I + 1, k], A[I + 2, k], A[I + 3, k]
        c0, c1, c2, c3 = B[C, k], B[C + 1, k], B[C + 2, k], B[C + 3, k]
        s00 += a0 * c0
        s01 += a0 * c1
        s02 += a0 * c2
        s03 += a0 * c3
        s10 += a1 * c0
        s11 += a1 * c1
        s12 += a1 * c2
        s13 += a1 * c3
        s20 += a2 * c0
        s21 += a2 * c1
        s22 += a2 * c2
        s23 += a2 * c3
        s30 += a3 * c0
        s31 += a3 * c1
        s32 += a3 * c2
        s33 += a3 * c3
    return s00, s01, s02, s03, s10, s11, s12, s13, s20, s21, s22, s23, s30, s31, s32, s33


@njit(inline="always")
def factor_blocked(Lb, n):  # pragma: no cover
    r"""In place, the lower Cholesky factor of the symmetric ``Lb [n, n]`` (``n`` a multiple of 4; its lower triangle
    is read, the strict upper one left as it is). Returns 0, or ``i + 1`` when the leading ``i + 1`` minor is not
    positive definite (that pivot is then taken as 1, so the numbers stay finite).

    Blocked row-by-row (Cholesky-Banachiewicz) with 4 x 4 blocks: for row block ``I`` and column block ``C <= I`` the
    16 dot products :math:`\sum_{k < C} L_{I+r,k} L_{C+c,k}` run together over ``k`` (8 loads feed 16 multiply-adds),
    then a 4 x 4 triangular solve (``C < I``) or a 4 x 4 Cholesky (``C = I``).
    """
    info = 0
    A = np.empty((4, 4))
    for I in range(0, n, 4):
        for C in range(0, I + 4, 4):
            d = _dots4(Lb, I, Lb, C, 0, C)
            for r in range(4):  # A = N_IC - sum_{k < C} L_Ik L_Ck^T
                for c in range(4):
                    A[r, c] = Lb[I + r, C + c] - d[4 * r + c]
            if C < I:  # X L_CC^T = A (L_CC: the finished 4 x 4 diagonal block of column block C)
                for r in range(4):
                    for c in range(4):
                        v = A[r, c]
                        for c2 in range(c):
                            v -= Lb[I + r, C + c2] * Lb[C + c, C + c2]
                        Lb[I + r, C + c] = v / Lb[C + c, C + c]
            else:  # 4 x 4 Cholesky of A (lower part)
                for c in range(4):
                    v = A[c, c]
                    for c2 in range(c):
                        v -= Lb[I + c, I + c2] * Lb[I + c, I + c2]
                    if not v > 0.0:  # also catches NaN
                        if info == 0:
                            info = I + c + 1
                        v = 1.0  # keep going (finite numbers); the caller raises on info
                    Lb[I + c, I + c] = np.sqrt(v)
                    for r in range(c + 1, 4):
                        v2 = A[r, c]
                        for c2 in range(c):
                            v2 -= Lb[I + r, I + c2] * Lb[I + c, I + c2]
                        Lb[I + r, I + c] = v2 / Lb[I + c, I + c]
    return info


@njit(inline="always")
def inverse_from_factor(Lb, U, P, n):  # pragma: no cover
    r"""``P = (L L^T)^{-1} = U U^T`` ``[n, n]`` (full, symmetric) from the lower factor ``Lb [n, n]`` (``n`` a multiple
    of 4); ``U [n, n]`` receives :math:`U = L^{-\top}` (upper; its strict lower triangle zeroed).

    In 4 x 4 blocks of dot products over contiguous rows (:func:`_dots4`), as :func:`factor_blocked`: row block ``C``
    of ``U``, columns ``I >= C``, is :math:`(\delta_{IC} I - \sum_{C \le k < I} U_{Ck} L_{Ik}^\top) L_{II}^{-\top}`,
    and block ``(R, C)``, ``R <= C``, of ``P`` is :math:`\sum_{k \ge C} U_{Rk} U_{Ck}^\top` (U's zeros below the
    diagonal bound both sums).
    """
    for i in range(n):
        for j in range(i):
            U[i, j] = 0.0
    X = np.empty((4, 4))
    for I in range(0, n, 4):
        for C in range(0, I + 4, 4):
            d = _dots4(Lb, I, U, C, C, I)  # d[4 r + c] = sum_k L[I + r, k] U[C + c, k]
            for r in range(4):
                for c in range(4):
                    X[r, c] = (1.0 if C == I and r == c else 0.0) - d[4 * r + c]
            for r in range(4):  # U[C + c, I + r] from L_II's row r (forward substitution in r)
                for c in range(4):
                    v = X[r, c]
                    for r2 in range(r):
                        v -= Lb[I + r, I + r2] * U[C + c, I + r2]
                    U[C + c, I + r] = v / Lb[I + r, I + r]
    for R in range(0, n, 4):
        for C in range(R, n, 4):
            d = _dots4(U, R, U, C, C, n)
            for r in range(4):
                for c in range(4):
                    P[R + r, C + c] = P[C + c, R + r] = d[4 * r + c]


@njit(parallel=True, cache=True, fastmath=FM, nogil=True)
def chol_solve(N, rhs, L, d, x, info):  # pragma: no cover
    r"""Factor and solve: ``L [B, Pp, Pp]`` (lower, of :math:`\hat N`, padded), ``d [B, P]`` (:math:`\sqrt{N_{ii}}`),
    ``x [B, P]``, ``info [B]`` (0, or ``i + 1`` when the leading ``i + 1`` minor is not positive definite; that body's
    ``x`` is then left undefined).

    ``N [B, P, P]`` (symmetric, positive diagonal: checked by the caller; only its lower triangle is read) and
    ``rhs [B, P]`` are not modified. The factorisation: :func:`factor_blocked`.
    """
    B, P = N.shape[0], N.shape[1]
    Pp = L.shape[1]
    for b in prange(B):
        Lb = L[b]
        for i in range(P):
            d[b, i] = np.sqrt(N[b, i, i])
        for i in range(Pp):  # scaled lower triangle of N; identity padding
            for j in range(Pp):
                if j > i:
                    Lb[i, j] = 0.0
                elif i < P:
                    Lb[i, j] = N[b, i, j] / (d[b, i] * d[b, j])
                else:
                    Lb[i, j] = 1.0 if i == j else 0.0
        info[b] = factor_blocked(Lb, Pp)
        y = np.zeros(Pp)
        for i in range(P):
            y[i] = rhs[b, i] / d[b, i]
        _solve_factor(Lb, y, Pp)
        for i in range(P):
            x[b, i] = y[i] / d[b, i]


@njit(parallel=True, cache=True, fastmath=FM, nogil=True)
def chol_resolve(L, d, r, x):  # pragma: no cover
    r"""``x += D^{-1} L^{-\top} L^{-1} D^{-1} r`` per body with :func:`chol_solve`'s ``L [B,Pp,Pp]``, ``d [B,P]``."""
    B, P, Pp = r.shape[0], r.shape[1], L.shape[1]
    for b in prange(B):
        y = np.zeros(Pp)
        for i in range(P):
            y[i] = r[b, i] / d[b, i]
        _solve_factor(L[b], y, Pp)
        for i in range(P):
            x[b, i] += y[i] / d[b, i]
