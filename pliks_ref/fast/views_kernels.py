r"""Numba kernels of :mod:`pliks_ref.fast.views`: multi-view PLIKS in the world frame (CPU, float64, no autograd).

View c's two DLT rows of vertex i, :math:`q_{cir}^\top (R_c X_i + t_c) = 0` with :math:`q_{cir} = w_{ci}(K_{c,r} -
u_{cir} e_3)`, are :math:`g^\top X_i + o` in the world frame (:math:`g = R_c^\top q_{cir}`, :math:`o = q_{cir}^\top
t_c`). Summed over the views and rows, vertex i's share of the objective is

.. math::
    \textstyle\sum_{cr} (g^\top X_i + o)^2 = X_i^\top Q_i X_i + 2\,l_i^\top X_i + \mathrm{const},\qquad
    Q_i = \sum_{cr} g g^\top,\ l_i = \sum_{cr} g\,o,

and with the Cholesky factor :math:`Q_i = L_i L_i^\top` (columns :math:`\ell_{ik}`, :math:`k < 3`) and
:math:`L_i \beta_i = l_i` (:math:`l_i` lies in the range of :math:`Q_i`) it is :math:`\sum_k (\ell_{ik}^\top X_i +
\beta_{ik})^2`: three world-frame rows per vertex, however many views see it. :func:`view_rows` forms them, one pass
over the views; :func:`moments_rows` and :func:`refine_rows` are :mod:`.numba_kernels`' ``moments`` and ``refine``
with these rows (and their offsets :math:`\beta_{ik}` on the right-hand side) instead of a camera's two. The multi-view
cost is then one single-view solve plus the pass over the views, instead of C single-view solves.
"""
import numpy as np
from numba import njit, prange

from .numba_kernels import _blend, _gram_upper, _load3, _model_verts, _outer_4x3, _refine_out  # shared

FM = {"contract", "reassoc"}  # as numba_kernels: FMA contraction and reassociation, no nnan/ninf
TILE = 128  # vertices per tile (SIMD lanes), as numba_kernels
PIVOT_TOL = 1e-13  # a pivot below this share of trace(Q) is a zero (rank < 3: a vertex seen by one view)


@njit(parallel=True, cache=True, fastmath=FM, nogil=True)
def view_rows(order, uv, w, K, Rc, tc, L, bo):  # pragma: no cover
    r"""World-frame rows ``L [B, 3, 3, n]`` (row k, coordinate, vertex) and offsets ``bo [B, 3, n]`` (module docstring).

    ``order [n]``: group position -> index into ``uv [B, C, n, 2]`` / ``w [B, C, n]`` (``[B, C, 0]``: all ones);
    ``K``, ``Rc [B, C, 3, 3]``, ``tc [B, C, 3]``. Outputs in group order; a vertex no view sees has zero rows. The sums
    over the views run over all vertices at once (SIMD over the vertices), then the 3 x 3 factorisations.
    """
    B, C, n = uv.shape[0], uv.shape[1], order.shape[0]
    for b in prange(B):
        A = np.zeros((9, n))  # Q (6 entries) and l (3) per vertex
        U = np.empty((2, n))  # one view's pixels and confidences in group order (contiguous: SIMD below)
        Wv = np.ones(n)
        for c in range(C):
            for p in range(n):
                vi = order[p]
                U[0, p], U[1, p] = uv[b, c, vi, 0], uv[b, c, vi, 1]
                if w.shape[2]:
                    Wv[p] = w[b, c, vi]
            for r in range(2):
                k0, k1, k2 = K[b, c, r, 0], K[b, c, r, 1], K[b, c, r, 2]
                t0, t1, t2 = tc[b, c, 0], tc[b, c, 1], tc[b, c, 2]
                for p in range(n):
                    wi = Wv[p]
                    qa, qb, qc = wi * k0, wi * k1, wi * (k2 - U[r, p])
                    g0 = Rc[b, c, 0, 0] * qa + Rc[b, c, 1, 0] * qb + Rc[b, c, 2, 0] * qc
                    g1 = Rc[b, c, 0, 1] * qa + Rc[b, c, 1, 1] * qb + Rc[b, c, 2, 1] * qc
                    g2 = Rc[b, c, 0, 2] * qa + Rc[b, c, 1, 2] * qb + Rc[b, c, 2, 2] * qc
                    o = qa * t0 + qb * t1 + qc * t2
                    A[0, p] += g0 * g0
                    A[1, p] += g0 * g1
                    A[2, p] += g0 * g2
                    A[3, p] += g1 * g1
                    A[4, p] += g1 * g2
                    A[5, p] += g2 * g2
                    A[6, p] += g0 * o
                    A[7, p] += g1 * o
                    A[8, p] += g2 * o
        for p in range(n):  # Q = L L^T (lower), L beta = l; a pivot below tol is a zero (its column and offset 0)
            q00, q01, q02, q11, q12, q22 = A[0, p], A[1, p], A[2, p], A[3, p], A[4, p], A[5, p]
            tol = PIVOT_TOL * (q00 + q11 + q22)
            a00 = np.sqrt(q00) if q00 > tol else 0.0
            i0 = 1.0 / a00 if a00 > 0.0 else 0.0
            a10, a20, b0 = q01 * i0, q02 * i0, A[6, p] * i0
            d1 = q11 - a10 * a10
            a11 = np.sqrt(d1) if d1 > tol else 0.0
            i1 = 1.0 / a11 if a11 > 0.0 else 0.0
            a21, b1 = (q12 - a20 * a10) * i1, (A[7, p] - a10 * b0) * i1
            d2 = q22 - a20 * a20 - a21 * a21
            a22 = np.sqrt(d2) if d2 > tol else 0.0
            i2 = 1.0 / a22 if a22 > 0.0 else 0.0
            b2 = (A[8, p] - a20 * b0 - a21 * b1) * i2
            L[b, 0, 0, p], L[b, 0, 1, p], L[b, 0, 2, p] = a00, a10, a20  # column k of L is row k here
            L[b, 1, 0, p], L[b, 1, 1, p], L[b, 1, 2, p] = 0.0, a11, a21
            L[b, 2, 0, p], L[b, 2, 1, p], L[b, 2, 2, p] = 0.0, 0.0, a22
            bo[b, 0, p], bo[b, 1, p], bo[b, 2, p] = b0, b1, b2


