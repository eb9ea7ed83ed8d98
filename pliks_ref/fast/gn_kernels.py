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
    (``w [B, n]`` or ``[B, 0]`` for ones): :func:`pliks_ref.reprojection.rigid_moments` (20 running sums per body,
    kept in registers) then :func:`~pliks_ref.reprojection.rigid_solve`'s 3 x 3 system (Cramer's rule)."""
    B, n = P.shape[0], P.shape[1]
    hw = w.shape[1] > 0
    for b in prange(B):
        s0 = s1 = s2 = s3 = s4 = 0.0
        p00 = p01 = p02 = p10 = p11 = p12 = p20 = p21 = p22 = p30 = p31 = p32 = p40 = p41 = p42 = 0.0
        for i in range(n):
            w2 = w[b, i] * w[b, i] if hw else 1.0
            m1, m2 = w2 * uv[b, i, 0], w2 * uv[b, i, 1]
            m3, m4 = m1 * uv[b, i, 0], m2 * uv[b, i, 1]
            x, y, z = P[b, i, 0], P[b, i, 1], P[b, i, 2]
            s0 += w2
            s1 += m1
            s2 += m2
            s3 += m3
            s4 += m4
            p00 += w2 * x
            p01 += w2 * y
            p02 += w2 * z
            p10 += m1 * x
            p11 += m1 * y
            p12 += m1 * z
            p20 += m2 * x
            p21 += m2 * y
            p22 += m2 * z
            p30 += m3 * x
            p31 += m3 * y
            p32 += m3 * z
            p40 += m4 * x
            p41 += m4 * y
            p42 += m4 * z
        S = np.array([s0, s1, s2, s3, s4])
        SP = np.array([[p00, p01, p02], [p10, p11, p12], [p20, p21, p22], [p30, p31, p32], [p40, p41, p42]])
        A = np.zeros((3, 3))
        r = np.zeros(3)
        for rr in range(2):  # q q^T = k k^T - u (k e3^T + e3 k^T) + u^2 e3 e3^T (rigid_solve)
            k = K[b, rr]
            kP = k[0] * SP[0, 0] + k[1] * SP[0, 1] + k[2] * SP[0, 2]
            kuP = k[0] * SP[1 + rr, 0] + k[1] * SP[1 + rr, 1] + k[2] * SP[1 + rr, 2]
            for a in range(3):
                for c in range(3):
                    A[a, c] += S[0] * k[a] * k[c]
                A[a, 2] -= S[1 + rr] * k[a]
                A[2, a] -= S[1 + rr] * k[a]
                r[a] += k[a] * (kP - SP[1 + rr, 2])
            A[2, 2] += S[3 + rr]
            r[2] += SP[3 + rr, 2] - kuP
        det = A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]) - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0]) \
            + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
        for a in range(3):  # column a replaced by -r
            M = A.copy()
            for c in range(3):
                M[c, a] = -r[c]
            t[b, a] = (M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2]
                       * M[2, 0]) + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])) / det


@njit(parallel=True, cache=True, nogil=True)
def gn_rows(X, off, uv, K, Kinv, w, order, uvh, wg, D, zref, zmin):  # pragma: no cover
    r"""The Gauss-Newton inputs of the current vertices ``X [B, n, 3] + off [B, 3]``: ``uvh [B, n, 2]``
    :math:`= \pi(X_i)`, ``wg [B, n]`` :math:`= w_i \bar Z / Z_i`, ``zref [B]`` :math:`= \bar Z`, all in input order,
    and ``D [B, 3, n]`` :math:`= -Z_i [K_{2 \times 2}^{-1}(u_i - \hat u_i); 0]` in the kernels' group order
    (``order[k]`` = the input vertex at group position k; ``Kinv [B, 2, 2]`` the inverse of ``K``'s top-left block;
    ``w`` as in :func:`rigid_fit`). ``D``'s row 2 holds :math:`Z_i` in place of the shift's zero z: the refinement's
    chord step needs it (:func:`pliks_ref.fast.numba_kernels.refine`). ``zmin [B]``: the nearest depth (the caller
    raises when it is not positive; the other outputs are then meaningless)."""
    B, n = X.shape[0], X.shape[1]
    hw = w.shape[1] > 0
    for b in prange(B):
        o0, o1, o2 = off[b, 0], off[b, 1], off[b, 2]
        zs, zm = 0.0, np.inf
        for i in range(n):
            z = X[b, i, 2] + o2
            zs += z
            zm = min(zm, z)
        zr = zs / n
        zref[b], zmin[b] = zr, zm
        if zm <= 0.0:
            continue
        k00, k01, k02, k10, k11, k12 = K[b, 0, 0], K[b, 0, 1], K[b, 0, 2], K[b, 1, 0], K[b, 1, 1], K[b, 1, 2]
        i00, i01, i10, i11 = Kinv[b, 0, 0], Kinv[b, 0, 1], Kinv[b, 1, 0], Kinv[b, 1, 1]
        for k in range(n):
            i = order[k]
            x0, x1, z = X[b, i, 0] + o0, X[b, i, 1] + o1, X[b, i, 2] + o2
            iz = 1.0 / z
            u0 = (k00 * x0 + k01 * x1) * iz + k02
            u1 = (k10 * x0 + k11 * x1) * iz + k12
            uvh[b, i, 0], uvh[b, i, 1] = u0, u1
            wg[b, i] = (w[b, i] if hw else 1.0) * zr * iz
            r0, r1 = uv[b, i, 0] - u0, uv[b, i, 1] - u1
            D[b, 0, k] = -z * (i00 * r0 + i01 * r1)
            D[b, 1, k] = -z * (i10 * r0 + i11 * r1)
            D[b, 2, k] = z  # the current depth (the shift's own z is 0): refine's chord step


@njit(parallel=True, cache=True, nogil=True)
def add_blocks(cols, A, b, N, rhs):  # pragma: no cover
    r"""``N [B, P, P] += sum_g A_g^T A_g`` and ``rhs [B, P] += sum_g A_g^T b_g``, scattered to the columns ``cols
    [G, k]`` of the compact 3-row blocks ``A [B, G, 3, k]``, ``b [B, G, 3]`` (:func:`pliks_ref.system.joint_normal`)."""
    B, G, k = A.shape[0], A.shape[1], A.shape[3]
    for bb in prange(B):
        Nb = N[bb]
        for g in range(G):
            A0, A1, A2 = A[bb, g, 0], A[bb, g, 1], A[bb, g, 2]
            b0, b1, b2 = b[bb, g, 0], b[bb, g, 1], b[bb, g, 2]
            cg = cols[g]
            for i in range(k):
                a0, a1, a2 = A0[i], A1[i], A2[i]
                rhs[bb, cg[i]] += a0 * b0 + a1 * b1 + a2 * b2
                row = Nb[cg[i]]
                for j in range(k):
                    row[cg[j]] += a0 * A0[j] + a1 * A1[j] + a2 * A2[j]


@njit(cache=True, nogil=True)
def _rest_joint(jt, jB, beta, bb, c, jc):  # pragma: no cover
    r"""``jc [3]`` = rest joint ``c`` of body ``bb``: :math:`\mathcal J_c \bar x + \mathcal J_c \mathbf B\, \beta_{bb}`."""
    for a in range(3):
        v = jt[c, a]
        for l in range(beta.shape[1]):
            v += jB[c, a, l] * beta[bb, l]
        jc[a] = v


@njit(parallel=True, cache=True, nogil=True)
def joint_blocks(R, jt, jB, beta, par, sw, A, b):  # pragma: no cover
    r""":func:`pliks_ref.system.weighted_joint_blocks`: ``A [B, 23, 3, 12 + nb]``, ``b [B, 23, 3]`` (zeroed by the caller)
    from ``R [B, 24, 3, 3]``, the rest joints :math:`\mathcal J \bar x` ``jt [24, 3]`` + ``jB [24, 3, nb]`` times
    ``beta [B, nb]``, the ``par [24]`` parents and ``sw [B]`` :math:`= \sqrt{\omega_J}`; block columns
    :math:`[\omega_c, \omega_p, \delta\beta, t_c, t_p]` (:func:`pliks_ref.system.joint_blocks`)."""
    B, nb = beta.shape[0], beta.shape[1]
    for bb in prange(B):
        jc, pc, pp = np.empty(3), np.empty(3), np.empty(3)  # per thread
        s = sw[bb]
        for g in range(23):
            c, p = g + 1, par[g + 1]
            _rest_joint(jt, jB, beta, bb, c, jc)
            for a in range(3):
                pc[a] = R[bb, c, a, 0] * jc[0] + R[bb, c, a, 1] * jc[1] + R[bb, c, a, 2] * jc[2]
                pp[a] = R[bb, p, a, 0] * jc[0] + R[bb, p, a, 1] * jc[1] + R[bb, p, a, 2] * jc[2]
            Ab = A[bb, g]
            Ab[0, 1], Ab[0, 2], Ab[1, 0], Ab[1, 2], Ab[2, 0], Ab[2, 1] = s * pc[2], -s * pc[1], -s * pc[2], s * pc[0], \
                s * pc[1], -s * pc[0]  # -[pc]x
            Ab[0, 4], Ab[0, 5], Ab[1, 3], Ab[1, 5], Ab[2, 3], Ab[2, 4] = -s * pp[2], s * pp[1], s * pp[2], -s * pp[0], \
                -s * pp[1], s * pp[0]  # [pp]x
            for a in range(3):
                for l in range(nb):
                    v = 0.0
                    for e in range(3):
                        v += (R[bb, c, a, e] - R[bb, p, a, e]) * jB[c, e, l]
                    Ab[a, 6 + l] = s * v
                Ab[a, 6 + nb + a] = s
                Ab[a, 9 + nb + a] = -s
                b[bb, g, a] = -s * (pc[a] - pp[a])


@njit(parallel=True, cache=True, nogil=True)
def joint_chord(Rx, jt, jB, beta, t, par, sw, cols, A, r):  # pragma: no cover
    r"""``r [B, P] += A^T e`` with the joint rows' chord residual :math:`e_c = -\sqrt{\omega_J}\, g_c`
    (:func:`pliks_ref.reprojection.chord_joint_gaps`): ``Rx [B, 24, 3, 3]`` the exact rotations, the rest joints at
    ``beta [B, nb]`` (the linearisation shape plus the step's), ``t [B, 24, 3]`` the step's translations, ``A`` and
    ``cols`` the weighted blocks (:func:`joint_blocks`)."""
    B, nb, k = beta.shape[0], beta.shape[1], A.shape[3]
    for bb in prange(B):
        jc, e = np.empty(3), np.empty(3)  # per thread
        for g in range(23):
            c, p = g + 1, par[g + 1]
            _rest_joint(jt, jB, beta, bb, c, jc)
            for a in range(3):
                gap = (Rx[bb, c, a, 0] - Rx[bb, p, a, 0]) * jc[0] + (Rx[bb, c, a, 1] - Rx[bb, p, a, 1]) * jc[1] \
                    + (Rx[bb, c, a, 2] - Rx[bb, p, a, 2]) * jc[2] + t[bb, c, a] - t[bb, p, a]
                e[a] = -sw[bb] * gap
            for i in range(k):
                r[bb, cols[g, i]] += A[bb, g, 0, i] * e[0] + A[bb, g, 1, i] * e[1] + A[bb, g, 2, i] * e[2]
