r"""Fused numba kernels of the reprojection objective (:mod:`pliks_ref.reprojection`; CPU, no autograd).

The same numbers as the torch functions they replace on the fused path, in one loop over the vertices per body
(``prange`` over the batch): :func:`rigid_fit` (:func:`pliks_ref.reprojection.rigid_moments` and
:func:`~pliks_ref.reprojection.rigid_solve`) and :func:`gn_rows` (:func:`pliks_ref.reprojection.gauss_newton_rows`). Compiled on first use, cached like
:mod:`pliks_ref.fast.numba_kernels`.
"""
import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True, nogil=True)
def rigid_fit(P, uv, K, w, t):  # pragma: no cover
    r"""``t [B, 3]``: the rigid translation of ``P [B, n, 3]`` that best fits ``uv [B, n, 2]`` under ``K [B, 3, 3]``
    (``w [B, n]`` or ``[B, 0]`` for ones): :math:`(\sum_i w_i^2 \sum_r q_r q_r^\top) t = -\sum_i w_i^2 \sum_r q_r
    q_r^\top P_i`, :math:`q_r = k_r - u_r e_3`, per vertex, then a 3 x 3 solve (Cramer's rule)."""
    B, n = P.shape[0], P.shape[1]
    for b in prange(B):
        A = np.zeros((3, 3))
        r = np.zeros(3)
        q = np.empty(3)
        for i in range(n):
            w2 = w[b, i] * w[b, i] if w.shape[1] else 1.0
            for rr in range(2):
                q[0], q[1], q[2] = K[b, rr, 0], K[b, rr, 1], K[b, rr, 2] - uv[b, i, rr]
                qp = q[0] * P[b, i, 0] + q[1] * P[b, i, 1] + q[2] * P[b, i, 2]
                for a in range(3):
                    r[a] -= w2 * q[a] * qp
                    for c in range(3):
                        A[a, c] += w2 * q[a] * q[c]
        det = A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]) - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0]) \
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
        for a in range(3):  # column a replaced by r
            M = A.copy()
            for c in range(3):
                M[c, a] = r[c]
            t[b, a] = (M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2]
                       * M[2, 0]) + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])) / det


@njit(parallel=True, cache=True, nogil=True)
def gn_rows(X, uv, K, Kinv, w, order, uvh, wg, D, zref):  # pragma: no cover
    r"""The Gauss-Newton inputs of the current vertices ``X [B, n, 3]``: ``uvh [B, n, 2]`` :math:`= \pi(X_i)`,
    ``wg [B, n]`` :math:`= w_i \bar Z / Z_i`, ``zref [B]`` :math:`= \bar Z`, all in input order, and ``D [B, 3, n]``
    :math:`= -Z_i [K_{2 \times 2}^{-1}(u_i - \hat u_i); 0]` in the kernels' group order (``order[k]`` = the input
    vertex at group position k; ``Kinv [B, 2, 2]`` the inverse of ``K``'s top-left block; ``w`` as in
    :func:`rigid_fit`; every :math:`Z_i > 0`, checked by the caller)."""
    B, n = X.shape[0], X.shape[1]
    for b in prange(B):
        zs = 0.0
        for i in range(n):
            zs += X[b, i, 2]
        zr = zs / n
        zref[b] = zr
        for k in range(n):
            i = order[k]
            x0, x1, z = X[b, i, 0], X[b, i, 1], X[b, i, 2]
            u0 = (K[b, 0, 0] * x0 + K[b, 0, 1] * x1 + K[b, 0, 2] * z) / z
            u1 = (K[b, 1, 0] * x0 + K[b, 1, 1] * x1 + K[b, 1, 2] * z) / z
            uvh[b, i, 0], uvh[b, i, 1] = u0, u1
            wi = w[b, i] if w.shape[1] else 1.0
            wg[b, i] = wi * zr / z
            r0, r1 = uv[b, i, 0] - u0, uv[b, i, 1] - u1
            D[b, 0, k] = -z * (Kinv[b, 0, 0] * r0 + Kinv[b, 0, 1] * r1)
            D[b, 1, k] = -z * (Kinv[b, 1, 0] * r0 + Kinv[b, 1, 1] * r1)
            D[b, 2, k] = 0.0


@njit(parallel=True, cache=True, nogil=True)
def add_blocks(cols, A, b, N, rhs):  # pragma: no cover
    r"""``N [B, P, P] += sum_g A_g^T A_g`` and ``rhs [B, P] += sum_g A_g^T b_g``, scattered to the columns ``cols
    [G, k]`` of the compact row blocks ``A [B, G, r, k]``, ``b [B, G, r]`` (:func:`pliks_ref.system.joint_normal`)."""
    B, G, R, k = A.shape[0], A.shape[1], A.shape[2], A.shape[3]
    for bb in prange(B):
        for g in range(G):
            for i in range(k):
                ci = cols[g, i]
                s = 0.0
                for r in range(R):
                    s += A[bb, g, r, i] * b[bb, g, r]
                rhs[bb, ci] += s
                for j in range(k):
                    s = 0.0
                    for r in range(R):
                        s += A[bb, g, r, i] * A[bb, g, r, j]
                    N[bb, ci, cols[g, j]] += s