@njit(parallel=True, cache=True, fastmath=FM, nogil=True)
def moments_rows(xg, sdT, gptr, gjptr, gj, gpptr, gpid, gpa, gpb, woff, Wf, L, bo, R, S, VU, BB, UB):  # pragma: no cover
    r"""The moments of :mod:`.numba_kernels`' ``moments`` (same outputs, zeroed on entry) for the rows ``L`` and
    offsets ``bo`` of :func:`view_rows` (group order, like ``xg [B, 3, n]``, ``sdT [3, nb, n]``).

    Per vertex, with :math:`y_k = \tilde R_{b,i}^\top \ell_k`, :math:`a_k = \mathbf B_i^\top y_k` and
    :math:`b_k = \ell_k^\top c_i + \beta_k`: ``[BB, UB] += sum_k [a_k; b_k][a_k; b_k]^T``, ``VU_j += W_ij h_i (x)
    [sum_k l_k a_k^T, sum_k l_k b_k]`` and ``S_jl += W_ij W_il Q_i (x) h_i h_i^T`` with the 6 entries of
    :math:`Q_i = \sum_k \ell_k \ell_k^\top` (so ``S`` needs no conversion: the assembly reads it as it is).
    """
    B, nb, G = L.shape[0], sdT.shape[1], gptr.shape[0] - 1
    m3 = 3 * nb + 3
    nA = (nb + 4) // 4 * 4  # rows of Ab ([a; b], nb + 1) padded to a multiple of 4 (zero rows)
    T_ = TILE
    for b in prange(B):
        x = np.empty((4, T_))
        lk = np.empty((3, 3, T_))
        Rb = np.empty((9, T_))
        c = np.empty((3, T_))
        y = np.empty((3, 3, T_))
        Ab = np.zeros((nA, 3, T_))
        gq = np.empty((m3, T_))
        Q6 = np.empty((6, T_))
        Hu = np.empty((10, T_))
        L6 = np.empty((6, T_))
        L4 = np.empty((4, T_))
        S6 = np.zeros((S.shape[1], 60))
        ABl = np.zeros((nA, nA))
        for g in range(G):
            g0, ng, j0, k = gptr[g], gptr[g + 1] - gptr[g], gjptr[g], gjptr[g + 1] - gjptr[g]
            for t0 in range(g0, g0 + ng, T_):
                m = min(T_, g0 + ng - t0)
                _load3(xg, b, t0, m, x)
                for i in range(m):
                    x[3, i] = 1.0
                for r in range(3):
                    for a in range(3):
                        for i in range(m):
                            lk[r, a, i] = L[b, r, a, t0 + i]
                _blend(R, b, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, Rb)
                for a in range(3):
                    for i in range(m):
                        c[a, i] = Rb[3 * a, i] * x[0, i] + Rb[3 * a + 1, i] * x[1, i] + Rb[3 * a + 2, i] * x[2, i]
                for r in range(3):
                    for d in range(3):
                        for i in range(m):
                            y[r, d, i] = Rb[d, i] * lk[r, 0, i] + Rb[3 + d, i] * lk[r, 1, i] + Rb[6 + d, i] * lk[r, 2, i]
                    for i in range(m):
                        Ab[nb, r, i] = lk[r, 0, i] * c[0, i] + lk[r, 1, i] * c[1, i] + lk[r, 2, i] * c[2, i] \
                            + bo[b, r, t0 + i]
                for l in range(nb):
                    for i in range(m):
                        s0, s1, s2 = sdT[0, l, t0 + i], sdT[1, l, t0 + i], sdT[2, l, t0 + i]
                        Ab[l, 0, i] = s0 * y[0, 0, i] + s1 * y[0, 1, i] + s2 * y[0, 2, i]
                        Ab[l, 1, i] = s0 * y[1, 0, i] + s1 * y[1, 1, i] + s2 * y[1, 2, i]
                        Ab[l, 2, i] = s0 * y[2, 0, i] + s1 * y[2, 1, i] + s2 * y[2, 2, i]
                for a in range(3):  # gq = [sum_k l_k a_k^T (a, l), sum_k l_k b_k (a)]
                    for l in range(nb + 1):
                        o = a * nb + l if l < nb else 3 * nb + a
                        for i in range(m):
                            gq[o, i] = lk[0, a, i] * Ab[l, 0, i] + lk[1, a, i] * Ab[l, 1, i] \
                                + lk[2, a, i] * Ab[l, 2, i]
                _gram_upper(Ab, nA, 3, m, ABl)  # [BB, UB] += Ab Ab^T (numba_kernels' blocks)
                kk = 0
                for a in range(3):  # Q's 6 entries (the assembly's order) and h h^T's 10
                    for a2 in range(a, 3):
                        for i in range(m):
                            Q6[kk, i] = lk[0, a, i] * lk[0, a2, i] + lk[1, a, i] * lk[1, a2, i] \
                                + lk[2, a, i] * lk[2, a2, i]
                        kk += 1
                kk = 0
                for e1 in range(4):
                    for e2 in range(e1, 4):
                        for i in range(m):
                            Hu[kk, i] = x[e1, i] * x[e2, i]
                        kk += 1
                for pp in range(gpptr[g], gpptr[g + 1]):  # S_jl[s, t] += sum_i W_ij W_il Q_s Hu_t, 3 x 2 blocks
                    wa, wb = woff[g] + gpa[pp] * ng + (t0 - g0), woff[g] + gpb[pp] * ng + (t0 - g0)
                    for s6 in range(6):
                        for i in range(m):
                            L6[s6, i] = Wf[wa + i] * Wf[wb + i] * Q6[s6, i]
                    Sp = S6[gpid[pp]]
                    for s in range(0, 6, 3):
                        for t in range(0, 10, 2):
                            s00 = s01 = s10 = s11 = s20 = s21 = 0.0
                            for i in range(m):
                                a0, a1, a2 = L6[s + 0, i], L6[s + 1, i], L6[s + 2, i]
                                c0, c1 = Hu[t + 0, i], Hu[t + 1, i]
                                s00 += a0 * c0
                                s01 += a0 * c1
                                s10 += a1 * c0
                                s11 += a1 * c1
                                s20 += a2 * c0
                                s21 += a2 * c1
                            Sp[(s + 0) * 10 + t + 0] += s00
                            Sp[(s + 0) * 10 + t + 1] += s01
                            Sp[(s + 1) * 10 + t + 0] += s10
                            Sp[(s + 1) * 10 + t + 1] += s11
                            Sp[(s + 2) * 10 + t + 0] += s20
                            Sp[(s + 2) * 10 + t + 1] += s21
                for a in range(k):  # VU_j[f, kk] += sum_i W_ij h_f gq_kk: 4 x 3 blocks
                    wo = woff[g] + a * ng + (t0 - g0)
                    Vj = VU[b, gj[j0 + a]]
                    for f in range(4):
                        for i in range(m):
                            L4[f, i] = Wf[wo + i] * x[f, i]
                    _outer_4x3(Vj, L4, gq, m3, m)
        for l in range(nb):
            UB[b, l] = ABl[l, nb]
            for l2 in range(l, nb):
                BB[b, l, l2] = BB[b, l2, l] = ABl[l, l2]
        for p in range(S.shape[1]):
            for e in range(60):
                S[b, p, e] = S6[p, e]


