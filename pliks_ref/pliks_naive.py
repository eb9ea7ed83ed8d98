"""Slow, loop-based twin of :func:`pliks_ref.pliks.build_system`, kept as the readable reference.

Every DLT row of the PLIKS system written out by hand, one batch element, one vertex, one joint
at a time; ``tests/test_pliks.py`` checks it against the vectorised assembly.
"""
from __future__ import annotations

import torch

from .lbs import blend_shapes
from .rotations import skew
from .system import J, model_arrays, num_unknowns

__all__ = ["build_system_naive"]


def build_system_naive(model, uv, K, R_world, betas=None, w=None, vertex_ids=None, linear_model="blended",
                       w_beta=0.0, beta_prior=None, w_pose=0.0, depth_prior=None, w_depth=0.0, depth_target="joint"):
    """Loop twin of :func:`build_system`: per batch element and vertex, the 3xP block ``M_i`` written out by hand.

    ``M_i = [ -W_ij [R_j x_i]_x (each j) | sum_j W_ij R_j B_i | W_ij I (each j) ]``, rows ``q^T M_i``, rhs ``-q^T c_i``.
    Scalar regulariser weights only.
    """
    dtype = uv.dtype
    B, n = uv.shape[:2]
    tmpl, sd, W = model_arrays(model, vertex_ids, linear_model, dtype)
    nb = sd.shape[-1]
    P = num_unknowns(nb)
    rows_A, rows_b = [], []
    for bi in range(B):
        bl = torch.zeros(nb, dtype=dtype) if betas is None else betas[bi].to(dtype)
        Ab, bb = [], []
        for i in range(n):
            xi = tmpl[i] + sd[i] @ bl
            M = torch.zeros(3, P, dtype=dtype)
            ci = torch.zeros(3, dtype=dtype)
            for j in range(J):
                Rj = R_world[bi, j].to(dtype)
                M[:, 3 * j:3 * j + 3] = -W[i, j] * skew(Rj @ xi)
                M[:, 3 * J:3 * J + nb] += W[i, j] * Rj @ sd[i]
                M[:, 3 * J + nb + 3 * j:3 * J + nb + 3 * j + 3] = W[i, j] * torch.eye(3, dtype=dtype)
                ci = ci + W[i, j] * Rj @ xi
            wi = 1.0 if w is None else w[bi, i]
            for r in range(2):
                qr = K[bi, r].to(dtype).clone()
                qr[2] = qr[2] - uv[bi, i, r]
                Ab.append(wi * qr @ M)
                bb.append(-wi * qr @ ci)
        if w_beta > 0:
            prior = torch.zeros(nb, dtype=dtype) if beta_prior is None else beta_prior[bi].to(dtype)
            for l in range(nb):
                row = torch.zeros(P, dtype=dtype)
                row[3 * J + l] = w_beta ** 0.5
                Ab.append(row)
                bb.append(w_beta ** 0.5 * (prior[l] - bl[l]))
        if w_pose > 0:
            for k in range(3 * J):
                row = torch.zeros(P, dtype=dtype)
                row[k] = w_pose ** 0.5
                Ab.append(row)
                bb.append(torch.zeros((), dtype=dtype))
        if w_depth > 0:
            row = torch.zeros(P, dtype=dtype)
            row[3 * J + nb + 2] = 1.0
            rhs = depth_prior[bi].to(dtype)
            if depth_target == "joint":
                j0 = model.J_regressor[0].to(dtype) @ (model.v_template.to(dtype) + blend_shapes(bl[None], model.shapedirs.to(dtype))[0])
                R0 = R_world[bi, 0].to(dtype)
                M0 = -skew(R0 @ j0)  # d(z)/d(omega_0) is row 2 of -[R0 j0]_x
                row[0:3] = M0[2]
                row[3 * J:3 * J + nb] = R0[2] @ torch.einsum("n,ncl->cl", model.J_regressor[0].to(dtype),
                                                             model.shapedirs.to(dtype))
                rhs = rhs - (R0 @ j0)[2]
            Ab.append(w_depth ** 0.5 * row)
            bb.append(w_depth ** 0.5 * rhs)
        rows_A.append(torch.stack(Ab))
        rows_b.append(torch.stack(bb))
    return torch.stack(rows_A), torch.stack(rows_b)


