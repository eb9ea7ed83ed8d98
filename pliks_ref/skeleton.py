"""SMPL's 24-joint skeleton: names, kinematic tree and left/right symmetry.

Joint frames: in the rest (T-)pose every joint frame is aligned with the model frame
(Y up, +Z forward = the direction the body faces, +X = the body's left), so a relative
axis-angle ``pose[k]`` rotates about axes expressed in joint ``k``'s parent frame.
"""
from __future__ import annotations

import torch

__all__ = ["JOINT_NAMES", "PARENTS", "NUM_JOINTS", "MIRROR_JOINTS", "mirror_pose"]

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
    "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)
PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)
NUM_JOINTS = 24


def _mirror_joints() -> tuple[int, ...]:
    idx = {n: i for i, n in enumerate(JOINT_NAMES)}
    out = []
    for n in JOINT_NAMES:
        if n.startswith("left_"):
            out.append(idx["right_" + n[5:]])
        elif n.startswith("right_"):
            out.append(idx["left_" + n[6:]])
        else:
            out.append(idx[n])
    return tuple(out)


#: ``MIRROR_JOINTS[k]`` is joint k's left/right counterpart (itself on the midline).
MIRROR_JOINTS: tuple[int, ...] = _mirror_joints()


def mirror_pose(pose: torch.Tensor) -> torch.Tensor:
    r"""Mirror a pose through the body's sagittal plane (x -> -x).

    With :math:`S = \mathrm{diag}(-1, 1, 1)` a mirrored rotation is :math:`S R S`, whose axis-angle
    is :math:`(\omega_x, -\omega_y, -\omega_z)`; left and right joints swap.

    Args:
        pose: ``[..., 24, 3]`` relative axis-angle pose.

    Returns:
        ``[..., 24, 3]`` mirrored pose.
    """
    sign = torch.tensor([1.0, -1.0, -1.0], dtype=pose.dtype, device=pose.device)
    return pose[..., list(MIRROR_JOINTS), :] * sign
