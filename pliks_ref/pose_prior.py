r"""The joint-range pose prior: rows that pull each joint's relative rotation towards a prior pose, per joint range.

PLIKS' pose rows (``w_pose``) pull each pass's correction :math:`\omega` to 0, which damps the step but leaves the
pose wherever the passes take it. With sparse input (keypoints: 34 image rows for 154 unknowns) the image rows
leave whole directions free: a limb's depth, a bone's twist, the spine's share of a bend. This prior holds them:

.. math::
    \omega_{prior} \sum_{j \ge 1} \big\| S_j \big(\theta_j(\omega) - \bar\theta_j\big) \big\|^2, \qquad
    \theta_j(\omega) \approx \theta_j + \tilde R_{p(j)}^\top (\omega_j - \omega_{p(j)})

with :math:`\theta_j = \log(\tilde R_{p(j)}^\top \tilde R_j)` joint :math:`j`'s relative axis-angle at the
linearisation point (SMPL's ``pose[j]``), :math:`\bar\theta_j` the prior pose (default the rest pose) and
:math:`S_j = \mathrm{diag}(1 / h_j)` with :math:`h_j` the half-width of the joint's range in
:data:`pliks_ref.poses.JOINT_LIMITS` (so a knee's sideways bend, range ±0.1 rad, is stiff and a shoulder, ±1.2 rad,
soft). The linearisation uses the left perturbation :math:`\tilde R_j \leftarrow (I + [\omega_j]_\times)\tilde R_j`
of Eq. 5 and drops the rotation's left Jacobian (exact at :math:`\theta_j = 0`), so the rows are linear in
:math:`\omega` like every other PLIKS row; the passes re-linearise. The root (global orientation) has no prior.
Not in the paper; the keypoint study measures it (docs/results/keypoints.md).
"""
from __future__ import annotations

import torch

from .poses import JOINT_LIMITS
from .rotations import matrix_to_axis_angle
from .skeleton import PARENTS

__all__ = ["joint_scales", "prior_rows", "prior_energy"]

J = 24


def joint_scales(dtype=torch.float64, device=None) -> torch.Tensor:
    r""":math:`1 / h_j` ``[23, 3]``: the inverse half-widths of joints 1..23's ranges
    (:data:`~pliks_ref.poses.JOINT_LIMITS`)."""
    lim = JOINT_LIMITS[1:].to(dtype=dtype, device=device)
    return 2.0 / (lim[..., 1] - lim[..., 0])


def _relative(R: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(R_parent [B, 23, 3, 3], theta [B, 23, 3])`` of joints 1..23 at world rotations ``R [B, 24, 3, 3]``."""
    Rp = R[:, list(PARENTS[1:])]
    return Rp, matrix_to_axis_angle(Rp.transpose(-1, -2) @ R[:, 1:])


def prior_rows(R: torch.Tensor, P: int, w_prior, pose_prior: torch.Tensor | None = None
               ) -> tuple[torch.Tensor, torch.Tensor]:
    r"""The prior's 69 rows ``(A [B, 69, P], b [B, 69])`` at the linearisation rotations (module docstring).

    Row block of joint :math:`j`: :math:`\sqrt{\omega_{prior}}\, S_j \tilde R_{p}^\top` in :math:`\omega_j`'s columns,
    its negative in :math:`\omega_p`'s, right-hand side :math:`-\sqrt{\omega_{prior}}\, S_j (\theta_j - \bar\theta_j)`.

    Args:
        R: ``[B, 24, 3, 3]`` linearisation world rotations; P: the number of unknowns (the rotations are columns
            ``0 .. 71``); w_prior: weight, a float or ``[B]`` (raw units); pose_prior: ``[B, 24, 3]`` prior relative
            axis-angle (None: zeros, the rest pose; its root is not used).

    Returns:
        ``(A, b)`` in ``R``'s dtype.
    """
    B, dt, dev = R.shape[0], R.dtype, R.device
    Rp, theta = _relative(R)
    S = joint_scales(dt, dev)  # [23, 3]
    sw = torch.as_tensor(w_prior, dtype=dt, device=dev).sqrt().reshape(-1, 1, 1).expand(B, 1, 1)
    blk = sw[..., None] * S[None, :, :, None] * Rp.transpose(-1, -2)  # [B, 23, 3, 3]
    E = torch.eye(J, dtype=dt, device=dev)
    D = E[1:] - E[list(PARENTS[1:])]  # [23, 24]: +1 at the joint, -1 at its parent
    A = torch.einsum("bkrc,kj->bkrjc", blk, D).reshape(B, 3 * (J - 1), 3 * J)  # [B, 69, 72]
    A = torch.cat([A, A.new_zeros(B, 3 * (J - 1), P - 3 * J)], -1)
    err = theta if pose_prior is None else theta - pose_prior[:, 1:].to(dt)
    b = -(sw * S * err)  # [B, 23, 3]
    return A, b.reshape(B, 3 * (J - 1))


def prior_energy(pose: torch.Tensor, pose_prior: torch.Tensor | None = None) -> torch.Tensor:
    r""":math:`\sum_{j \ge 1} \|S_j(\theta_j - \bar\theta_j)\|^2` ``[B]`` of relative poses ``pose [B, 24, 3]``
    (the prior's value without its weight; the iterative baseline minimises it with the same weight)."""
    err = pose[:, 1:] if pose_prior is None else pose[:, 1:] - pose_prior[:, 1:].to(pose)
    return ((joint_scales(pose.dtype, pose.device) * err) ** 2).flatten(1).sum(-1)
