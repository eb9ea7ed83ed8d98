r"""Numba kernel of :mod:`pliks_ref.fast.views`: the multi-view skinning-weight defect term (CPU, no autograd).

Multi-view PLIKS shifts each view's translation unknowns, :math:`t'_j = R_c t_j + t_c`, which puts
:math:`\sum_j \mathcal W_{ij} t_c` into vertex i instead of :math:`t_c`. With :math:`\delta_i = 1 - \sum_j
\mathcal W_{ij}` (~3e-8 for float32 SMPL weights, 0 for one-hot segments) the difference is the right-hand side
term :math:`-\sum_i M'^\top_i Q_i \delta_i t_c`, i.e. the moments (names of :mod:`pliks_ref.fast.solver`)

.. math::
    U_j = \sum_i \mathcal W_{ij}\, y_i \otimes h_i, \qquad u_\beta = \sum_i \mathbf B_i^\top \tilde R_{b,i}^\top y_i,
    \qquad y_i = \delta_i Q_i t_c = \delta_i w_i^2 \sum_r (K_r - u_{ir} e_3)\,(K_r - u_{ir} e_3)^\top t_c

one pass over the vertices per view (``prange`` over the views). Kept out of :mod:`.numba_kernels` so that
that file's on-disk cache stays valid. The pure-torch twin is ``pliks_ref.fast.views._defect_rhs``.
"""
import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True, nogil=True)
def defect_moments(vptr, vj, vw, defect, tmpl, sd, beta, uv, w, K, tc, R, U, UB):  # pragma: no cover
    """``U [BC, 24, 3, 4]`` and ``UB [BC, nb]`` (zeroed here) of the points :math:`X_i = \\delta_i t_c`.

    ``vptr/vj/vw``: CSR rows of the (used vertices') skinning weights; ``defect [n]``; ``tmpl [n, 3]``,
    ``sd [n, 3, nb]``; ``beta [BC, nb]``; ``uv [BC, n, 2]``; ``w [BC, n]`` or ``[BC, 0]`` (ones);
    ``K [BC, 3, 3]``; ``tc [BC, 3]``; ``R [BC, 24, 3, 3]`` the view's rotations :math:`R_c \\tilde R_j`.
    """
    BC, n, nb = uv.shape[0], uv.shape[1], sd.shape[2]
    for b in prange(BC):
        U[b] = 0.0
        UB[b] = 0.0
        kt0 = K[b, 0, 0] * tc[b, 0] + K[b, 0, 1] * tc[b, 1] + K[b, 0, 2] * tc[b, 2]
        kt1 = K[b, 1, 0] * tc[b, 0] + K[b, 1, 1] * tc[b, 1] + K[b, 1, 2] * tc[b, 2]
        y = np.empty(3)
        x = np.empty(3)
        z = np.empty(3)
        for i in range(n):
            if defect[i] == 0.0:
                continue
            s = defect[i]
            if w.shape[1]:
                s *= w[b, i] * w[b, i]
            u0, u1 = uv[b, i, 0], uv[b, i, 1]
            q0 = kt0 - u0 * tc[b, 2]  # (K_0 - u e3)^T t_c
            q1 = kt1 - u1 * tc[b, 2]
            for a in range(3):
                y[a] = s * (K[b, 0, a] * q0 + K[b, 1, a] * q1)
            y[2] -= s * (u0 * q0 + u1 * q1)
            for c in range(3):
                v = tmpl[i, c]
                for l in range(nb):
                    v += sd[i, c, l] * beta[b, l]
                x[c] = v
                z[c] = 0.0
            for k in range(vptr[i], vptr[i + 1]):
                j, wk = vj[k], vw[k]
                for a in range(3):
                    wy = wk * y[a]
                    for e in range(3):
                        U[b, j, a, e] += wy * x[e]
                    U[b, j, a, 3] += wy
                for c in range(3):
                    z[c] += wk * (R[b, j, 0, c] * y[0] + R[b, j, 1, c] * y[1] + R[b, j, 2, c] * y[2])
            for l in range(nb):
                UB[b, l] += sd[i, 0, l] * z[0] + sd[i, 1, l] * z[1] + sd[i, 2, l] * z[2]
