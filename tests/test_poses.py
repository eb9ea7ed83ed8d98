import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref.poses import JOINT_LIMITS, POSE_NAMES, named_pose, named_poses, pose_within_limits, sample_poses
from pliks_ref.rotations import axis_angle_to_matrix
from pliks_ref.skeleton import JOINT_NAMES, MIRROR_JOINTS, mirror_pose

J = {n: i for i, n in enumerate(JOINT_NAMES)}


def test_named_pose_set():
    assert len(POSE_NAMES) >= 12
    for required in ("t_pose", "a_pose", "walk", "run", "sit", "squat", "wave", "kneel"):
        assert required in POSE_NAMES
    P = named_poses()
    assert P.shape == (len(POSE_NAMES), 24, 3) and torch.isfinite(P).all()
    assert (named_pose("t_pose") == 0).all()
    with pytest.raises(ValueError, match="name must be one of"):
        named_pose("moonwalk")


def _posed_joints(pose):
    """Joints of the toy skeleton posed (the toy model's joints are SMPL-like)."""
    from pliks_ref.toy_model import toy_model_arrays
    m = BodyModel(toy_model_arrays(verts_per_joint=8), dtype=torch.float64)
    return m(pose=pose.double()[None]).joints[0]


def test_pose_semantics_follow_documented_axes():
    j = _posed_joints(named_pose("a_pose"))
    assert j[J["left_wrist"], 1] < j[J["left_shoulder"], 1] - 0.1  # arms below shoulder
    assert j[J["left_wrist"], 0] > 0.2 and j[J["right_wrist"], 0] < -0.2  # left arm on +X
    j = _posed_joints(named_pose("arms_up"))
    assert j[J["left_wrist"], 1] > j[J["head"], 1]
    j = _posed_joints(named_pose("sit"))
    assert j[J["left_knee"], 2] > j[J["pelvis"], 2] + 0.25  # thighs point forward (+Z)
    assert abs(j[J["left_knee"], 1] - j[J["left_hip"], 1]) < 0.1  # horizontal thighs
    j = _posed_joints(named_pose("reach_forward"))
    assert j[J["left_wrist"], 2] > 0.4 and j[J["right_wrist"], 2] > 0.4
    j = _posed_joints(named_pose("kneel"))
    assert j[J["left_ankle"], 2] < j[J["left_knee"], 2] - 0.25  # shins point backward


def test_a_pose_is_mirror_symmetric():
    p = named_pose("a_pose", torch.float64)
    torch.testing.assert_close(mirror_pose(p), p, atol=1e-12, rtol=0)
    q = named_pose("walk", torch.float64)
    assert not torch.allclose(mirror_pose(q), q)
    torch.testing.assert_close(mirror_pose(mirror_pose(q)), q, atol=1e-12, rtol=0)


def test_mirror_pose_is_conjugation_by_reflection():
    g = torch.Generator().manual_seed(0)
    pose = torch.randn(24, 3, generator=g, dtype=torch.float64)
    S = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64))
    expect = S @ axis_angle_to_matrix(pose)[list(MIRROR_JOINTS)] @ S
    torch.testing.assert_close(axis_angle_to_matrix(mirror_pose(pose)), expect, atol=1e-12, rtol=0)


def test_sampler_seeded_and_limited():
    a, b = sample_poses(64, seed=3), sample_poses(64, seed=3)
    assert torch.equal(a, b) and not torch.equal(a, sample_poses(64, seed=4))
    assert pose_within_limits(sample_poses(500, seed=1, spread=3.0)).all()
    assert (sample_poses(5, spread=0.0, root="zero") == 0).all()
    assert (sample_poses(5, root="zero")[:, 0] == 0).all()
    up = axis_angle_to_matrix(sample_poses(200, seed=2, root="upright").double()[:, 0])
    assert (up[:, 1, 1] > 0.9).all()  # the body's up axis stays near +Y
    with pytest.raises(ValueError, match="root must be"):
        sample_poses(2, root="sideways")


def test_limits_are_mirrored_and_ordered():
    assert (JOINT_LIMITS[..., 0] <= JOINT_LIMITS[..., 1]).all()
    lk, rk = J["left_knee"], J["right_knee"]
    assert JOINT_LIMITS[lk, 0, 1] > 2.0 and torch.equal(JOINT_LIMITS[lk, 0], JOINT_LIMITS[rk, 0])
    ls, rs = J["left_shoulder"], J["right_shoulder"]
    torch.testing.assert_close(JOINT_LIMITS[rs, 2], -JOINT_LIMITS[ls, 2].flip(0))
    outside = torch.zeros(1, 24, 3)
    outside[0, lk, 0] = -0.5  # knee hyperextension
    assert not pose_within_limits(outside).item()


def test_sample_poses_max_heading():
    """max_heading bounds the upright heading; pi (the default) leaves the distribution unchanged."""
    import math

    from pliks_ref.poses import sample_poses
    from pliks_ref.rotations import axis_angle_to_matrix

    assert torch.equal(sample_poses(64, seed=3), sample_poses(64, seed=3, max_heading=math.pi))
    R = axis_angle_to_matrix(sample_poses(256, seed=3, max_heading=0.5, dtype=torch.float64)[:, 0])
    fwd = R[:, :, 2]  # the body's facing direction (model +Z) after the root rotation
    heading = torch.atan2(fwd[:, 0], fwd[:, 2]).abs()
    assert heading.max() < 0.5 + 0.25  # + the tilt's share
    R_all = axis_angle_to_matrix(sample_poses(256, seed=3, dtype=torch.float64)[:, 0])
    assert torch.atan2(R_all[:, 0, 2], R_all[:, 2, 2]).abs().max() > 2.5
    with pytest.raises(ValueError, match="max_heading"):
        sample_poses(2, max_heading=4.0)
