"""Posing a structured solution: the skinned model (no pose blend shapes) of world rotations, shape and root translation.

:func:`_pose` is :func:`pliks_ref.pliks.pose_from_solution` with sparse skinning (torch); :func:`pose_report` the
same fused in numba with the fit's report (the RMS reprojection error and the nearest depth) in the same pass.
"""
from __future__ import annotations

import numpy as np
import torch

from ..are import world_to_relative
from ..lbs import blend_shapes, rigid_transforms, vertices_to_joints
from ..system import J, model_transl, root_rest_joint
from .plan import _np, _plan, buffer, one_shape
from .torch_moments import _spmm


def _pose(model, R_world, betas, t0, dtype, fused: bool = False):
    """``pliks_ref.pliks.pose_from_solution`` with sparse skinning: ``(verts [B, N, 3], joints [B, 24, 3], transl)``;
    ``fused``: the skinning in numba, differentiable (:class:`Skin`; numba importable, CPU tensors)."""
    j0, _ = root_rest_joint(model, betas)  # [B, 3]
    transl = model_transl(R_world[:, 0], j0, t0)  # [B, 3]
    R_rel = world_to_relative(R_world, model.parents)  # [B, 24, 3, 3]
    v = model.v_template.to(dtype) + blend_shapes(betas, model.shapedirs.to(dtype))  # [B, N, 3]
    joints, T = rigid_transforms(R_rel, vertices_to_joints(model.J_regressor.to(dtype), v), model.parents, transl)
    plan = _plan(model, None, "blended", dtype, weights="full")
    if fused and T.device.type == "cpu":  # numba forward and backward (Skin)
        return Skin.apply(plan, T[..., :3, :], v), joints, transl
    Bl = _spmm(plan.W_sp, T[..., :3, :].transpose(0, 1))  # [N, B, 3, 4] = sum_j W_ij T_j
    verts = ((Bl[..., :3] * v.transpose(0, 1)[..., None, :]).sum(-1) + Bl[..., 3]).transpose(0, 1)  # [B, N, 3]
    return verts, joints, transl


class Skin(torch.autograd.Function):
    r"""Linear blend skinning :math:`v'_i = \sum_j W_{ij} T_j [v_i; 1]` with the full plan's weights, forward and
    backward in numba (:mod:`pliks_ref.fast.skin_kernels`). ``T [B, 24, 3, 4]``, ``v [B, N, 3]`` (float64 or
    float32, CPU) -> ``[B, N, 3]``; the torch twin is :func:`_pose`'s sparse product."""

    @staticmethod
    def forward(ctx, plan, T, v):
        from .skin_kernels import skin

        T, v = T.detach().contiguous(), v.detach().contiguous()
        ctx.plan = plan
        ctx.save_for_backward(T, v)
        out = torch.empty_like(v)
        skin(plan.vptr, plan.vj, plan.vw.astype(v.numpy().dtype, copy=False), T.numpy(), v.numpy(), out.numpy())
        return out

    @staticmethod
    def backward(ctx, g):
        from .skin_kernels import skin_grad

        T, v = ctx.saved_tensors
        plan = ctx.plan
        gT, gv = torch.zeros_like(T), torch.empty_like(v)
        skin_grad(plan.vptr, plan.vj, plan.vw.astype(v.numpy().dtype, copy=False), T.numpy(), v.numpy(),
                  g.detach().contiguous().numpy(), gT.numpy(), gv.numpy())
        return None, gT, gv


def pose_report(model, R_world, betas, t0, vertex_ids, uv, w, K, *, out=None):
    r"""The posed model of a solution and the fit's report, fused (numba ``pose_residual``; no autograd).

    :math:`v_i = \sum_j \mathcal W_{ij} T_j [\bar x_i + \mathbf B_i\beta; 1]` for all N vertices, then over the
    used ones the w-weighted RMS pixel error and the least depth.

    Args:
        model: body model; R_world: ``[B, 24, 3, 3]``; betas: ``[B, nb]``; t0: ``[B, 3]`` the root's translation
        unknown; vertex_ids: ``[n]`` or None (all); uv: ``[B, n, 2]``; w: ``[B, n]`` or None; K: ``[B, 3, 3]``;
        out: a contiguous ``[B, N, 3]`` tensor of R_world's dtype to write ``verts`` into, or None.

    Returns:
        ``(verts [B, N, 3], joints [B, 24, 3], transl [B, 3], rms [B], zmin [B])``.
    """
    from . import skin_kernels

    B, dt = R_world.shape[0], R_world.dtype
    plan = _plan(model, None, "blended", dt, weights="full")
    verts = buffer(B, model.num_verts, 3, dtype=dt) if out is None else out
    joints = torch.empty(B, J, 3, dtype=dt)
    transl, rms, zmin = torch.empty(B, 3, dtype=dt), torch.empty(B, dtype=dt), torch.empty(B, dtype=dt)
    ids = np.arange(model.num_verts) if vertex_ids is None else vertex_ids.cpu().numpy().astype(np.int64)
    n3 = plan.tmpl.numel()
    if one_shape(betas):  # one shape: its rest mesh once
        rest = torch.addmm(plan.tmpl.view(n3), betas[:1], plan.sd.view(n3, -1).T).view(1, -1, 3)
    else:  # [B, 3N]: x + B beta, posed in place
        rest = verts
        torch.addmm(plan.tmpl.view(n3), betas, plan.sd.view(n3, -1).T, out=verts.view(B, n3))
    skin_kernels.pose_residual(*plan.rest_joints, plan.vptr, plan.vj, plan.vw, _np(R_world),
                               _np(betas), _np(t0), ids, _np(uv), _np(w) if w is not None else np.zeros((B, 0)), _np(K),
                               rest.numpy(), verts.numpy(), joints.numpy(), transl.numpy(), rms.numpy(), zmin.numpy())
    return verts, joints, transl, rms, zmin


def relative_pose(model, R_world):
    """``(R_rel [B, 24, 3, 3], pose [B, 24, 3])``: :func:`pliks_ref.are.world_to_relative` and
    :func:`pliks_ref.rotations.matrix_to_axis_angle` of ``R_world [B, 24, 3, 3]`` in one numba pass (no autograd;
    the kernel: :func:`pliks_ref.fast.skin_kernels.relative_pose`)."""
    from .skin_kernels import relative_pose as kernel

    R_rel, pose = torch.empty_like(R_world), torch.empty(R_world.shape[:-1], dtype=R_world.dtype)
    kernel(_np(R_world), np.asarray(model.parents, dtype=np.int64), R_rel.numpy(), pose.numpy())
    return R_rel, pose


def pose_fused(model, R_world, betas, t0):
    """:func:`pose_report`'s posing alone: ``(verts [B, N, 3], joints [B, 24, 3], transl [B, 3])`` (no autograd)."""
    B, dt = R_world.shape[0], R_world.dtype
    none = torch.zeros(0, dtype=torch.long)
    verts, joints, transl, _, _ = pose_report(model, R_world, betas, t0, none, torch.zeros(B, 0, 2, dtype=dt), None,
                                              torch.zeros(B, 3, 3, dtype=dt))
    return verts, joints, transl
