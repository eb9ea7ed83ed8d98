r"""Fused numba kernels of :mod:`pliks_ref.fast` (CPU, float64, no autograd; imported only if numba is installed).

The same sums as the pure-torch code (``torch_moments._moments_torch``, ``solver._refine_moments``,
``solver._assemble``), in loops: ``prange`` over the batch, per body one pass over the vertices with the moments accumulated in place (no
per-vertex tensors in memory). The parts that are plain GEMMs over the batch stay outside, in torch/MKL: the shaped
vertices :math:`\bar x + \mathbf B\beta` (``plan._xg``) and the refinement's
:math:`u_\beta = \sum_i \mathbf B_i^\top y_i` (summed inside ``refine`` instead when its ``Y`` would exceed
``solver.Y_REUSED``). The posing and the fit's report: :mod:`.skin_kernels`.
Compiled on first use (~20 s) and cached next to this file (numba ``cache=True``: later
processes load it in well under a second).
"""
import numpy as np
from numba import njit, prange

from .cholesky import chol_resolve, chol_solve, padded  # noqa: F401  (the fused path's factorisations)

FM = {"contract", "reassoc"}  # FMA contraction and reassociation (vectorised sums); no nnan/ninf


TILE = 128  # vertices per tile (the SIMD lanes of moments; 128 measured ~7 % faster than 64 on AVX2)


@njit(cache=True)
def _tcompact(R, b, Tk, Tv):  # pragma: no cover
    """The omega rows of body ``b``'s maps ``T_j`` (``solver._tmaps``: eps_abc R_be at k = 4c + e) by their 6 nonzeros:
    indices ``Tk [24, 3, 6]`` and values ``Tv [24, 3, 6]``; a t row ``3 + a`` is the single 1 at k = 4a + 3."""
    for j in range(R.shape[1]):
        for a in range(3):
            n = 0
            for c in range(3):
                if a != c:
                    bb = 3 - a - c
                    sgn = (bb - a) * (c - a) * (c - bb) / 2.0  # Levi-Civita eps_{a bb c}
                    for e in range(3):
                        Tk[j, a, n] = c * 4 + e
                        Tv[j, a, n] = sgn * R[b, j, bb, e]
                        n += 1


@njit(inline="always")
def _load3(src, b, t0, m, dst):  # pragma: no cover
    """``dst[a, i] = src[b, a, t0 + i]`` for ``a < 3``, ``i < m``: a tile of a ``[B, 3, n]`` group-order array."""
    for a in range(3):
        for i in range(m):
            dst[a, i] = src[b, a, t0 + i]


@njit(inline="always")
def _tile_rows(order, w, uv, K, b, t0, m, x, q):  # pragma: no cover
    """Per tile (shared by ``moments`` and ``refine``): ``x[3] = 1`` and the weighted DLT rows
    ``q[r] = w_i (K_r - u_ir e_3)`` of the tile's vertices."""
    for i in range(m):
        x[3, i] = 1.0
        vi = order[t0 + i]
        wi = w[b, vi] if w.shape[1] else 1.0
        for r in range(2):
            q[r, 0, i] = K[b, r, 0] * wi
            q[r, 1, i] = K[b, r, 1] * wi
            q[r, 2, i] = (K[b, r, 2] - uv[b, vi, r]) * wi


