"""Posing a structured solution: the skinned model (no pose blend shapes) of world rotations, shape and root translation.

:func:`_pose` is :func:`pliks_ref.pliks.pose_from_solution` with sparse skinning (torch); :func:`_pose_residual` the
same fused in numba with the fit's report (the RMS reprojection error and the nearest depth) in the same pass.
"""
from __future__ import annotations

import numpy as np
import torch

from ..are import world_to_relative
from ..lbs import blend_shapes, rigid_transforms, vertices_to_joints
from ..system import J, model_transl, root_rest_joint
from .plan import _np, _plan
from .torch_moments import _spmm


def _pose(model, R_world, betas, t0, dtype):
    """``pliks_ref.pliks.pose_from_solution`` with sparse skinning: ``(verts [B, N, 3], joints [B, 24, 3], transl)``."""
    j0, _ = root_rest_joint(model, betas)  # [B, 3]
    transl = model_transl(R_world[:, 0], j0, t0)  # [B, 3]
    R_rel = world_to_relative(R_world, model.parents)  # [B, 24, 3, 3]
    v = model.v_template.to(dtype) + blend_shapes(betas, model.shapedirs.to(dtype))  # [B, N, 3]
    joints, T = rigid_transforms(R_rel, vertices_to_joints(model.J_regressor.to(dtype), v), model.parents, transl)
    plan = _plan(model, None, "blended", dtype, weights="full")
    Bl = _spmm(plan.W_sp, T[..., :3, :].transpose(0, 1))  # [N, B, 3, 4] = sum_j W_ij T_j
    verts = ((Bl[..., :3] * v.transpose(0, 1)[..., None, :]).sum(-1) + Bl[..., 3]).transpose(0, 1)  # [B, N, 3]
    return verts, joints, transl


def _pose_residual(model, R_world, betas, t0, vertex_ids, uv, w, K):
    """Fused posing + fit report ``(verts, joints, transl, rms [B], zmin [B])`` (numba ``pose_residual``)."""
    from . import numba_kernels

    B, dt = R_world.shape[0], R_world.dtype
    plan = _plan(model, None, "blended", dt, weights="full")
    verts, joints = torch.empty(B, model.num_verts, 3, dtype=dt), torch.empty(B, J, 3, dtype=dt)
    transl, rms, zmin = torch.empty(B, 3, dtype=dt), torch.empty(B, dtype=dt), torch.empty(B, dtype=dt)
    ids = np.arange(model.num_verts) if vertex_ids is None else vertex_ids.cpu().numpy().astype(np.int64)
    n3 = plan.tmpl.numel()
    torch.addmm(plan.tmpl.view(n3), betas, plan.sd.view(n3, -1).T, out=verts.view(B, n3))  # [B, 3N]: x + B beta
    numba_kernels.pose_residual(*plan.rest_joints, plan.vptr, plan.vj, plan.vw, _np(R_world),
                             _np(betas), _np(t0), ids, _np(uv), _np(w) if w is not None else np.zeros((B, 0)), _np(K),
                             verts.numpy(), joints.numpy(), transl.numpy(), rms.numpy(), zmin.numpy())
    return verts, joints, transl, rms, zmin
