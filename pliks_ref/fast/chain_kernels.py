r"""Numba kernels of :mod:`pliks_ref.fast.chain`: the temporal chain's elimination and solve (CPU, float64).

:func:`factor_kernel` runs the recursions of :func:`pliks_ref.temporal_chain._factor` frame by frame (the pivot
blocks by LAPACK's Cholesky and the factor's triangular inverse), :func:`apply_kernel` those of ``_chain_apply``.
"""
import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def factor_kernel(A, Bb, C, D, Sinv, Ch, Dh, bad):  # pragma: no cover
    """``Sinv [T, m, m]``, ``Ch [T, m, nb]``, ``Dh [nb, nb]`` of the scaled blocks; ``bad [T]`` 1 where a pivot
    block is not positive definite (then the elimination stops there)."""
    T, m, nb = C.shape
    k = m // 3
    X = np.empty((m, m))
    S = np.empty((m, m))
    Dh[:, :] = D
    for f in range(T):
        S[:, :] = A[f]
        if f:
            P = Sinv[f - 1]
            for kk in range(k):  # X = B_f S_{f-1}^{-1}
                for a in range(3):
                    b0, b1, b2 = Bb[f - 1, kk, a, 0], Bb[f - 1, kk, a, 1], Bb[f - 1, kk, a, 2]
                    for c in range(m):
                        X[3 * kk + a, c] = b0 * P[3 * kk, c] + b1 * P[3 * kk + 1, c] + b2 * P[3 * kk + 2, c]
            for r in range(m):  # S -= X B_f^T
                for ll in range(k):
                    x0, x1, x2 = X[r, 3 * ll], X[r, 3 * ll + 1], X[r, 3 * ll + 2]
                    for d in range(3):
                        S[r, 3 * ll + d] -= x0 * Bb[f - 1, ll, d, 0] + x1 * Bb[f - 1, ll, d, 1] \
                            + x2 * Bb[f - 1, ll, d, 2]
            Ch[f] = C[f] - X @ Ch[f - 1]
        else:
            Ch[0] = C[0]
        try:
            L = np.linalg.cholesky(S)  # LAPACK
        except Exception:  # not positive definite: stop, the caller names the frames
            bad[f] = 1
            return
        Li = np.zeros((m, m))  # L^-1 by forward substitution on I, row axpys (contiguous)
        for i in range(m):
            Li[i, i] = 1.0
            for q in range(i):
                lq = L[i, q]
                for c in range(q + 1):
                    Li[i, c] -= lq * Li[q, c]
            inv = 1.0 / L[i, i]
            for c in range(i + 1):
                Li[i, c] *= inv
        Sinv[f] = Li.T @ Li
        Dh -= Ch[f].T @ (Sinv[f] @ Ch[f])


@njit(cache=True, nogil=True)
def apply_kernel(Sinv, Ch, LD, Bb, r, rz, y, z):  # pragma: no cover
    """``y [T, m]``, ``z [nb]`` of the factors (``LD``: lower Cholesky factor of the Schur complement)."""
    T, m = r.shape
    k = m // 3
    rh = np.empty((T, m))
    rh[0] = r[0]
    for f in range(1, T):  # r^_f = r_f - B_f S_{f-1}^-1 r^_{f-1}
        v = Sinv[f - 1] @ rh[f - 1]
        for kk in range(k):
            for a in range(3):
                rh[f, 3 * kk + a] = r[f, 3 * kk + a] - (Bb[f - 1, kk, a, 0] * v[3 * kk] + Bb[f - 1, kk, a, 1]
                                                        * v[3 * kk + 1] + Bb[f - 1, kk, a, 2] * v[3 * kk + 2])
    g = rz.copy()
    for f in range(T):
        g -= Ch[f].T @ (Sinv[f] @ rh[f])
    nb = g.shape[0]
    for i in range(nb):  # z = LD^-T LD^-1 g
        s = g[i]
        for q in range(i):
            s -= LD[i, q] * z[q]
        z[i] = s / LD[i, i]
    for i in range(nb - 1, -1, -1):
        s = z[i]
        for q in range(i + 1, nb):
            s -= LD[q, i] * z[q]
        z[i] = s / LD[i, i]
    for f in range(T - 1, -1, -1):  # y_f = S_f^-1 (u_f - B_{f+1}^T y_{f+1}), u_f = r^_f - C^_f z
        u = rh[f] - Ch[f] @ z
        if f < T - 1:
            for kk in range(k):
                for a in range(3):
                    u[3 * kk + a] -= Bb[f, kk, 0, a] * y[f + 1, 3 * kk] + Bb[f, kk, 1, a] * y[f + 1, 3 * kk + 1] \
                        + Bb[f, kk, 2, a] * y[f + 1, 3 * kk + 2]
        y[f] = Sinv[f] @ u
