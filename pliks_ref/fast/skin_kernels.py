r"""Numba kernels of linear blend skinning and its gradient (CPU; :class:`pliks_ref.fast.posing.Skin`), and of posing
a solution: the skinning transforms, the posed mesh with the fit's report, the relative pose
(:mod:`pliks_ref.fast.posing`).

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


@njit(cache=True, nogil=True)
def skin_transforms(Jt, Jsd, parents, Rw, beta, t0, jr, joints, transl, Tt):  # pragma: no cover
    r"""One body's skinning transforms ``[Rw_k, Tt_k]`` (``Tt [24, 3]``), posed joints ``joints [24, 3]``, ``transl
    [3]`` and rest joints ``jr [24, 3]`` from its ``Rw [24, 3, 3]``, ``beta [nb]``, ``t0 [3]``.

    ``jr = Jt + Jsd beta`` (the regressor applied to template and shape dirs), ``transl = t_0 - (j_0 - Rw_0 j_0)``,
    the chain ``g_k = g_p + Rw_p (j_k - j_p)``, ``Tt_k = g_k - Rw_k j_k`` (:func:`pliks_ref.lbs.rigid_transforms` of
    world rotations; shared by the posing kernels).
    """
    nb, nj = beta.shape[0], Jt.shape[0]
    for k in range(nj):
        for a in range(3):
            s = Jt[k, a]
            for l in range(nb):
                s += Jsd[k, a, l] * beta[l]
            jr[k, a] = s
    for a in range(3):
        transl[a] = t0[a] - jr[0, a] + Rw[0, a, 0] * jr[0, 0] + Rw[0, a, 1] * jr[0, 1] + Rw[0, a, 2] * jr[0, 2]
        joints[0, a] = jr[0, a] + transl[a]
    for k in range(1, nj):
        p = parents[k]
        for a in range(3):
            joints[k, a] = joints[p, a] + Rw[p, a, 0] * (jr[k, 0] - jr[p, 0]) \
                + Rw[p, a, 1] * (jr[k, 1] - jr[p, 1]) + Rw[p, a, 2] * (jr[k, 2] - jr[p, 2])
    for k in range(nj):
        for a in range(3):
            Tt[k, a] = joints[k, a] - (Rw[k, a, 0] * jr[k, 0] + Rw[k, a, 1] * jr[k, 1] + Rw[k, a, 2] * jr[k, 2])


@njit(parallel=True, cache=True, nogil=True)
def pose_residual(Jt, Jsd, parents, vptr, vj, vw, Rw, beta, t0, ids, uv, w, K, rest, verts, joints, transl,
                  res, zmin):  # pragma: no cover
    r"""Pose the full mesh from world rotations and report the fit (``solver._pose`` + the residual of ``solve``).

    ``rest [B, N, 3]`` (or ``[1, N, 3]``, one shape for the batch) holds the shaped rest vertices :math:`\bar x +
    \mathbf B\beta` (one GEMM, ``posing.pose_report``; it may be ``verts`` itself), ``verts [B, N, 3]`` the posed
    ones on exit, skinned with the transforms of :func:`skin_transforms` (root translation ``t0 [B, 3]``); then for
    the used vertices ``ids`` (``uv [B,n,2]``, ``w [B,n]`` or ``[B,0]``): the w-weighted RMS pixel error ``res [B]``
    and the least depth ``zmin [B]`` (0 and inf for no ``ids``).
    """
    B, N, nj = beta.shape[0], verts.shape[1], Jt.shape[0]
    for b in prange(B):
        jr, Tt = np.empty((nj, 3)), np.empty((nj, 3))  # per thread
        skin_transforms(Jt, Jsd, parents, Rw[b], beta[b], t0[b], jr, joints[b], transl[b], Tt)
        br = np.int64(b) if rest.shape[0] > 1 else np.int64(0)  # [1, N, 3]: one rest mesh for the batch
        for i in range(N):
            v0, v1, v2 = rest[br, i, 0], rest[br, i, 1], rest[br, i, 2]
            o0 = o1 = o2 = 0.0
            for e in range(vptr[i], vptr[i + 1]):
                j, ww = vj[e], vw[e]
                o0 += ww * (Rw[b, j, 0, 0] * v0 + Rw[b, j, 0, 1] * v1 + Rw[b, j, 0, 2] * v2 + Tt[j, 0])
                o1 += ww * (Rw[b, j, 1, 0] * v0 + Rw[b, j, 1, 1] * v1 + Rw[b, j, 1, 2] * v2 + Tt[j, 1])
                o2 += ww * (Rw[b, j, 2, 0] * v0 + Rw[b, j, 2, 1] * v1 + Rw[b, j, 2, 2] * v2 + Tt[j, 2])
            verts[b, i, 0], verts[b, i, 1], verts[b, i, 2] = o0, o1, o2
        if ids.shape[0] == 0:  # posing only (posing.pose_fused)
            res[b], zmin[b] = 0.0, np.inf
            continue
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
