r"""Fused numba kernels of the reprojection objective (:mod:`pliks_ref.reprojection`; CPU, no autograd).

The same numbers as the torch functions they replace on the fused path, in one loop over the vertices per body
(``prange`` over the batch): :func:`gn_rows` (:func:`pliks_ref.reprojection.gauss_newton_rows`), :func:`start_rows`
(the first pass's posing, :func:`pliks_ref.reprojection.rigid_translation` and :func:`gn_rows` together), the joint
rows' :func:`joint_blocks`, :func:`add_blocks` and :func:`joint_chord`, :func:`chord_limit` and :func:`rotate` (the
rotation update).
Compiled on first use, cached like :mod:`pliks_ref.fast.numba_kernels`.
"""
import numpy as np
from numba import njit, prange

from .skin_kernels import skin_transforms


@njit(cache=True, nogil=True)
def _rigid_t(S, SP, K, t):  # pragma: no cover
    r"""``t [3]``: :func:`pliks_ref.reprojection.rigid_solve`'s 3 x 3 system (Cramer's rule) of one body's rigid moments
    ``S [5]`` :math:`= \sum_i w_i^2 (1, u_i, v_i, u_i^2, v_i^2)` and ``SP [5, 3]`` (the same times :math:`P_i`), ``K [3,
    3]``; :math:`q q^\top = k k^\top - u (k e_3^\top + e_3 k^\top) + u^2 e_3 e_3^\top` per image row."""
    A = np.zeros((3, 3))
    r = np.zeros(3)
    for rr in range(2):
        k = K[rr]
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
        t[a] = (M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2]
                * M[2, 0]) + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])) / det


@njit(cache=True, nogil=True)
def _gn_body(X, col, o0, o1, o2, uv, K, Kinv, w, order, uvh, wg, D):  # pragma: no cover
    r"""One body of :func:`gn_rows` (all arguments that body's slices; ``w [n]`` or ``[0]``; ``uvh``, ``wg``, ``D [3,
    n]`` in group order): the vertex at group position k is ``X[:, col[k]]`` (``X [3, n]``: the input-order vertices
    transposed with ``col = order``, or vertices already in group order with ``col = arange(n)``). Returns ``(zref,
    zmin)``, the other outputs unset when ``zmin <= 0``."""
    n = X.shape[1]
    hw = w.shape[0] > 0
    zs, zm = 0.0, np.inf
    for i in range(n):
        z = X[2, i] + o2
        zs += z
        zm = min(zm, z)
    zr = zs / n
    if zm <= 0.0:
        return zr, zm
    k00, k01, k02, k10, k11, k12 = K[0, 0], K[0, 1], K[0, 2], K[1, 0], K[1, 1], K[1, 2]
    i00, i01, i10, i11 = Kinv[0, 0], Kinv[0, 1], Kinv[1, 0], Kinv[1, 1]
    for k in range(n):
        i, c = order[k], col[k]
        x0, x1, z = X[0, c] + o0, X[1, c] + o1, X[2, c] + o2
        iz = 1.0 / z
        u0 = (k00 * x0 + k01 * x1) * iz + k02
        u1 = (k10 * x0 + k11 * x1) * iz + k12
        uvh[k, 0], uvh[k, 1] = u0, u1
        wg[k] = (w[i] if hw else 1.0) * zr * iz
        r0, r1 = uv[i, 0] - u0, uv[i, 1] - u1
        D[0, k] = -z * (i00 * r0 + i01 * r1)
        D[1, k] = -z * (i10 * r0 + i11 * r1)
        D[2, k] = z  # the current depth (the shift's own z is 0): refine's chord step
    return zr, zm


@njit(parallel=True, cache=True, nogil=True)
def gn_rows(X, off, uv, K, Kinv, w, order, uvh, wg, D, zref, zmin):  # pragma: no cover
    r"""The Gauss-Newton inputs of the current vertices ``X [B, n, 3] + off [B, 3]`` (input order): ``uvh [B, n, 2]``
    :math:`= \pi(X_i)`, ``wg [B, n]`` :math:`= w_i \bar Z / Z_i`, ``D [B, 3, n]`` :math:`= -Z_i [K_{2 \times
    2}^{-1}(u_i - \hat u_i); 0]`, all three in the kernels' group order (the moments then read them in sequence),
    and ``zref [B]`` :math:`= \bar Z` (``order[k]`` = the input vertex at group position k; ``Kinv [B, 2, 2]`` the
    inverse of ``K``'s top-left block; ``w [B, n]`` or ``[B, 0]`` for ones). ``D``'s row 2 holds :math:`Z_i` in
    place of the shift's zero z: the refinement's chord step needs it (:func:`pliks_ref.fast.numba_kernels.refine`).
    ``zmin [B]``: the nearest depth (the caller raises when it is not positive; the other outputs are then
    meaningless)."""
    for b in prange(X.shape[0]):
        zref[b], zmin[b] = _gn_body(X[b].T, order, off[b, 0], off[b, 1], off[b, 2], uv[b], K[b], Kinv[b], w[b], order,
                                    uvh[b], wg[b], D[b])


