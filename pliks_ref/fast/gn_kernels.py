r"""Fused numba kernels of the reprojection objective (:mod:`pliks_ref.reprojection`; CPU, no autograd).

The same numbers as the torch functions they replace on the fused path, in one loop over the vertices per body
(``prange`` over the batch): :func:`rigid_moments` (:func:`pliks_ref.reprojection.rigid_moments`) and
:func:`gn_rows` (:func:`pliks_ref.reprojection.gauss_newton_rows`). Compiled on first use, cached like
:mod:`pliks_ref.fast.numba_kernels`.
"""
import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True, nogil=True)
def rigid_moments(P, uv, w, s, sp):  # pragma: no cover
    r"""``s [B, 5]`` :math:`= \sum_i w_i^2 (1, u, v, u^2, v^2)`, ``sp [B, 5, 3]`` the same times ``P [B, n, 3]``
    (``uv [B, n, 2]``; ``w [B, n]`` or ``[B, 0]`` for ones)."""
    B, n = P.shape[0], P.shape[1]
    for b in prange(B):
        m = np.empty(5)
        for k in range(5):
            s[b, k] = 0.0
            for a in range(3):
                sp[b, k, a] = 0.0
        for i in range(n):
            w2 = w[b, i] * w[b, i] if w.shape[1] else 1.0
            u, v = uv[b, i, 0], uv[b, i, 1]
            m[0], m[1], m[2], m[3], m[4] = w2, w2 * u, w2 * v, w2 * u * u, w2 * v * v
            for k in range(5):
                s[b, k] += m[k]
                for a in range(3):
                    sp[b, k, a] += m[k] * P[b, i, a]


@njit(parallel=True, cache=True, nogil=True)
def gn_rows(X, uv, K, Kinv, w, uvh, wg, D, zref):  # pragma: no cover
    r"""The Gauss-Newton inputs of the current vertices ``X [B, n, 3]``: ``uvh [B, n, 2]`` :math:`= \pi(X_i)`,
    ``wg [B, n]`` :math:`= w_i \bar Z / Z_i`, ``D [B, n, 3]`` :math:`= -Z_i [K_{2 \times 2}^{-1}(u_i - \hat u_i); 0]`,
    ``zref [B]`` :math:`= \bar Z` (``Kinv [B, 2, 2]`` the inverse of ``K``'s top-left block; ``w`` as in
    :func:`rigid_moments`; every :math:`Z_i > 0`, checked by the caller)."""
    B, n = X.shape[0], X.shape[1]
    for b in prange(B):
        zs = 0.0
        for i in range(n):
            zs += X[b, i, 2]
        zr = zs / n
        zref[b] = zr
        for i in range(n):
            x0, x1, z = X[b, i, 0], X[b, i, 1], X[b, i, 2]
            u0 = (K[b, 0, 0] * x0 + K[b, 0, 1] * x1 + K[b, 0, 2] * z) / z
            u1 = (K[b, 1, 0] * x0 + K[b, 1, 1] * x1 + K[b, 1, 2] * z) / z
            uvh[b, i, 0], uvh[b, i, 1] = u0, u1
            wi = w[b, i] if w.shape[1] else 1.0
            wg[b, i] = wi * zr / z
            r0, r1 = uv[b, i, 0] - u0, uv[b, i, 1] - u1
            D[b, i, 0] = -z * (Kinv[b, 0, 0] * r0 + Kinv[b, 0, 1] * r1)
            D[b, i, 1] = -z * (Kinv[b, 1, 0] * r0 + Kinv[b, 1, 1] * r1)
            D[b, i, 2] = 0.0