@njit(inline="always")
def _blend(R, b, Wf, woff_g, ng, t0g, gj, j0, k, m, Rb):  # pragma: no cover
    """``Rb [9, m] = sum_j W_ij R_j`` over the tile's vertices (the group's k joints; ``t0g``: the tile's offset in
    its group)."""
    for e in range(9):
        for i in range(m):
            Rb[e, i] = 0.0
    for a in range(k):
        wo = woff_g + a * ng + t0g
        j = gj[j0 + a]
        for e in range(9):
            rje = R[b, j, e // 3, e % 3]
            for i in range(m):
                Rb[e, i] += Wf[wo + i] * rje


@njit(inline="always")
def _model_verts(Rx, Rs, t, b, Wf, woff_g, ng, t0g, gj, j0, k, m, x, sdb, X):  # pragma: no cover
    r"""The refinement's model vertices ``X [3, m]`` :math:`= \sum_j W_{ij} (R^x_j \tilde x_i + R^s_j \mathbf B_i
    \delta\beta + t_j)` of the tile (``x``: :math:`\tilde x`, ``sdb``: :math:`\mathbf B_i \delta\beta`)."""
    for c in range(3):
        for i in range(m):
            X[c, i] = 0.0
    for a in range(k):
        wo = woff_g + a * ng + t0g
        j = gj[j0 + a]
        for c in range(3):
            r0, r1, r2 = Rx[b, j, c, 0], Rx[b, j, c, 1], Rx[b, j, c, 2]
            s0, s1, s2, tc = Rs[b, j, c, 0], Rs[b, j, c, 1], Rs[b, j, c, 2], t[b, j, c]
            for i in range(m):
                X[c, i] += Wf[wo + i] * (r0 * x[0, i] + r1 * x[1, i] + r2 * x[2, i]
                                         + s0 * sdb[0, i] + s1 * sdb[1, i] + s2 * sdb[2, i] + tc)


@njit(inline="always")
def _refine_out(Y, b, t0, Rb, QX, x, Wf, woff_g, ng, t0g, gj, j0, k, m, Ub):  # pragma: no cover
    r"""The refinement's outputs of a tile from :math:`Q_i X_i` (``QX [3, m]``): ``Y[b, :, t0:t0+m] = Rb^T QX`` (then
    :math:`u_\beta = \sum_i \mathbf B_i^\top y_i`, one GEMM) and the ``Ub`` blocks (:func:`_refine_u`)."""
    for d in range(3):
        for i in range(m):
            Y[b, d, t0 + i] = Rb[d, i] * QX[0, i] + Rb[3 + d, i] * QX[1, i] + Rb[6 + d, i] * QX[2, i]
    _refine_u(QX, x, Wf, woff_g, ng, t0g, gj, j0, k, m, Ub)


@njit(inline="always")
def _refine_ub(sdT, t0, Rb, QX, m, y, ub):  # pragma: no cover
    r"""``ub [nb] +=`` :math:`\sum_i \mathbf B_i^\top y_i` over a tile, :math:`y_i = \tilde R_{b,i}^\top Q_i X_i`
    (``y [3, m]`` scratch; ``sdT [3, nb, n]`` group order): :func:`_refine_out`'s ``Y`` and GEMM, summed in place."""
    for d in range(3):
        for i in range(m):
            y[d, i] = Rb[d, i] * QX[0, i] + Rb[3 + d, i] * QX[1, i] + Rb[6 + d, i] * QX[2, i]
    for l in range(ub.shape[0]):  # (ub [nb]: the caller's UB [B, nb])
        s = 0.0
        for i in range(m):
            s += sdT[0, l, t0 + i] * y[0, i] + sdT[1, l, t0 + i] * y[1, i] + sdT[2, l, t0 + i] * y[2, i]
        ub[l] += s


@njit(inline="always")
def _refine_u(QX, x, Wf, woff_g, ng, t0g, gj, j0, k, m, Ub):  # pragma: no cover
    """``Ub[j] += sum_i W_ij QX h^T`` for the tile's group joints, one 3 x 4 register block each."""
    for a in range(k):
        wo = woff_g + a * ng + t0g
        j = gj[j0 + a]
        s00 = s01 = s02 = s03 = s10 = s11 = s12 = s13 = s20 = s21 = s22 = s23 = 0.0
        for i in range(m):
            ww = Wf[wo + i]
            h0, h1, h2 = x[0, i], x[1, i], x[2, i]
            c0, c1, c2 = ww * QX[0, i], ww * QX[1, i], ww * QX[2, i]
            s00 += c0 * h0
            s01 += c0 * h1
            s02 += c0 * h2
            s03 += c0
            s10 += c1 * h0
            s11 += c1 * h1
            s12 += c1 * h2
            s13 += c1
            s20 += c2 * h0
            s21 += c2 * h1
            s22 += c2 * h2
            s23 += c2
        Ub[j, 0, 0] += s00
        Ub[j, 0, 1] += s01
        Ub[j, 0, 2] += s02
        Ub[j, 0, 3] += s03
        Ub[j, 1, 0] += s10
        Ub[j, 1, 1] += s11
        Ub[j, 1, 2] += s12
        Ub[j, 1, 3] += s13
        Ub[j, 2, 0] += s20
        Ub[j, 2, 1] += s21
        Ub[j, 2, 2] += s22
        Ub[j, 2, 3] += s23


@njit(inline="always")
def _gram_upper(Ab, nA, R, m, ABl):  # pragma: no cover
    """``ABl += Ab Ab^T`` over ``R`` rows and ``m`` lanes of ``Ab [nA, R, TILE]`` (``nA`` a multiple of 4): the upper
    blocks of 2 x 4, 8 accumulators (as many as AVX2's 16 vector registers hold beside the operands)."""
    for l0 in range(0, nA, 2):
        for l1 in range(l0 // 4 * 4, nA, 4):
            s00 = s01 = s02 = s03 = s10 = s11 = s12 = s13 = 0.0
            for r in range(R):
                for i in range(m):
                    a0, a1 = Ab[l0 + 0, r, i], Ab[l0 + 1, r, i]
                    c0, c1, c2, c3 = Ab[l1 + 0, r, i], Ab[l1 + 1, r, i], Ab[l1 + 2, r, i], Ab[l1 + 3, r, i]
                    s00 += a0 * c0
                    s01 += a0 * c1
                    s02 += a0 * c2
                    s03 += a0 * c3
                    s10 += a1 * c0
                    s11 += a1 * c1
                    s12 += a1 * c2
                    s13 += a1 * c3
            ABl[l0 + 0, l1 + 0] += s00
            ABl[l0 + 0, l1 + 1] += s01
            ABl[l0 + 0, l1 + 2] += s02
            ABl[l0 + 0, l1 + 3] += s03
            ABl[l0 + 1, l1 + 0] += s10
            ABl[l0 + 1, l1 + 1] += s11
            ABl[l0 + 1, l1 + 2] += s12
            ABl[l0 + 1, l1 + 3] += s13


@njit(inline="always")
def _outer_4x3(Vj, L4, gq, m3, m):  # pragma: no cover
    """``Vj[f, kk] += sum_i L4[f, i] gq[kk, i]`` for ``f < 4``, ``kk < m3`` (a multiple of 3), over ``m`` lanes: 4 x 3
    register blocks."""
    for kk in range(0, m3, 3):
        s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = s30 = s31 = s32 = 0.0
        for i in range(m):
            a0, a1, a2, a3 = L4[0, i], L4[1, i], L4[2, i], L4[3, i]
            c0, c1, c2 = gq[kk, i], gq[kk + 1, i], gq[kk + 2, i]
            s00 += a0 * c0
            s01 += a0 * c1
            s02 += a0 * c2
            s10 += a1 * c0
            s11 += a1 * c1
            s12 += a1 * c2
            s20 += a2 * c0
            s21 += a2 * c1
            s22 += a2 * c2
            s30 += a3 * c0
            s31 += a3 * c1
            s32 += a3 * c2
        Vj[0, kk] += s00
        Vj[0, kk + 1] += s01
        Vj[0, kk + 2] += s02
        Vj[1, kk] += s10
        Vj[1, kk + 1] += s11
        Vj[1, kk + 2] += s12
        Vj[2, kk] += s20
        Vj[2, kk + 1] += s21
        Vj[2, kk + 2] += s22
        Vj[3, kk] += s30
        Vj[3, kk + 1] += s31
        Vj[3, kk + 2] += s32


@njit(inline="always")
def _rhs_rows(Tk, Tv, U, UB, b, rhs):  # pragma: no cover
    """Body ``b``'s ``rhs [P]`` (public order ``[omega, dbeta, t]``) of ``U [B, 24, 3, 4]`` and ``UB [B, nb]``:
    :math:`-T_j U_j` per joint (the maps' sparsity, :func:`_tcompact`) and :math:`-u_\beta`."""
    nb = UB.shape[1]
    o_t = 72 + nb
    for j in range(24):
        for x in range(3):
            s = 0.0
            for n in range(6):
                k = Tk[j, x, n]
                s += Tv[j, x, n] * U[b, j, k // 4, k % 4]
            rhs[b, 3 * j + x] = -s
            rhs[b, o_t + 3 * j + x] = -U[b, j, x, 3]
    for m in range(nb):
        rhs[b, 72 + m] = -UB[b, m]


@njit(parallel=True, cache=True, nogil=True)
def rhs_public(R, U, UB, rhs):  # pragma: no cover
    """``rhs [B, P]`` of ``U [B, 24, 3, 4]`` and ``UB [B, nb]`` at the rotations ``R [B, 24, 3, 3]``
    (``solver._rhs_public`` of ``solver._tmaps``; the refinement's residual)."""
    for b in prange(R.shape[0]):
        Tk, Tv = np.empty((24, 3, 6), dtype=np.int64), np.empty((24, 3, 6))
        _tcompact(R, b, Tk, Tv)
        _rhs_rows(Tk, Tv, U, UB, b, rhs)


@njit(parallel=True, cache=True, nogil=True)
def assemble(S, V, BB, U, UB, R, pj, pl, u3, u4, N, rhs):  # pragma: no cover
    """``N [B,P,P]``, ``rhs [B,P]`` (public order ``[omega, dbeta, t]``) from the moments (``solver._assemble``).

    ``T_j S_jl T_l^T`` per joint pair with the maps' sparsity (:func:`_tcompact`: 6 nonzeros per omega row, one per
    t row), a quarter of the dense products' multiply-adds. ``N`` is written whole (the blocks of joints that share no
    vertex zeroed here, on the body's thread, not by a single-threaded fill beforehand)."""
    B, nb, npair = BB.shape[0], BB.shape[1], pj.shape[0]
    o_t = 72 + nb
    for b in prange(B):
        N[b] = 0.0
        Tk, Tv = np.empty((24, 3, 6), dtype=np.int64), np.empty((24, 3, 6))
        _tcompact(R, b, Tk, Tv)
        Sf = np.empty((12, 12))
        Z = np.empty((6, 12))
        for p in range(npair):
            j, l = pj[p], pl[p]
            for k in range(12):
                for k2 in range(12):
                    Sf[k, k2] = S[b, p, u3[k // 4, k2 // 4] * 10 + u4[k % 4, k2 % 4]]
            for x in range(6):  # Z = T_j Sf
                for k2 in range(12):
                    if x < 3:
                        s = 0.0
                        for n in range(6):
                            s += Tv[j, x, n] * Sf[Tk[j, x, n], k2]
                        Z[x, k2] = s
                    else:
                        Z[x, k2] = Sf[4 * (x - 3) + 3, k2]
            for x in range(6):  # Z T_l^T
                r = 3 * j + x if x < 3 else o_t + 3 * j + x - 3
                for y in range(6):
                    if y < 3:
                        s = 0.0
                        for n in range(6):
                            s += Z[x, Tk[l, y, n]] * Tv[l, y, n]
                    else:
                        s = Z[x, 4 * (y - 3) + 3]
                    cidx = 3 * l + y if y < 3 else o_t + 3 * l + y - 3
                    N[b, r, cidx] = s
                    N[b, cidx, r] = s
        _rhs_rows(Tk, Tv, U, UB, b, rhs)
        for j in range(24):
            for x in range(6):
                r = 3 * j + x if x < 3 else o_t + 3 * j + x - 3
                if x < 3:
                    for m in range(nb):
                        s = 0.0
                        for n in range(6):
                            k = Tk[j, x, n]
                            s += Tv[j, x, n] * V[b, j, k // 4, k % 4, m]
                        N[b, r, 72 + m] = s
                        N[b, 72 + m, r] = s
                else:
                    for m in range(nb):
                        N[b, r, 72 + m] = N[b, 72 + m, r] = V[b, j, x - 3, 3, m]
        for m in range(nb):
            for m2 in range(nb):
                N[b, 72 + m, 72 + m2] = BB[b, m, m2]


@njit(parallel=True, cache=True, fastmath=FM, nogil=True)
def moments(xg, sdT, order, gptr, gjptr, gj, gpptr, gpid, gpa, gpb, woff, Wf, uv, w, K, R, D,
            S, VU, BB, UB):  # pragma: no cover
    r"""Moments ``S [B,np,60]``, ``VU [B,24,4,3nb+3]`` (V, then U), ``BB [B,nb,nb]``, ``UB [B,nb]`` (zeroed on entry).

    Vertices are grouped by their set of joints (``solver._groups``): the linearisation shape
    ``xg [B, 3, n]`` (:math:`\tilde x = \bar x + \mathbf B\beta`, one GEMM for the batch, ``plan._xg``; ``[1, 3, n]``
    when the batch shares one shape) and
    ``sdT [3, nb, n]`` in group order (``order`` maps to the input vertices), group ``g`` is
    ``gptr[g]:gptr[g+1]`` with joints ``gj[gjptr[g]:gjptr[g+1]]``, pairs ``gpid`` (local joints
    ``gpa <= gpb``) and weights ``Wf[woff[g] + a * n_g + i]``; inner loops run over a tile of a
    group's vertices. Per vertex, with DLT rows ``q_r``: ``y_r = Rb^T q_r``, ``a_r = B_i^T y_r``
    (its dbeta entries), ``b_r = q_r . c``; ``QG = sum_r q_r a_r^T``, ``Qc = sum_r q_r b_r``.

    Every tile's sums are small matrix products over its vertices (the SIMD lanes), register-blocked:
    ``[BB, UB] += Ab Ab^T`` with ``Ab = [a; b] [nb+1, 2m]`` in 2 x 4 blocks, ``VU_j += (W_j h) gq^T``
    (``[4, m] x [m, 3nb+3]``) in 4 x 3 blocks and ``S4_jl += (W_j W_l Mo) Hu^T`` (``[4, m] x [m, 10]``,
    ``Mo`` the 4 monomials of ``Q``, ``Hu`` the 10 of ``h h^T``) in 4 x 2 blocks: each loaded lane
    feeds 2-4 multiply-adds instead of one, with at most 12 accumulators (AVX2 has 16 vector registers; the larger
    blocks measured for AVX-512 spill there). ``D [B, 3, n]`` (group order, like ``xg``), or ``[B, 0, 0]`` for none, is
    added to every :math:`c_i` of the right-hand side (``U``, ``UB``): the reprojection objective's shifted points.
    """
    B, nb, G = uv.shape[0], sdT.shape[1], gptr.shape[0] - 1
    m3 = 3 * nb + 3
    nA = (nb + 4) // 4 * 4  # rows of Ab ([a; b], nb + 1) padded to a multiple of 4 (zero rows)
    T_ = TILE
    for b in prange(B):
        bx = np.int64(b) if xg.shape[0] > 1 else np.int64(0)  # one shape for the batch: xg [1, 3, n]
        x = np.empty((4, T_))
        q = np.empty((2, 3, T_))
        Rb = np.empty((9, T_))
        c = np.empty((3, T_))
        y = np.empty((2, 3, T_))
        Ab = np.zeros((nA, 2, T_))  # rows: a_r (nb), b_r, zeros
        gq = np.empty((m3, T_))
        Mo = np.empty((4, T_))  # monomials w^2 (1, u, v, u^2 + v^2) of Q (see the end)
        S4 = np.zeros((S.shape[1], 40))
        Hu = np.empty((10, T_))
        L4 = np.empty((4, T_))  # left rows of a block product (W_j h_f, or W_j W_l Mo_s)
        wh = np.empty(T_)
        ABl = np.zeros((nA, nA))  # upper blocks of Ab Ab^T
        for g in range(G):
            g0, ng, j0, k = gptr[g], gptr[g + 1] - gptr[g], gjptr[g], gjptr[g + 1] - gjptr[g]
            for t0 in range(g0, g0 + ng, T_):
                m = min(T_, g0 + ng - t0)
                _load3(xg, bx, t0, m, x)
                _tile_rows(order, w, uv, K, b, t0, m, x, q)
                _blend(R, b, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, Rb)
                for a in range(3):
                    for i in range(m):
                        c[a, i] = Rb[3 * a, i] * x[0, i] + Rb[3 * a + 1, i] * x[1, i] + Rb[3 * a + 2, i] * x[2, i]
                if D.shape[1]:  # the shift (rows 0-1; row 2 is the current depth, for refine's chord step)
                    for a in range(2):
                        for i in range(m):
                            c[a, i] += D[b, a, t0 + i]
                for r in range(2):
                    for d in range(3):
                        for i in range(m):
                            y[r, d, i] = Rb[d, i] * q[r, 0, i] + Rb[3 + d, i] * q[r, 1, i] + Rb[6 + d, i] * q[r, 2, i]
                    for i in range(m):
                        Ab[nb, r, i] = q[r, 0, i] * c[0, i] + q[r, 1, i] * c[1, i] + q[r, 2, i] * c[2, i]
                for l in range(nb):  # both rows per load of B_i's column l
                    for i in range(m):
                        s0, s1, s2 = sdT[0, l, t0 + i], sdT[1, l, t0 + i], sdT[2, l, t0 + i]
                        Ab[l, 0, i] = s0 * y[0, 0, i] + s1 * y[0, 1, i] + s2 * y[0, 2, i]
                        Ab[l, 1, i] = s0 * y[1, 0, i] + s1 * y[1, 1, i] + s2 * y[1, 2, i]
                for a in range(3):  # gq = [QG (a, l), Qc (a)]
                    for l in range(nb):
                        for i in range(m):
                            gq[a * nb + l, i] = q[0, a, i] * Ab[l, 0, i] + q[1, a, i] * Ab[l, 1, i]
                    for i in range(m):
                        gq[3 * nb + a, i] = q[0, a, i] * Ab[nb, 0, i] + q[1, a, i] * Ab[nb, 1, i]
                _gram_upper(Ab, nA, 2, m, ABl)  # [BB, UB] += Ab Ab^T (rows nb + 1.. are zero)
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
                for pp in range(gpptr[g], gpptr[g + 1]):  # S4_jl[s, t] += sum_i W_ij W_il Mo_s Hu_t
                    wa, wb = woff[g] + gpa[pp] * ng + (t0 - g0), woff[g] + gpb[pp] * ng + (t0 - g0)
                    for i in range(m):
                        wh[i] = Wf[wa + i] * Wf[wb + i]
                    for s4 in range(4):
                        for i in range(m):
                            L4[s4, i] = wh[i] * Mo[s4, i]
                    Sp = S4[gpid[pp]]
                    for t in range(0, 10, 2):  # 4 x 2 blocks
                        s00 = s01 = s10 = s11 = s20 = s21 = s30 = s31 = 0.0
                        for i in range(m):
                            a0, a1, a2, a3 = L4[0, i], L4[1, i], L4[2, i], L4[3, i]
                            c0, c1 = Hu[t + 0, i], Hu[t + 1, i]
                            s00 += a0 * c0
                            s01 += a0 * c1
                            s10 += a1 * c0
                            s11 += a1 * c1
                            s20 += a2 * c0
                            s21 += a2 * c1
                            s30 += a3 * c0
                            s31 += a3 * c1
                        Sp[0 + t + 0] += s00
                        Sp[0 + t + 1] += s01
                        Sp[10 + t + 0] += s10
                        Sp[10 + t + 1] += s11
                        Sp[20 + t + 0] += s20
                        Sp[20 + t + 1] += s21
                        Sp[30 + t + 0] += s30
                        Sp[30 + t + 1] += s31
                for a in range(k):  # VU_j[f, kk] += sum_i W_ij h_f gq_kk, gq = [QG, Qc]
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


@njit(parallel=True, cache=True, fastmath=FM, nogil=True)
def refine(xg, sdbg, order, gptr, gjptr, gj, woff, Wf, uv, w, K, R, Rx, Rs, t, D, U, Y, sdT, UB):  # pragma: no cover
    r"""``U [B,24,3,4]`` and ``Y [B,3,n]`` (:math:`y_i = \tilde R_{b,i}^\top Q_i X_i` in group order; ``u_beta =
    sum_i B_i^T y_i`` is then one GEMM, ``solver._refine_moments``; ``UB [B, 0]``), or, for ``Y [B, 0, 0]`` (when
    ``Y`` would exceed ``solver.Y_REUSED``), ``UB [B, nb]`` = :math:`u_\beta` summed here (``sdT`` as in
    :func:`moments`) of the model vertices
    :math:`X_i = \sum_j W_{ij} (R^x_j \tilde x_i + R^s_j \mathbf B_i \delta\beta + t_j)`: the refinement residual.
    ``Rx``, ``Rs [B, 24, 3, 3]``: :math:`(I + [\omega_j]_\times) \tilde R_j` and :math:`\tilde R_j` for the linear
    model of Eq. 6, both :math:`e^{[\omega_j]_\times} \tilde R_j` for the chord step; ``R``: the linearisation
    rotations :math:`\tilde R` (:math:`\tilde R_{b,i}`).

    Same vertex layout as :func:`moments` (joint-set groups, SIMD over a tile's vertices; ``xg [B, 3, n]`` the
    linearisation shape, ``sdbg [B, 3, n]`` :math:`\mathbf B_i\,\delta\beta`, both in group order; either ``[1, 3, n]``
    when the batch shares it). ``D [B, 3, n]``
    (group order too; rows 0-1 the shift :math:`D_i`, row 2 the current depth :math:`Z_i`), or ``[B, 0, 0]`` for
    none: the reprojection objective (:mod:`pliks_ref.reprojection`), whose refinement is a chord step on the pixel
    error, with :math:`X_i(x) Z_i / e_3^\top X_i(x) + D_i` in place of :math:`X_i(x)`.
    """
    B, G = uv.shape[0], gptr.shape[0] - 1
    T_ = TILE
    for b in prange(B):
        bx = np.int64(b) if xg.shape[0] > 1 else np.int64(0)  # [1, 3, n]: shared by the batch
        bs = np.int64(b) if sdbg.shape[0] > 1 else np.int64(0)
        x = np.empty((4, T_))
        sdb = np.empty((3, T_))
        q = np.empty((2, 3, T_))
        Rb = np.empty((9, T_))
        X = np.empty((3, T_))
        QX = np.empty((3, T_))
        y = np.empty((3, T_))
        ub = np.zeros(UB.shape[1])
        Ub = np.zeros((24, 3, 4))
        for g in range(G):
            g0, ng, j0, k = gptr[g], gptr[g + 1] - gptr[g], gjptr[g], gjptr[g + 1] - gjptr[g]
            for t0 in range(g0, g0 + ng, T_):
                m = min(T_, g0 + ng - t0)
                _load3(xg, bx, t0, m, x)
                _load3(sdbg, bs, t0, m, sdb)
                _tile_rows(order, w, uv, K, b, t0, m, x, q)
                _blend(R, b, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, Rb)  # Rb = sum_j W_ij R_j, for y
                _model_verts(Rx, Rs, t, b, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, x, sdb, X)
                if D.shape[1]:  # the chord step: X carried along its ray to the current depth, then shifted
                    for i in range(m):
                        sc = D[b, 2, t0 + i] / X[2, i]
                        X[0, i] = X[0, i] * sc + D[b, 0, t0 + i]
                        X[1, i] = X[1, i] * sc + D[b, 1, t0 + i]
                        X[2, i] = X[2, i] * sc
                for i in range(m):
                    r0 = q[0, 0, i] * X[0, i] + q[0, 1, i] * X[1, i] + q[0, 2, i] * X[2, i]
                    r1 = q[1, 0, i] * X[0, i] + q[1, 1, i] * X[1, i] + q[1, 2, i] * X[2, i]
                    QX[0, i] = q[0, 0, i] * r0 + q[1, 0, i] * r1
                    QX[1, i] = q[0, 1, i] * r0 + q[1, 1, i] * r1
                    QX[2, i] = q[0, 2, i] * r0 + q[1, 2, i] * r1
                if Y.shape[1]:
                    _refine_out(Y, b, t0, Rb, QX, x, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, Ub)
                else:
                    _refine_ub(sdT, t0, Rb, QX, m, y, ub)
                    _refine_u(QX, x, Wf, woff[g], ng, t0 - g0, gj, j0, k, m, Ub)
        for l in range(ub.shape[0]):
            UB[b, l] = ub[l]
        for j in range(24):
            for c in range(3):
                for f in range(4):
                    U[b, j, c, f] = Ub[j, c, f]