@njit(parallel=True, cache=True, nogil=True, fastmath={"contract"})
def start_rows(Jt, Jsd, parents, Rw, beta, xg, order, gptr, gjptr, gj, woff, Wf, uv, K, Kinv, w, uvh, wg, D, zref,
               zmin):  # pragma: no cover
    r"""The first pass's Gauss-Newton inputs in one pass per body: the used vertices posed at ``Rw [B, 24, 3, 3]``,
    ``beta [B, nb]`` and a zero root translation (:func:`pliks_ref.fast.skin_kernels.skin_transforms`), their rigid
    translation to ``uv`` (:func:`_rigid_t`), then :func:`gn_rows` (same outputs) at the translated vertices.

    ``xg [B, 3, n]``: the shaped rest vertices in the kernels' group order, whose joint-set groups ``gptr, gjptr, gj,
    woff, Wf`` carry the skinning weights (the plan's, ``linear_model="blended"``): each group is posed joint by joint,
    over its vertices in one vectorised loop. Replaces posing the whole mesh,
    :func:`pliks_ref.reprojection.rigid_translation` and :func:`gn_rows` (three passes over memory, one here).
    """
    B, n, nj, G = Rw.shape[0], uv.shape[1], Jt.shape[0], gptr.shape[0] - 1
    hw = w.shape[1] > 0
    ar = np.arange(n)
    for b in prange(B):
        jr, Tt, jt, tr = np.empty((nj, 3)), np.empty((nj, 3)), np.empty((nj, 3)), np.empty(3)  # per thread
        P, t = np.zeros((3, n)), np.empty(3)  # the posed vertices, group order
        skin_transforms(Jt, Jsd, parents, Rw[b], beta[b], np.zeros(3), jr, jt, tr, Tt)
        xb = xg[b]
        for g in range(G):  # P = sum_j W_ij (Rw_j x_i + Tt_j)
            g0, g1, j0 = gptr[g], gptr[g + 1], gjptr[g]
            for a in range(gjptr[g + 1] - j0):
                wo = woff[g] + a * (g1 - g0) - g0
                j = gj[j0 + a]
                for c in range(3):
                    r0, r1, r2, tc = Rw[b, j, c, 0], Rw[b, j, c, 1], Rw[b, j, c, 2], Tt[j, c]
                    for i in range(g0, g1):
                        P[c, i] += Wf[wo + i] * (r0 * xb[0, i] + r1 * xb[1, i] + r2 * xb[2, i] + tc)
        s0 = s1 = s2 = s3 = s4 = 0.0  # the rigid moments, in registers
        p00 = p01 = p02 = p10 = p11 = p12 = p20 = p21 = p22 = p30 = p31 = p32 = p40 = p41 = p42 = 0.0
        for k in range(n):
            i = order[k]
            x, y, z = P[0, k], P[1, k], P[2, k]
            w2 = w[b, i] * w[b, i] if hw else 1.0
            m1, m2 = w2 * uv[b, i, 0], w2 * uv[b, i, 1]
            m3, m4 = m1 * uv[b, i, 0], m2 * uv[b, i, 1]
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
        _rigid_t(S, SP, K[b], t)
        zref[b], zmin[b] = _gn_body(P, ar, t[0], t[1], t[2], uv[b], K[b], Kinv[b], w[b], order, uvh[b], wg[b], D[b])


@njit(cache=True, nogil=True)
def chord_limit(x0, x1, om, limit, floor):  # pragma: no cover
    r""":func:`pliks_ref.reprojection.chord_limit` in place: ``x1 [B, P] = x0 + s (x1 - x0)``, :math:`s = \min(1,
    (\kappa \|\omega_0\| + \epsilon) / \|\omega_1 - \omega_0\|)` over the first ``om`` entries (``limit`` :math:`\kappa
    > 0`, ``floor`` :math:`\epsilon`)."""
    for b in range(x0.shape[0]):
        st = co = 0.0
        for k in range(om):
            d = x1[b, k] - x0[b, k]
            st += x0[b, k] * x0[b, k]
            co += d * d
        s = min((limit * np.sqrt(st) + floor) / max(np.sqrt(co), 1e-300), 1.0)
        for k in range(x0.shape[1]):
            x1[b, k] = x0[b, k] + s * (x1[b, k] - x0[b, k])


@njit(parallel=True, cache=True, nogil=True)
def rotate(omega, R, out):  # pragma: no cover
    r"""``out [B, J, 3, 3]`` :math:`= e^{[\omega]_\times} R`: :func:`pliks_ref.rotations.axis_angle_to_matrix` of
    ``omega [B, J, 3]`` (Rodrigues, the same Taylor branch below :math:`\theta^2 = 10^{-6}`) times ``R [B, J, 3, 3]``."""
    E = np.empty((omega.shape[0], omega.shape[1], 3, 3))
    for b in prange(omega.shape[0]):
        for j in range(omega.shape[1]):
            x, y, z = omega[b, j, 0], omega[b, j, 1], omega[b, j, 2]
            th2 = x * x + y * y + z * z
            if th2 < 1e-6:
                ca, cb = 1.0 - th2 / 6.0 + th2 * th2 / 120.0, 0.5 - th2 / 24.0 + th2 * th2 / 720.0
            else:
                th = np.sqrt(th2)
                ca, cb = np.sin(th) / th, (1.0 - np.cos(th)) / th2
            e = E[b, j]  # I + a [w]x + b [w]x^2, [w]x^2 = w w^T - th2 I
            e[0, 0], e[1, 1], e[2, 2] = 1.0 + cb * (x * x - th2), 1.0 + cb * (y * y - th2), 1.0 + cb * (z * z - th2)
            e[0, 1], e[1, 0] = -ca * z + cb * x * y, ca * z + cb * x * y
            e[0, 2], e[2, 0] = ca * y + cb * x * z, -ca * y + cb * x * z
            e[1, 2], e[2, 1] = -ca * x + cb * y * z, ca * x + cb * y * z
            for a in range(3):
                for c in range(3):
                    out[b, j, a, c] = e[a, 0] * R[b, j, 0, c] + e[a, 1] * R[b, j, 1, c] + e[a, 2] * R[b, j, 2, c]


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
    B, k = beta.shape[0], A.shape[3]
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