@njit(parallel=True, cache=True, fastmath=FM, nogil=True)
def refine_rows(xg, sdbg, gptr, gjptr, gj, woff, Wf, L, bo, R, Rx, Rs, t, U, Y):  # pragma: no cover
    r"""``U [B, 24, 3, 4]`` and ``Y [B, 3, n]`` of :mod:`.numba_kernels`' ``refine`` (the refinement residual) for the
    rows of :func:`view_rows`: :math:`Q_i X_i + l_i = \sum_k \ell_k (\ell_k^\top X_i + \beta_k)` in place of a
    camera's :math:`Q_i X_i`; the model vertices :math:`X_i(x)` as there (group order throughout)."""
    B, G = L.shape[0], gptr.shape[0] - 1
    T_ = TILE
    for b in prange(B):
        x = np.empty((3, T_))
        sdb = np.empty((3, T_))
        Rb = np.empty((9, T_))
        X = np.empty((3, T_))
        QX = np.empty((3, T_))
        Ub = np.zeros((24, 3, 4))
        for g in range(G):
            g0, ng, j0, k = gptr[g], gptr[g + 1] - gptr[g], gjptr[g], gjptr[g + 1] - gjptr[g]
            for t0 in range(g0, g0 + ng, T_):
                m = min(T_, g0 + ng - t0)
                _load3(xg, b, t0, m, x)
                _load3(sdbg, b, t0, m, sdb)
                _blend(R, b, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, Rb)
                _model_verts(Rx, Rs, t, b, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, x, sdb, X)
                for a in range(3):
                    for i in range(m):
                        QX[a, i] = 0.0
                for r in range(3):  # QX = sum_k l_k (l_k^T X + beta_k)
                    for i in range(m):
                        l0, l1, l2 = L[b, r, 0, t0 + i], L[b, r, 1, t0 + i], L[b, r, 2, t0 + i]
                        rho = l0 * X[0, i] + l1 * X[1, i] + l2 * X[2, i] + bo[b, r, t0 + i]
                        QX[0, i] += l0 * rho
                        QX[1, i] += l1 * rho
                        QX[2, i] += l2 * rho
                _refine_out(Y, b, t0, Rb, QX, x, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, Ub)
        for j in range(24):
            for cc in range(3):
                for f in range(4):
                    U[b, j, cc, f] = Ub[j, cc, f]


