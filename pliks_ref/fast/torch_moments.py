"""Pure-torch moments of :mod:`pliks_ref.fast` (differentiable; CPU and CUDA): sparse matmuls over the vertices.

The reference for the fused numba kernels (:mod:`pliks_ref.fast.numba_kernels`) and the path autograd and CUDA take.
Shapes are vertex-major (``[n, B, ...]``) so that one sparse ``[m, n]`` matrix sums over vertices for
the whole batch. Names and equations: :mod:`pliks_ref.fast.solver`'s module docstring.
"""
from __future__ import annotations

import torch

_U3 = torch.triu_indices(3, 3)
_U4 = torch.triu_indices(4, 4)


def _spmm(S: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """Sparse ``S [m, n]`` times vertex-major ``X [n, ...]`` -> ``[m, ...]``."""
    return torch.sparse.mm(S, X.reshape(X.shape[0], -1)).reshape(S.shape[0], *X.shape[1:])


def _vertex_terms(plan, uv, K, R, beta, w):
    """Per-vertex ``h [n,B,4]``, ``Q [n,B,3,3]``, blended rotation ``Rb [n,B,3,3]`` (vertex-major)."""
    B = uv.shape[0]
    x = plan.tmpl[:, None] + torch.einsum("ncl,bl->nbc", plan.sd, beta)  # [n, B, 3] x~_i
    h = torch.cat([x, torch.ones_like(x[..., :1])], -1)  # [n, B, 4]
    e3 = torch.tensor([0.0, 0.0, 1.0], dtype=uv.dtype, device=uv.device)
    q = K[None, :, :2, :] - uv.transpose(0, 1)[..., None] * e3  # [n, B, 2, 3] rows K_r - u_r e3
    if w is not None:
        q = q * w.T[..., None, None]
    Q = q.transpose(-1, -2) @ q  # [n, B, 3, 3]: sum_r q_r q_r^T
    Rb = _spmm(plan.W_sp, R.transpose(0, 1)).reshape(-1, B, 3, 3)  # [n, B, 3, 3] = sum_j W_ij R_j
    return x, h, Q, Rb


def _rhs_moments_torch(plan, Q, h, Rb, X):
    """``U [B,24,3,4]`` and ``u_beta [B,nb]`` for vertex positions ``X [n,B,3]`` (c, or X(x) when refining)."""
    QX = (Q @ X[..., None])[..., 0]  # [n, B, 3]
    U = _spmm(plan.Wt_sp, QX[..., :, None] * h[..., None, :])  # [24, B, 3, 4]
    # u_beta[b, l] = sum_i B_i[:, l] . (Rb_i^T Q_i X_i)
    ub = torch.einsum("ndl,nbd->bl", plan.sd, (Rb.transpose(-1, -2) @ QX[..., None])[..., 0])  # Rb^T Q X: [n, B, 3]
    return U.transpose(0, 1), ub


def _moments_torch(plan, uv, K, R, beta, w, D=None):
    """Pure-torch moments ``(S [B,np,60], V [B,24,3,4,nb], BB [B,nb,nb], U [B,24,3,4], ub [B,nb])`` (module doc);
    ``D [B, n, 3]``: shifts of the right-hand side's points :math:`c_i` (the reprojection objective; the shift's z is
    0, so ``D[..., 2]`` carries the current depth for the refinement, :func:`pliks_ref.fast.reproj.chord_points`)."""
    x, h, Q, Rb = _vertex_terms(plan, uv, K, R, beta, w)
    c = (Rb @ x[..., None])[..., 0]  # [n, B, 3]
    if D is not None:
        c = c + torch.cat([D[..., :2], torch.zeros_like(D[..., 2:])], -1).transpose(0, 1)
    G = torch.einsum("nbcd,ndl->nbcl", Rb, plan.sd)  # [n, B, 3, nb]
    QG = Q @ G  # [n, B, 3, nb]
    F = Q[..., _U3[0], _U3[1]][..., :, None] * (h[..., _U4[0]] * h[..., _U4[1]])[..., None, :]  # [n, B, 6, 10]
    S = _spmm(plan.P_sp, F)  # [np, B, 6, 10]
    V = _spmm(plan.Wt_sp, QG[..., :, None, :] * h[..., None, :, None])  # [24, B, 3, 4, nb]
    BB = torch.einsum("nbcl,nbcm->blm", G, QG)  # [B, nb, nb]
    U, ub = _rhs_moments_torch(plan, Q, h, Rb, c)
    return S.transpose(0, 1).reshape(uv.shape[0], -1, 60), V.transpose(0, 1), BB, U, ub


def _linear_verts(plan, x, Rx, Rs, dbeta, t):
    r"""Model vertices :math:`\sum_j W_{ij} (R^x_j \tilde x_i + R^s_j \mathbf B_i \delta\beta + t_j)` ``[n,B,3]``
    (``Rx``, ``Rs [B, 24, 3, 3]`` as in ``numba_kernels.refine``: :math:`(I + [\omega]_\times)\tilde R` and
    :math:`\tilde R`, the vertex-major twin of ``linear_model_verts``; or both exact, ``reprojection.chord_verts``)."""
    T = torch.cat([Rx, Rs, t[..., None]], -1)  # [B, 24, 3, 7]
    Bl = _spmm(plan.W_sp, T.transpose(0, 1)).reshape(-1, x.shape[1], 3, 7)  # [n, B, 3, 7]
    sdb = torch.einsum("ncl,bl->nbc", plan.sd, dbeta)  # [n, B, 3]: B_i dbeta
    return (Bl[..., :3] @ x[..., None] + Bl[..., 3:6] @ sdb[..., None])[..., 0] + Bl[..., 6]  # [n, B, 3]


def _skew(v):
    z = torch.zeros_like(v[..., 0])
    return torch.stack([z, -v[..., 2], v[..., 1], v[..., 2], z, -v[..., 0], -v[..., 1], v[..., 0], z],
                       -1).reshape(*v.shape[:-1], 3, 3)
