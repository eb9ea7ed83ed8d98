r"""Fused numba kernels of :mod:`pliks_ref.structured` (CPU, float64, no autograd; imported only if numba is installed).

The same sums as the pure-torch code (``_moments_torch``, ``_refine_moments``, ``_assemble``,
``_pose`` + the residual of ``solve``), in loops: ``prange`` over the batch, per body one pass
over the vertices with the moments accumulated in place (no per-vertex tensors in memory).
Compiled on first use (~20 s) and cached next to this file (numba ``cache=True``: later
processes load it in well under a second).
"""
import numpy as np
from numba import njit, prange

FM = {"contract", "reassoc"}  # FMA contraction and reassociation (vectorised sums); no nnan/ninf


TILE = 64  # vertices per tile (the SIMD lanes of moments)


@njit(cache=True)
def _tmaps(R, b, T):  # pragma: no cover
    """``T [24, 6, 12]`` of body ``b`` (``structured._tmaps``): omega rows eps_abc R_be, t rows delta_ac at e = 3."""
    T[:, :, :] = 0.0
    for j in range(R.shape[1]):
        for a in range(3):
            for c in range(3):
                if a != c:
                    bb = 3 - a - c
                    sgn = (bb - a) * (c - a) * (c - bb) / 2.0  # Levi-Civita eps_{a bb c}
                    for e in range(3):
                        T[j, a, c * 4 + e] = sgn * R[b, j, bb, e]
            T[j, 3 + a, a * 4 + 3] = 1.0


