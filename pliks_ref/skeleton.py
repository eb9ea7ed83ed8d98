"""SMPL's 24-joint skeleton: names, kinematic tree and left/right symmetry.

Joint frames: in the rest (T-)pose every joint frame is aligned with the model frame
(Y up, +Z forward = the direction the body faces, +X = the body's left), so a relative
axis-angle ``pose[k]`` rotates about axes expressed in joint ``k``'s parent frame.
"""
from __future__ import annotations

import torch

__all__ = ["JOINT_NAMES", "PARENTS", "NUM_JOINTS", "MIRROR_JOINTS", "LIMBS", "mirror_pose", "subtree", "swap_limbs"]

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


def subtree(k: int) -> tuple[int, ...]:
    """Joint ``k`` and every joint below it in the kinematic tree (:data:`PARENTS`), ascending."""
    if not 0 <= k < NUM_JOINTS:
        raise ValueError(f"k must be a joint index in 0..{NUM_JOINTS - 1}, got {k}")
    out = {k}
    for j in range(NUM_JOINTS):  # PARENTS[j] < j: one ascending pass reaches every descendant
        if PARENTS[j] in out:
            out.add(j)
    return tuple(sorted(out))


#: The left and right limbs, each as the joints of its chain: ``"arms"`` from the collars down, ``"legs"`` from the hips.
LIMBS: dict[str, tuple[int, ...]] = {
    "arms": subtree(JOINT_NAMES.index("left_collar")) + subtree(JOINT_NAMES.index("right_collar")),
    "legs": subtree(JOINT_NAMES.index("left_hip")) + subtree(JOINT_NAMES.index("right_hip")),
}


def swap_limbs(pose: torch.Tensor, joints: tuple[int, ...] = LIMBS["legs"]) -> torch.Tensor:
    r"""Trade a left limb for the right one: the joints ``joints`` take the mirrored pose of their counterparts.

    .. math::
        \theta'_k = \big(\mathrm{mirror}(\theta)\big)_k = \mathrm{diag}(1, -1, -1)\,\theta_{m(k)}
        \quad (k \in \texttt{joints}), \qquad \theta'_k = \theta_k \ \text{otherwise}

    (:func:`mirror_pose`, axis-angle form). With a left/right symmetric template the new left limb is the old right
    limb reflected through the sagittal plane of its parent (the pelvis for the legs, the upper spine for the arms),
    and vice versa, while the rest of the body stays. Seen from the side that plane is near the image plane, so the
    swap changes mostly the depth order of the two limbs: the image evidence for left against right that a network
    must read. Not in the paper (used by ``tools/mirror_breakdown.py --swap``).

    Args:
        pose: ``[..., 24, 3]`` relative axis-angle pose.
        joints: the joints to swap; must be closed under :data:`MIRROR_JOINTS` (e.g. :data:`LIMBS`).

    Returns:
        ``[..., 24, 3]``; :func:`swap_limbs` twice is the identity.
    """
    if pose.shape[-2:] != (NUM_JOINTS, 3):
        raise ValueError(f"pose must have shape [..., 24, 3], got {list(pose.shape)}")
    js = sorted(set(int(j) for j in joints))
    if not js or js[0] < 0 or js[-1] >= NUM_JOINTS or set(MIRROR_JOINTS[j] for j in js) != set(js):
        raise ValueError(f"joints must be joint indices in 0..23 closed under MIRROR_JOINTS, got {list(joints)}")
    out = pose.clone()
    out[..., js, :] = mirror_pose(pose)[..., js, :]
    return out
