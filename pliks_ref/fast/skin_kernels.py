r"""Numba kernels of linear blend skinning and its gradient (CPU; :class:`pliks_ref.fast.posing.Skin`).

.. math::
    v'_i = \sum_j W_{ij}\, T_j \begin{bmatrix} v_i \\ 1 \end{bmatrix}, \qquad
    \frac{\partial L}{\partial T_j} = \sum_i W_{ij}\, g_i \begin{bmatrix} v_i \\ 1 \end{bmatrix}^\top, \qquad
    \frac{\partial L}{\partial v_i} = \sum_j W_{ij}\, T_{j, :3}^\top g_i

with :math:`g_i = \partial L / \partial v'_i`, the skinning weights as CSR rows (``vptr``, ``vj``, ``vw``: the full
plan's, :mod:`pliks_ref.fast.plan`). One pass over the vertices per body (``prange`` over the batch), where the
torch path's sparse products hold ``[N, B, 3, 4]`` intermediates and their gradients. Compiled on first use, cached.
"""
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
