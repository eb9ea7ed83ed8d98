r"""SMPL's forward model as pure functions: shape blend shapes, joints, kinematic chain, skinning.

The SMPL function (Loper et al. 2015; the paper's Sec. 3.1, :math:`\mathcal{M}(\beta, \theta; \Phi)`):

.. math::
    T_P(\beta, \theta) &= \bar{x} + B_S(\beta) + B_P(\theta), \qquad
        B_S(\beta) = \textstyle\sum_l \beta_l S_l, \quad
        B_P(\theta) = \textstyle\sum_p (\mathrm{vec}(R(\theta)_{1:}) - \mathrm{vec}(I))_p P_p \\
    J(\beta) &= \mathcal{J}\,(\bar{x} + B_S(\beta)) \\
    G_k &= G_{p(k)} \begin{bmatrix} R_k & J_k - J_{p(k)} \\ 0 & 1\end{bmatrix}, \qquad
    T_k = G_k \begin{bmatrix} I & -J_k \\ 0 & 1\end{bmatrix} + \begin{bmatrix} 0 & t \\ 0 & 0\end{bmatrix} \\
    v_i &= \textstyle\sum_k \mathcal{W}_{ik}\, T_k\, [T_P(\beta,\theta)_i;\ 1]

``T_k`` (returned as ``T``) is the skinning transform of joint ``k``: it maps a rest-pose point
rigidly attached to joint ``k`` to its posed position, the global translation ``transl`` included.
Its rotation block is joint ``k``'s *world* rotation; this is exactly the per-joint
``(R_k, t_k)`` that ARE and PLIKS estimate.

Derived step by step in ``notebooks/01_body_model_and_segments.ipynb``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import torch

from .rotations import axis_angle_to_matrix

__all__ = [
    "LBSOutput",
    "blend_shapes",
    "vertices_to_joints",
    "pose_features",
    "kinematic_levels",
    "rigid_transforms",
    "rigid_transforms_naive",
    "skin",
    "lbs",
    "lbs_naive",
]


@dataclass
class LBSOutput:
    """Result of the forward model.

    Attributes:
        verts: ``[B, N, 3]`` posed vertices (metres, model/camera frame).
        joints: ``[B, J, 3]`` posed joints (the regressor's joints carried by the chain).
        T: ``[B, J, 4, 4]`` skinning transforms (rest -> posed, ``transl`` included).
        v_shaped: ``[B, N, 3]`` shaped rest-pose template :math:`\\bar{x} + B_S(\\beta)`.
        joints_rest: ``[B, J, 3]`` rest-pose joints :math:`J(\\beta)`.
    """

    verts: torch.Tensor
    joints: torch.Tensor
    T: torch.Tensor
    v_shaped: torch.Tensor
    joints_rest: torch.Tensor


def blend_shapes(betas: torch.Tensor, shapedirs: torch.Tensor) -> torch.Tensor:
    r"""Shape blend offsets :math:`B_S(\beta)_i = \sum_l \beta_l\, S_{i,:,l}`.

    Args:
        betas: ``[B, L]`` shape coefficients.
        shapedirs: ``[N, 3, L]`` shape directions.

    Returns:
        ``[B, N, 3]`` offsets to add to the template.
    """
    # offsets[b, n, k] = sum_l betas[b, l] * shapedirs[n, k, l]
    return torch.einsum("bl,nkl->bnk", betas, shapedirs)


def vertices_to_joints(J_regressor: torch.Tensor, verts: torch.Tensor) -> torch.Tensor:
    r"""Regress joints from vertices, :math:`J = \mathcal{J} V`.

    Args:
        J_regressor: ``[J, N]`` regressor.
        verts: ``[B, N, 3]`` vertices.

    Returns:
        ``[B, J, 3]`` joints.
    """
    return torch.einsum("jn,bnk->bjk", J_regressor, verts)


def pose_features(R: torch.Tensor) -> torch.Tensor:
    r"""SMPL's pose-corrective input :math:`\mathrm{vec}(R_k - I)` for every non-root joint.

    Args:
        R: ``[B, J, 3, 3]`` relative rotations.

    Returns:
        ``[B, (J-1)*9]`` features (207 for SMPL), in SMPL's row-major order.
    """
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    return (R[:, 1:] - eye).reshape(R.shape[0], -1)  # [B, (J-1)*9]


def kinematic_levels(parents: Sequence[int]) -> list[list[int]]:
    """Group joints by depth in the kinematic tree (root first), so each level can be processed in parallel.

    Args:
        parents: length-``J`` parent indices, root ``-1``; every parent must precede its child.

    Returns:
        list of lists of joint indices, level 0 = ``[root]``.
    """
    depth: list[int] = []
    for k, p in enumerate(parents):
        if p >= k:
            raise ValueError(f"parents must list every parent before its child; joint {k} has parent {p}")
        depth.append(0 if p < 0 else depth[p] + 1)
    levels: list[list[int]] = [[] for _ in range(max(depth) + 1)]
    for k, d in enumerate(depth):
        levels[d].append(k)
    return levels


def _local_transforms(R: torch.Tensor, joints: torch.Tensor, parents: Sequence[int]) -> torch.Tensor:
    """``[B, J, 4, 4]`` local transforms [R_k, J_k - J_p(k); 0 1] (root: [R_0, J_0])."""
    B, J = joints.shape[:2]
    par = torch.as_tensor([max(p, 0) for p in parents], device=joints.device)
    rel = joints - joints[:, par] * (torch.as_tensor(parents, device=joints.device) >= 0)[None, :, None]  # [B, J, 3]
    top = torch.cat([R, rel[..., None]], dim=-1)  # [B, J, 3, 4]
    bottom = torch.zeros(B, J, 1, 4, dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)  # [B, J, 4, 4]


def _to_skinning(G: torch.Tensor, joints: torch.Tensor, transl: torch.Tensor | None) -> torch.Tensor:
    """World transforms G -> skinning transforms T = G [I, -J; 0, 1] (+ transl)."""
    t = G[..., :3, 3] - (G[..., :3, :3] @ joints[..., None])[..., 0]  # [B, J, 3]
    if transl is not None:
        t = t + transl[:, None, :]
    T = G.clone()
    T[..., :3, 3] = t
    return T


def rigid_transforms(R: torch.Tensor, joints: torch.Tensor, parents: Sequence[int],
                     transl: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    r"""Compose relative rotations along the kinematic tree (level by level, vectorised).

    .. math::
        G_k = G_{p(k)} \begin{bmatrix} R_k & J_k - J_{p(k)} \\ 0 & 1 \end{bmatrix}, \qquad
        T_k = G_k \begin{bmatrix} I & -J_k \\ 0 & 1 \end{bmatrix} (+\, t)

    Args:
        R: ``[B, J, 3, 3]`` relative rotations (root's is the global orientation).
        joints: ``[B, J, 3]`` rest-pose joints.
        parents: length-``J`` parents, root ``-1``.
        transl: optional ``[B, 3]`` global translation added to every transform.

    Returns:
        ``(posed_joints [B, J, 3], T [B, J, 4, 4])``.
    """
    L = _local_transforms(R, joints, parents)  # [B, J, 4, 4]
    G = [None] * len(parents)
    levels = kinematic_levels(parents)
    for k in levels[0]:
        G[k] = L[:, k]
    for level in levels[1:]:
        idx = torch.as_tensor(level, device=R.device)
        par = torch.stack([G[parents[k]] for k in level], dim=1)  # [B, n_level, 4, 4]
        out = par @ L[:, idx]  # [B, n_level, 4, 4]
        for i, k in enumerate(level):
            G[k] = out[:, i]
    Gw = torch.stack(G, dim=1)  # [B, J, 4, 4]
    posed = Gw[..., :3, 3] + (0 if transl is None else transl[:, None, :])
    return posed, _to_skinning(Gw, joints, transl)


def rigid_transforms_naive(R: torch.Tensor, joints: torch.Tensor, parents: Sequence[int],
                           transl: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Loop-based twin of :func:`rigid_transforms`: one batch element, one joint at a time, explicit matrices."""
    B, J = joints.shape[:2]
    posed = torch.zeros(B, J, 3, dtype=R.dtype, device=R.device)
    T = torch.zeros(B, J, 4, 4, dtype=R.dtype, device=R.device)
    for b in range(B):
        G = []
        for k in range(J):
            local = torch.eye(4, dtype=R.dtype, device=R.device)
            local[:3, :3] = R[b, k]
            p = parents[k]
            local[:3, 3] = joints[b, k] - (joints[b, p] if p >= 0 else 0)
            G.append(local if p < 0 else G[p] @ local)
            unjoint = torch.eye(4, dtype=R.dtype, device=R.device)
            unjoint[:3, 3] = -joints[b, k]
            Tk = G[k] @ unjoint
            posed_k = G[k][:3, 3].clone()
            if transl is not None:
                Tk = Tk.clone()
                Tk[:3, 3] = Tk[:3, 3] + transl[b]
                posed_k = posed_k + transl[b]
            T[b, k] = Tk
            posed[b, k] = posed_k
    return posed, T


def skin(T: torch.Tensor, weights: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    r"""Linear blend skinning :math:`v_i = \sum_k \mathcal{W}_{ik} (R_k x_i + t_k)`.

    Args:
        T: ``[B, J, 4, 4]`` skinning transforms.
        weights: ``[N, J]`` blend weights.
        points: ``[B, N, 3]`` rest-pose points.

    Returns:
        ``[B, N, 3]`` skinned points.
    """
    # blended[b, n, :, :] = sum_k weights[n, k] * T[b, k, :, :]
    blended = torch.einsum("nk,bkij->bnij", weights, T[..., :3, :])  # [B, N, 3, 4]
    return (blended[..., :3] @ points[..., None])[..., 0] + blended[..., 3]


def _as_rotmats(pose: torch.Tensor) -> torch.Tensor:
    return axis_angle_to_matrix(pose) if pose.shape[-1] == 3 and pose.dim() == 3 else pose


def lbs(betas: torch.Tensor, pose: torch.Tensor, v_template: torch.Tensor, shapedirs: torch.Tensor,
        posedirs: torch.Tensor | None, J_regressor: torch.Tensor, parents: Sequence[int], weights: torch.Tensor,
        transl: torch.Tensor | None = None) -> LBSOutput:
    r"""SMPL forward model (vectorised): shape blend shapes, joints, pose blend shapes, chain, skinning.

    See the module docstring for the equations. Inputs are assumed validated (``BodyModel`` does it).

    Args:
        betas: ``[B, L]`` shape coefficients.
        pose: ``[B, J, 3]`` relative axis-angle rotations, or ``[B, J, 3, 3]`` rotation matrices.
        v_template: ``[N, 3]`` template.
        shapedirs: ``[N, 3, L]`` shape directions.
        posedirs: ``[N, 3, 9(J-1)]`` pose correctives, or None to skip :math:`B_P` (the paper's
            simplified SMPL, Sec. 3.1).
        J_regressor: ``[J, N]``.
        parents: length-``J`` parents, root -1.
        weights: ``[N, J]`` blend weights.
        transl: optional ``[B, 3]`` translation, added last.

    Returns:
        :class:`LBSOutput`.
    """
    R = _as_rotmats(pose)  # [B, J, 3, 3]
    v_shaped = v_template + blend_shapes(betas, shapedirs)  # [B, N, 3]
    joints_rest = vertices_to_joints(J_regressor, v_shaped)  # [B, J, 3]
    v_posed = v_shaped
    if posedirs is not None:
        # offsets[b, n, k] = sum_p feat[b, p] * posedirs[n, k, p]
        v_posed = v_shaped + torch.einsum("bp,nkp->bnk", pose_features(R), posedirs)
    joints, T = rigid_transforms(R, joints_rest, parents, transl)
    verts = skin(T, weights, v_posed)
    return LBSOutput(verts=verts, joints=joints, T=T, v_shaped=v_shaped, joints_rest=joints_rest)


def lbs_naive(betas: torch.Tensor, pose: torch.Tensor, v_template: torch.Tensor, shapedirs: torch.Tensor,
              posedirs: torch.Tensor | None, J_regressor: torch.Tensor, parents: Sequence[int], weights: torch.Tensor,
              transl: torch.Tensor | None = None) -> LBSOutput:
    """Slow, loop-based twin of :func:`lbs` (same arguments, same result), kept as the readable reference.

    Loops over batch elements, shape components, joints and pose features with explicit sums.
    """
    B = betas.shape[0]
    R = _as_rotmats(pose)
    N, J = weights.shape
    v_shaped = torch.zeros(B, N, 3, dtype=v_template.dtype, device=v_template.device)
    joints_rest = torch.zeros(B, J, 3, dtype=v_template.dtype, device=v_template.device)
    v_posed = torch.zeros_like(v_shaped)
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    for b in range(B):
        vs = v_template.clone()
        for l in range(betas.shape[1]):
            vs = vs + betas[b, l] * shapedirs[:, :, l]
        v_shaped[b] = vs
        for k in range(J):
            joints_rest[b, k] = (J_regressor[k][:, None] * vs).sum(0)
        vp = vs.clone()
        if posedirs is not None:
            p = 0
            for k in range(1, J):
                for r in range(3):
                    for c in range(3):
                        vp = vp + (R[b, k, r, c] - eye[r, c]) * posedirs[:, :, p]
                        p += 1
        v_posed[b] = vp
    joints, T = rigid_transforms_naive(R, joints_rest, parents, transl)
    verts = torch.zeros_like(v_shaped)
    for b in range(B):
        for k in range(J):
            moved = v_posed[b] @ T[b, k, :3, :3].T + T[b, k, :3, 3]  # [N, 3]
            verts[b] = verts[b] + weights[:, k:k + 1] * moved
    return LBSOutput(verts=verts, joints=joints, T=T, v_shaped=v_shaped, joints_rest=joints_rest)
