r"""Numba kernels of linear blend skinning and its gradient (CPU; :class:`pliks_ref.fast.posing.Skin`).

.. math::
    v'_i = \sum_j W_{ij}\, T_j \begin{bmatrix} v_i \\ 1 \end{bmatrix}, \qquad
    \frac{\partial L}{\partial T_j} = \sum_i W_{ij}\, g_i \begin{bmatrix} v_i \\ 1 \end{bmatrix}^\top, \qquad
    \frac{\partial L}{\partial v_i} = \sum_j W_{ij}\, T_{j, :3}^\top g_i

with :math:`g_i = \partial L / \partial v'_i`, the skinning weights as CSR rows (``vptr``, ``vj``, ``vw``: the full
plan's, :mod:`pliks_ref.fast.plan`). One pass over the vertices per body (``prange`` over the batch), where the
torch path's sparse products hold ``[N, B, 3, 4]`` intermediates and their gradients. Compiled on first use, cached.
"""
import numpy as np
from numba import njit, prange


@njit(parallel=True, cache=True, nogil=True)
def skin(vptr, vj, vw, T, v, out):  # pragma: no cover
    """``out [B, N, 3]``: the skinned vertices of ``v [B, N, 3]`` under the transforms ``T [B, J, 3, 4]``."""
    for b in prange(v.shape[0]):
        for i in range(v.shape[1]):
            x, y, z = v[b, i, 0], v[b, i, 1], v[b, i, 2]
            o0 = o1 = o2 = 0.0
            for e in range(vptr[i], vptr[i + 1]):
                j, w = vj[e], vw[e]
                o0 += w * (T[b, j, 0, 0] * x + T[b, j, 0, 1] * y + T[b, j, 0, 2] * z + T[b, j, 0, 3])
                o1 += w * (T[b, j, 1, 0] * x + T[b, j, 1, 1] * y + T[b, j, 1, 2] * z + T[b, j, 1, 3])
                o2 += w * (T[b, j, 2, 0] * x + T[b, j, 2, 1] * y + T[b, j, 2, 2] * z + T[b, j, 2, 3])
            out[b, i, 0], out[b, i, 1], out[b, i, 2] = o0, o1, o2


@njit(parallel=True, cache=True, nogil=True)
def skin_grad(vptr, vj, vw, T, v, g, gT, gv):  # pragma: no cover
    """``gT [B, J, 3, 4]`` (zeroed by the caller) and ``gv [B, N, 3]``: the gradients of :func:`skin` for the
    incoming ``g [B, N, 3]``."""
    for b in prange(v.shape[0]):
        for i in range(v.shape[1]):
            x, y, z = v[b, i, 0], v[b, i, 1], v[b, i, 2]
            g0, g1, g2 = g[b, i, 0], g[b, i, 1], g[b, i, 2]
            gg = (g0, g1, g2)
            a0 = a1 = a2 = 0.0
            for e in range(vptr[i], vptr[i + 1]):
                j, w = vj[e], vw[e]
                for r in range(3):
                    c = w * gg[r]
                    gT[b, j, r, 0] += c * x
                    gT[b, j, r, 1] += c * y
                    gT[b, j, r, 2] += c * z
                    gT[b, j, r, 3] += c
                a0 += w * (T[b, j, 0, 0] * g0 + T[b, j, 1, 0] * g1 + T[b, j, 2, 0] * g2)
                a1 += w * (T[b, j, 0, 1] * g0 + T[b, j, 1, 1] * g1 + T[b, j, 2, 1] * g2)
                a2 += w * (T[b, j, 0, 2] * g0 + T[b, j, 1, 2] * g1 + T[b, j, 2, 2] * g2)
            gv[b, i, 0], gv[b, i, 1], gv[b, i, 2] = a0, a1, a2


@njit(parallel=True, cache=True, nogil=True)
def relative_pose(R, parents, Rrel, pose):  # pragma: no cover
    r"""The relative rotations ``Rrel [B, J, 3, 3]`` (:math:`\hat R_k = R_{p(k)}^\top R_k`, the root's its own:
    :func:`pliks_ref.are.world_to_relative`) of world rotations ``R [B, J, 3, 3]`` and their axis-angle vectors
    ``pose [B, J, 3]`` (:func:`pliks_ref.rotations.matrix_to_axis_angle`: Shepperd's quaternion, the largest of the
    four pivots, :math:`w \ge 0`, then :math:`2\,\mathrm{atan2}(\|v\|, w)\, v / \|v\|`, its series near 0)."""
    for b in prange(R.shape[0]):
        for k in range(R.shape[1]):
            p = parents[k]
            for a in range(3):
                for c in range(3):
                    Rrel[b, k, a, c] = R[b, k, a, c] if p < 0 else \
                        R[b, p, 0, a] * R[b, k, 0, c] + R[b, p, 1, a] * R[b, k, 1, c] + R[b, p, 2, a] * R[b, k, 2, c]
            m = Rrel[b, k]
            piv = (1 + m[0, 0] + m[1, 1] + m[2, 2], 1 + m[0, 0] - m[1, 1] - m[2, 2],
                   1 - m[0, 0] + m[1, 1] - m[2, 2], 1 - m[0, 0] - m[1, 1] + m[2, 2])
            best = 0
            for i in range(1, 4):
                if piv[i] > piv[best]:
                    best = i
            s = np.sqrt(max(piv[best], 1e-12))
            if best == 0:
                q = (s * s, m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1])
            elif best == 1:
                q = (m[2, 1] - m[1, 2], s * s, m[1, 0] + m[0, 1], m[0, 2] + m[2, 0])
            elif best == 2:
                q = (m[0, 2] - m[2, 0], m[1, 0] + m[0, 1], s * s, m[1, 2] + m[2, 1])
            else:
                q = (m[1, 0] - m[0, 1], m[2, 0] + m[0, 2], m[2, 1] + m[1, 2], s * s)
            nq = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])  # (the factor 1 / 2s cancels)
            sg = 1.0 / nq if q[0] >= 0 else -1.0 / nq
            w, v0, v1, v2 = q[0] * sg, q[1] * sg, q[2] * sg, q[3] * sg
            n2 = v0 * v0 + v1 * v1 + v2 * v2
            if n2 < 1e-8:
                ws = max(w, 1e-6)
                f = 2.0 / ws * (1.0 - n2 / (3.0 * ws * ws))
            else:
                n = np.sqrt(n2)
                f = 2.0 * np.arctan2(n, w) / n
            pose[b, k, 0], pose[b, k, 1], pose[b, k, 2] = f * v0, f * v1, f * v2