@njit(parallel=True, cache=True, nogil=True)
def views_residual(verts, ids, uv, w, K, Rc, tc, res, zmin):  # pragma: no cover
    r"""The fit's report over the views: ``res [B]`` the w-weighted RMS pixel error over every (view, vertex), and
    ``zmin [B, C]`` the least camera depth of the vertices with ``w > 0`` (all of them for ``w [B, C, 0]``).

    ``verts [B, N, 3]`` world vertices, ``ids [n]`` the used ones; ``uv [B, C, n, 2]``; ``K``, ``Rc [B, C, 3, 3]``,
    ``tc [B, C, 3]``.
    """
    B, C, n = uv.shape[0], uv.shape[1], ids.shape[0]
    for b in prange(B):
        se, sw = 0.0, 0.0
        for c in range(C):
            zm = np.inf
            for k in range(n):
                wk = w[b, c, k] if w.shape[2] else 1.0
                X0, X1, X2 = verts[b, ids[k], 0], verts[b, ids[k], 1], verts[b, ids[k], 2]
                Y0 = Rc[b, c, 0, 0] * X0 + Rc[b, c, 0, 1] * X1 + Rc[b, c, 0, 2] * X2 + tc[b, c, 0]
                Y1 = Rc[b, c, 1, 0] * X0 + Rc[b, c, 1, 1] * X1 + Rc[b, c, 1, 2] * X2 + tc[b, c, 1]
                Y2 = Rc[b, c, 2, 0] * X0 + Rc[b, c, 2, 1] * X1 + Rc[b, c, 2, 2] * X2 + tc[b, c, 2]
                if wk > 0.0 or not w.shape[2]:
                    zm = min(zm, Y2)
                z = max(abs(Y2), 1e-12)
                du = (K[b, c, 0, 0] * Y0 + K[b, c, 0, 1] * Y1 + K[b, c, 0, 2] * Y2) / z - uv[b, c, k, 0]
                dv = (K[b, c, 1, 0] * Y0 + K[b, c, 1, 1] * Y1 + K[b, c, 1, 2] * Y2) / z - uv[b, c, k, 1]
                se += wk * (du * du + dv * dv)
                sw += wk
            zmin[b, c] = zm
        res[b] = np.sqrt(max(se / sw, 1e-300))