@njit(parallel=True, cache=True)
def assemble(S, V, BB, U, UB, R, pj, pl, u3, u4, N, rhs):  # pragma: no cover
    """``N [B,P,P]``, ``rhs [B,P]`` (public order ``[omega, dbeta, t]``) from the moments (``structured._assemble``)."""
    B, nb, npair = BB.shape[0], BB.shape[1], pj.shape[0]
    o_t = 72 + nb
    for b in prange(B):
        T = np.empty((24, 6, 12))
        _tmaps(R, b, T)
        Sf = np.empty((12, 12))
        Z = np.empty((6, 12))
        for p in range(npair):
            j, l = pj[p], pl[p]
            for k in range(12):
                for k2 in range(12):
                    Sf[k, k2] = S[b, p, u3[k // 4, k2 // 4] * 10 + u4[k % 4, k2 % 4]]
            for x in range(6):
                for k2 in range(12):
                    s = 0.0
                    for k in range(12):
                        s += T[j, x, k] * Sf[k, k2]
                    Z[x, k2] = s
            for x in range(6):
                r = 3 * j + x if x < 3 else o_t + 3 * j + x - 3
                for y in range(6):
                    s = 0.0
                    for k2 in range(12):
                        s += Z[x, k2] * T[l, y, k2]
                    cidx = 3 * l + y if y < 3 else o_t + 3 * l + y - 3
                    N[b, r, cidx] = s
                    N[b, cidx, r] = s
        for j in range(24):
            for x in range(6):
                r = 3 * j + x if x < 3 else o_t + 3 * j + x - 3
                s = 0.0
                for k in range(12):
                    s += T[j, x, k] * U[b, j, k // 4, k % 4]
                rhs[b, r] = -s
                for m in range(nb):
                    s = 0.0
                    for k in range(12):
                        s += T[j, x, k] * V[b, j, k // 4, k % 4, m]
                    N[b, r, 72 + m] = s
                    N[b, 72 + m, r] = s
        for m in range(nb):
            rhs[b, 72 + m] = -UB[b, m]
            for m2 in range(nb):
                N[b, 72 + m, 72 + m2] = BB[b, m, m2]


@njit(parallel=True, cache=True, fastmath=FM)
def moments(tmplT, sdT, order, gptr, gjptr, gj, gpptr, gpid, gpa, gpb, woff, Wf, uv, w, K, R, beta,
                    S, VU, BB, UB):  # pragma: no cover
    """Moments ``S [B,np,60]``, ``VU [B,24,4,3nb+3]`` (V, then U), ``BB [B,nb,nb]``, ``UB [B,nb]`` (zeroed on entry).

    Vertices are grouped by their set of joints (``structured._groups``): ``tmplT [3, n]``,
    ``sdT [3, nb, n]`` in group order (``order`` maps to the input vertices), group ``g`` is
    ``gptr[g]:gptr[g+1]`` with joints ``gj[gjptr[g]:gjptr[g+1]]``, pairs ``gpid`` (local joints
    ``gpa <= gpb``) and weights ``Wf[woff[g] + a * n_g + i]``; inner loops run over a tile of a
    group's vertices. Per vertex, with DLT rows ``q_r``: ``y_r = Rb^T q_r``, ``a_r = B_i^T y_r``
    (its dbeta entries), ``b_r = q_r . c``; ``QG = sum_r q_r a_r^T``, ``Qc = sum_r q_r b_r``.
    """
    B, nb, G = uv.shape[0], sdT.shape[1], gptr.shape[0] - 1
    m3 = 3 * nb + 3
    T_ = TILE
    for b in prange(B):
        x = np.empty((4, T_))
        q = np.empty((2, 3, T_))
        Rb = np.empty((9, T_))
        c = np.empty((3, T_))
        y = np.empty((3, T_))
        At = np.empty((nb, 2 * T_))
        bt = np.empty(2 * T_)
        gq = np.empty((m3, T_))
        Mo = np.empty((4, T_))  # monomials w^2 (1, u, v, u^2 + v^2) of Q (see the end)
        S4 = np.zeros((S.shape[1], 40))
        Hu = np.empty((10, T_))
        F = np.empty((40, T_))
        wh = np.empty(T_)
        for g in range(G):
            g0, ng, j0, k = gptr[g], gptr[g + 1] - gptr[g], gjptr[g], gjptr[g + 1] - gjptr[g]
            for t0 in range(g0, g0 + ng, T_):
                m = min(T_, g0 + ng - t0)
                for a in range(3):
                    for i in range(m):
                        x[a, i] = tmplT[a, t0 + i]
                    for l in range(nb):
                        bl = beta[b, l]
                        for i in range(m):
                            x[a, i] += sdT[a, l, t0 + i] * bl
                for i in range(m):
                    x[3, i] = 1.0
                    vi = order[t0 + i]
                    wi = w[b, vi] if w.shape[1] else 1.0
                    for r in range(2):
                        q[r, 0, i] = K[b, r, 0] * wi
                        q[r, 1, i] = K[b, r, 1] * wi
                        q[r, 2, i] = (K[b, r, 2] - uv[b, vi, r]) * wi
                for e in range(9):
                    for i in range(m):
                        Rb[e, i] = 0.0
                for a in range(k):
                    wo = woff[g] + a * ng + (t0 - g0)
                    j = gj[j0 + a]
                    for e in range(9):
                        rje = R[b, j, e // 3, e % 3]
                        for i in range(m):
                            Rb[e, i] += Wf[wo + i] * rje
                for a in range(3):
                    for i in range(m):
                        c[a, i] = Rb[3 * a, i] * x[0, i] + Rb[3 * a + 1, i] * x[1, i] + Rb[3 * a + 2, i] * x[2, i]
                for r in range(2):
                    for d in range(3):
                        for i in range(m):
                            y[d, i] = Rb[d, i] * q[r, 0, i] + Rb[3 + d, i] * q[r, 1, i] + Rb[6 + d, i] * q[r, 2, i]
                    for l in range(nb):
                        for i in range(m):
                            At[l, r * T_ + i] = sdT[0, l, t0 + i] * y[0, i] + sdT[1, l, t0 + i] * y[1, i] \
                                + sdT[2, l, t0 + i] * y[2, i]
                    for i in range(m):
                        bt[r * T_ + i] = q[r, 0, i] * c[0, i] + q[r, 1, i] * c[1, i] + q[r, 2, i] * c[2, i]
                for a in range(3):
                    for l in range(nb):
                        for i in range(m):
                            gq[a * nb + l, i] = q[0, a, i] * At[l, i] + q[1, a, i] * At[l, T_ + i]
                    for i in range(m):
                        gq[3 * nb + a, i] = q[0, a, i] * bt[i] + q[1, a, i] * bt[T_ + i]
                for l in range(nb):  # BB += sum_r a_r a_r^T, UB += sum_r a_r b_r
                    for l2 in range(l, nb):
                        s = 0.0
                        for i in range(m):
                            s += At[l, i] * At[l2, i] + At[l, T_ + i] * At[l2, T_ + i]
                        BB[b, l, l2] += s
                    s = 0.0
                    for i in range(m):
                        s += At[l, i] * bt[i] + At[l, T_ + i] * bt[T_ + i]
                    UB[b, l] += s
                for i in range(m):
                    vi = order[t0 + i]
                    wi = w[b, vi] if w.shape[1] else 1.0
                    w2 = wi * wi
                    u0, u1 = uv[b, vi, 0], uv[b, vi, 1]
                    Mo[0, i] = w2
                    Mo[1, i] = w2 * u0
                    Mo[2, i] = w2 * u1
                    Mo[3, i] = w2 * (u0 * u0 + u1 * u1)
                kk = 0
                for e1 in range(4):
                    for e2 in range(e1, 4):
                        for i in range(m):
                            Hu[kk, i] = x[e1, i] * x[e2, i]
                        kk += 1
                for s4 in range(4):
                    for t in range(10):
                        for i in range(m):
                            F[s4 * 10 + t, i] = Mo[s4, i] * Hu[t, i]
                for pp in range(gpptr[g], gpptr[g + 1]):  # S_jl += sum_i W_ij W_il F_i
                    wa, wb = woff[g] + gpa[pp] * ng + (t0 - g0), woff[g] + gpb[pp] * ng + (t0 - g0)
                    for i in range(m):
                        wh[i] = Wf[wa + i] * Wf[wb + i]
                    Sp = S4[gpid[pp]]
                    for kk in range(40):
                        s = 0.0
                        for i in range(m):
                            s += wh[i] * F[kk, i]
                        Sp[kk] += s
                for a in range(k):  # VU_j[f] += sum_i W_ij h_f [QG, Qc]_i
                    wo = woff[g] + a * ng + (t0 - g0)
                    Vj = VU[b, gj[j0 + a]]
                    for f in range(4):
                        for i in range(m):
                            wh[i] = Wf[wo + i] * x[f, i]
                        for kk in range(m3):
                            s = 0.0
                            for i in range(m):
                                s += wh[i] * gq[kk, i]
                            Vj[f, kk] += s
        for l in range(nb):
            for l2 in range(l):
                BB[b, l, l2] = BB[b, l2, l]
        # Q = w^2 [sum_r K_r K_r^T - u (K_0 e3^T + e3 K_0^T) - v (K_1 e3^T + e3 K_1^T) + (u^2 + v^2) e3 e3^T]
        C = np.empty((4, 6))
        kk = 0
        for c1 in range(3):
            for c2 in range(c1, 3):
                C[0, kk] = K[b, 0, c1] * K[b, 0, c2] + K[b, 1, c1] * K[b, 1, c2]
                C[1, kk] = -(K[b, 0, c1] * (c2 == 2) + (c1 == 2) * K[b, 0, c2])
                C[2, kk] = -(K[b, 1, c1] * (c2 == 2) + (c1 == 2) * K[b, 1, c2])
                C[3, kk] = 1.0 if c1 == 2 and c2 == 2 else 0.0
                kk += 1
        for p in range(S.shape[1]):
            for s6 in range(6):
                for t in range(10):
                    S[b, p, s6 * 10 + t] = C[0, s6] * S4[p, t] + C[1, s6] * S4[p, 10 + t] \
                        + C[2, s6] * S4[p, 20 + t] + C[3, s6] * S4[p, 30 + t]


@njit(parallel=True, cache=True)
def pose_residual(tmpl, sd, Jt, Jsd, parents, vptr, vj, vw, Rw, beta, t0, ids, uv, w, K, verts, joints, transl,
                  res, zmin):  # pragma: no cover
    """Pose the full mesh from world rotations and report the fit (``structured._pose`` + the residual of ``solve``).

    Rest joints ``Jt + Jsd beta`` (the regressor applied to template and shape dirs), the chain
    ``g_k = g_p + Rw_p (j_k - j_p)``, ``transl = t_0 - (j_0 - Rw_0 j_0)``, skinning transforms
    ``[Rw_k, g_k + transl - Rw_k j_k]``; then for the used vertices ``ids`` (``uv [B,n,2]``,
    ``w [B,n]`` or ``[B,0]``): the w-weighted RMS pixel error ``res [B]`` and the least depth ``zmin [B]``.
    """
    B, N, nb, nj = beta.shape[0], tmpl.shape[0], sd.shape[2], Jt.shape[0]
    for b in prange(B):
        jr = np.empty((nj, 3))
        Tt = np.empty((nj, 3))
        for k in range(nj):
            for a in range(3):
                s = Jt[k, a]
                for l in range(nb):
                    s += Jsd[k, a, l] * beta[b, l]
                jr[k, a] = s
        for a in range(3):
            transl[b, a] = t0[b, a] - jr[0, a] + Rw[b, 0, a, 0] * jr[0, 0] + Rw[b, 0, a, 1] * jr[0, 1] \
                + Rw[b, 0, a, 2] * jr[0, 2]
            joints[b, 0, a] = jr[0, a] + transl[b, a]
        for k in range(1, nj):
            p = parents[k]
            for a in range(3):
                joints[b, k, a] = joints[b, p, a] + Rw[b, p, a, 0] * (jr[k, 0] - jr[p, 0]) \
                    + Rw[b, p, a, 1] * (jr[k, 1] - jr[p, 1]) + Rw[b, p, a, 2] * (jr[k, 2] - jr[p, 2])
        for k in range(nj):
            for a in range(3):
                Tt[k, a] = joints[b, k, a] - (Rw[b, k, a, 0] * jr[k, 0] + Rw[b, k, a, 1] * jr[k, 1]
                                              + Rw[b, k, a, 2] * jr[k, 2])
        for i in range(N):
            v0, v1, v2 = tmpl[i, 0], tmpl[i, 1], tmpl[i, 2]
            for l in range(nb):
                v0 += sd[i, 0, l] * beta[b, l]
                v1 += sd[i, 1, l] * beta[b, l]
                v2 += sd[i, 2, l] * beta[b, l]
            o0 = o1 = o2 = 0.0
            for e in range(vptr[i], vptr[i + 1]):
                j, ww = vj[e], vw[e]
                o0 += ww * (Rw[b, j, 0, 0] * v0 + Rw[b, j, 0, 1] * v1 + Rw[b, j, 0, 2] * v2 + Tt[j, 0])
                o1 += ww * (Rw[b, j, 1, 0] * v0 + Rw[b, j, 1, 1] * v1 + Rw[b, j, 1, 2] * v2 + Tt[j, 1])
                o2 += ww * (Rw[b, j, 2, 0] * v0 + Rw[b, j, 2, 1] * v1 + Rw[b, j, 2, 2] * v2 + Tt[j, 2])
            verts[b, i, 0], verts[b, i, 1], verts[b, i, 2] = o0, o1, o2
        se, sw, zm = 0.0, 0.0, np.inf
        for k in range(ids.shape[0]):
            X0, X1, X2 = verts[b, ids[k], 0], verts[b, ids[k], 1], verts[b, ids[k], 2]
            zm = min(zm, X2)
            z = max(abs(X2), 1e-12)
            du = (K[b, 0, 0] * X0 + K[b, 0, 1] * X1 + K[b, 0, 2] * X2) / z - uv[b, k, 0]
            dv = (K[b, 1, 0] * X0 + K[b, 1, 1] * X1 + K[b, 1, 2] * X2) / z - uv[b, k, 1]
            wk = w[b, k] if w.shape[1] else 1.0
            se += wk * (du * du + dv * dv)
            sw += wk
        res[b] = np.sqrt(max(se / sw, 1e-300))
        zmin[b] = zm


@njit(parallel=True, cache=True, fastmath=FM)
def refine(tmplT, sdT, order, gptr, gjptr, gj, woff, Wf, uv, w, K, R, beta, omega, dbeta, t, U,
           UB):  # pragma: no cover
    """``U [B,24,3,4]``, ``UB [B,nb]`` of the linear-model vertices :math:`X_i(x)`: the refinement residual.

    Same vertex layout as :func:`moments` (joint-set groups, SIMD over a tile's vertices); ``UB`` zeroed on entry.
    """
    B, nb, G = uv.shape[0], sdT.shape[1], gptr.shape[0] - 1
    T_ = TILE
    for b in prange(B):
        x = np.empty((4, T_))
        sdb = np.empty((3, T_))
        q = np.empty((2, 3, T_))
        Rb = np.empty((9, T_))
        X = np.empty((3, T_))
        p = np.empty((3, T_))
        QX = np.empty((3, T_))
        y = np.empty((3, T_))
        wh = np.empty(T_)
        Ub = np.zeros((24, 3, 4))
        for g in range(G):
            g0, ng, j0, k = gptr[g], gptr[g + 1] - gptr[g], gjptr[g], gjptr[g + 1] - gjptr[g]
            for t0 in range(g0, g0 + ng, T_):
                m = min(T_, g0 + ng - t0)
                for a in range(3):
                    for i in range(m):
                        x[a, i] = tmplT[a, t0 + i]
                        sdb[a, i] = 0.0
                    for l in range(nb):
                        bl, dl = beta[b, l], dbeta[b, l]
                        for i in range(m):
                            x[a, i] += sdT[a, l, t0 + i] * bl
                            sdb[a, i] += sdT[a, l, t0 + i] * dl
                for i in range(m):
                    x[3, i] = 1.0
                    vi = order[t0 + i]
                    wi = w[b, vi] if w.shape[1] else 1.0
                    for r in range(2):
                        q[r, 0, i] = K[b, r, 0] * wi
                        q[r, 1, i] = K[b, r, 1] * wi
                        q[r, 2, i] = (K[b, r, 2] - uv[b, vi, r]) * wi
                for e in range(9):
                    for i in range(m):
                        Rb[e, i] = 0.0
                for a in range(3):
                    for i in range(m):
                        X[a, i] = 0.0
                for a in range(k):  # X = sum_j W_ij ((I + [w_j]x) R_j x + t_j) + Rb B dbeta
                    wo = woff[g] + a * ng + (t0 - g0)
                    j = gj[j0 + a]
                    for e in range(9):
                        rje = R[b, j, e // 3, e % 3]
                        for i in range(m):
                            Rb[e, i] += Wf[wo + i] * rje
                    for c in range(3):
                        r0, r1, r2 = R[b, j, c, 0], R[b, j, c, 1], R[b, j, c, 2]
                        for i in range(m):
                            p[c, i] = r0 * x[0, i] + r1 * x[1, i] + r2 * x[2, i]
                    o0, o1, o2 = omega[b, j, 0], omega[b, j, 1], omega[b, j, 2]
                    t0_, t1_, t2_ = t[b, j, 0], t[b, j, 1], t[b, j, 2]
                    for i in range(m):
                        ww = Wf[wo + i]
                        X[0, i] += ww * (p[0, i] + (o1 * p[2, i] - o2 * p[1, i]) + t0_)
                        X[1, i] += ww * (p[1, i] + (o2 * p[0, i] - o0 * p[2, i]) + t1_)
                        X[2, i] += ww * (p[2, i] + (o0 * p[1, i] - o1 * p[0, i]) + t2_)
                for a in range(3):
                    for i in range(m):
                        X[a, i] += Rb[3 * a, i] * sdb[0, i] + Rb[3 * a + 1, i] * sdb[1, i] \
                            + Rb[3 * a + 2, i] * sdb[2, i]
                for i in range(m):
                    r0 = q[0, 0, i] * X[0, i] + q[0, 1, i] * X[1, i] + q[0, 2, i] * X[2, i]
                    r1 = q[1, 0, i] * X[0, i] + q[1, 1, i] * X[1, i] + q[1, 2, i] * X[2, i]
                    QX[0, i] = q[0, 0, i] * r0 + q[1, 0, i] * r1
                    QX[1, i] = q[0, 1, i] * r0 + q[1, 1, i] * r1
                    QX[2, i] = q[0, 2, i] * r0 + q[1, 2, i] * r1
                for d in range(3):
                    for i in range(m):
                        y[d, i] = Rb[d, i] * QX[0, i] + Rb[3 + d, i] * QX[1, i] + Rb[6 + d, i] * QX[2, i]
                for l in range(nb):
                    s = 0.0
                    for i in range(m):
                        s += sdT[0, l, t0 + i] * y[0, i] + sdT[1, l, t0 + i] * y[1, i] + sdT[2, l, t0 + i] * y[2, i]
                    UB[b, l] += s
                for a in range(k):
                    wo = woff[g] + a * ng + (t0 - g0)
                    j = gj[j0 + a]
                    for f in range(4):
                        for i in range(m):
                            wh[i] = Wf[wo + i] * x[f, i]
                        for c in range(3):
                            s = 0.0
                            for i in range(m):
                                s += wh[i] * QX[c, i]
                            Ub[j, c, f] += s
        for j in range(24):
            for c in range(3):
                for f in range(4):
                    U[b, j, c, f] = Ub[j, c, f]
