import math

import pytest
import torch

from pliks_ref.camera import project
from pliks_ref.synth import PRESETS, face_camera, make_scenes


@pytest.mark.parametrize("preset", list(PRESETS))
def test_scenes_are_consistent(toy64, preset):
    s = make_scenes(toy64, 6, seed=1, preset=preset)
    W, H = s.image_size
    assert (W, H) == PRESETS[preset]["image_size"] and len(s) == 6
    torch.testing.assert_close(project(s.verts, s.K), s.uv_full)
    torch.testing.assert_close(project(s.verts, s.K_crop), s.uv)
    assert (s.uv_full[..., 0] >= 0).all() and (s.uv_full[..., 0] <= W).all()
    assert (s.uv_full[..., 1] >= 0).all() and (s.uv_full[..., 1] <= H).all()
    assert (s.uv >= 0).all() and (s.uv <= s.crop_size).all()  # body inside its (1.2x) box
    lo, hi = PRESETS[preset]["depth"]
    root = s.joints[:, 0, 2]
    assert ((root >= lo - 1e-9) & (root <= hi + 1e-9)).all()
    fov = 2 * torch.atan(W / 2 / s.K[:, 0, 0])
    a, b = PRESETS[preset]["fov_deg"]
    assert ((fov >= math.radians(a) - 1e-9) & (fov <= math.radians(b) + 1e-9)).all()
    # ground truth rotations/translations reproduce the mesh through the model
    out = toy64(s.betas, s.pose, s.transl, pose_blendshapes=False)
    torch.testing.assert_close(out.verts, s.verts)
    torch.testing.assert_close(out.T[..., :3, :3], s.R_world)


def test_seeded_and_upright_facing_camera(toy64):
    a, b = make_scenes(toy64, 4, seed=7), make_scenes(toy64, 4, seed=7)
    assert torch.equal(a.verts, b.verts) and not torch.equal(a.verts, make_scenes(toy64, 4, seed=8).verts)
    s = make_scenes(toy64, 8, seed=2, poses="named", beta_std=0.0)
    head, pelvis = s.joints[:, 15], s.joints[:, 0]
    assert (head[:, 1] < pelvis[:, 1]).all(), "image y points down: the head must be above (smaller y)"
    p = torch.zeros(1, 24, 3, dtype=torch.float64)
    R = face_camera(p)
    assert torch.allclose(R[0, 0].abs(), torch.tensor([math.pi, 0, 0], dtype=torch.float64))


def test_bad_arguments(toy64):
    with pytest.raises(ValueError, match="preset"):
        make_scenes(toy64, 2, preset="fisheye")
    with pytest.raises(ValueError, match=r"\[2, 24, 3\]"):
        make_scenes(toy64, 2, poses=torch.zeros(3, 24, 3))
    with pytest.raises(RuntimeError, match="could not place"):
        make_scenes(toy64, 2, preset="narrow", depth=(0.3, 0.4))


def test_caller_model_dtype_untouched(toy_arrays):
    from pliks_ref import BodyModel
    m = BodyModel(toy_arrays)
    s = make_scenes(m, 2)
    assert m.dtype == torch.float32 and s.uv.dtype == torch.float32


def test_synthetic_pose_correctives_size_and_support(open_model64):
    """Calibrated to the requested mean displacement over sampled poses; zero where no non-root joint weighs in;
    linear in the requested size; the posed body moves by B_P; a bad size is refused."""
    import copy

    from pliks_ref.lbs import pose_features
    from pliks_ref.poses import sample_poses
    from pliks_ref.rotations import axis_angle_to_matrix
    from pliks_ref.synth import synthetic_pose_correctives

    m = open_model64
    f2 = synthetic_pose_correctives(m, mean_mm=2.0, seed=3)
    assert f2.shape == (m.num_verts, 3, 207) and f2.dtype == m.posedirs.dtype
    feat = pose_features(axis_angle_to_matrix(sample_poses(256, seed=3, spread=0.5, dtype=torch.float64)))
    mean = torch.einsum("bp,nkp->bnk", feat, f2).norm(dim=-1).mean() * 1000
    assert abs(mean.item() - 2.0) < 1e-9
    torch.testing.assert_close(synthetic_pose_correctives(m, mean_mm=4.0, seed=3), 2 * f2)
    root_only = m.weights[:, 1:].sum(-1) == 0
    if root_only.any():
        assert f2[root_only].abs().max() == 0
    mp = copy.deepcopy(m)
    mp.posedirs.copy_(f2)
    a = make_scenes(m, 2, seed=1, preset="narrow", pose_blendshapes=True)
    b = make_scenes(mp, 2, seed=1, preset="narrow", pose_blendshapes=True)
    d = (a.verts - b.verts).norm(dim=-1)
    assert d.max() > 1e-3 and d.mean() < 0.02
    with pytest.raises(ValueError, match="mean_mm"):
        synthetic_pose_correctives(m, mean_mm=0.0)


@pytest.mark.parametrize("moving", [False, True])
def test_make_sequence_is_the_model_and_smooth(open_model64, moving):
    """Every frame is the body model at the frame's pose and translation (camera frame), the projections are
    exact, the motion is smooth (zero velocity at the keys), the joints stay within their limits."""
    from pliks_ref.metrics import accel_error
    from pliks_ref.poses import pose_within_limits
    from pliks_ref.synth import make_sequence

    q = make_sequence(open_model64, T=40, seed=2, key_every=15, moving_camera=moving)
    assert len(q) == 40 and q.verts.shape == (40, open_model64.num_verts, 3) and q.betas.shape == (10,)
    out = open_model64(betas=q.betas.expand(40, -1), pose=q.pose, transl=q.transl)
    # (moving camera: the root's axis-angle is re-derived from a matrix near angle pi, ~1e-8 round-off)
    torch.testing.assert_close(out.verts, q.verts, atol=1e-6, rtol=0)
    torch.testing.assert_close(out.T[..., :3, :3], q.R_world, atol=1e-6, rtol=0)
    torch.testing.assert_close(project(q.verts, q.K), q.uv)
    rest = q.pose.clone()
    rest[:, 0] = 0
    assert pose_within_limits(rest).all()
    jerk = accel_error(q.joints, torch.zeros_like(q.joints))  # the motion's own acceleration, mm/frame^2
    assert jerk.max() < 15 and (q.joints[1:] - q.joints[:-1]).norm(dim=-1).max() < 0.1
    assert torch.allclose(q.R_cam[0], torch.eye(3, dtype=q.R_cam.dtype)) and moving == bool(q.t_cam.abs().max() > 0)
    with pytest.raises(ValueError, match="T must be"):
        make_sequence(open_model64, T=1)


def test_accel_error():
    from pliks_ref.metrics import accel_error

    g = torch.Generator().manual_seed(0)
    gt = torch.randn(10, 24, 3, generator=g, dtype=torch.float64)
    assert accel_error(gt, gt).abs().max() == 0
    lin = gt + torch.arange(10, dtype=torch.float64)[:, None, None] * 0.01  # constant velocity: no acceleration
    assert accel_error(lin, gt).abs().max() < 1e-12
    e = torch.zeros(10, 24, 3, dtype=torch.float64)
    e[5, 3, 0] = 0.001  # a 1 mm jump of one joint in one frame (not the root)
    err = accel_error(gt + e, gt)
    torch.testing.assert_close(err, torch.tensor([0, 0, 0, 1, 2, 1, 0, 0], dtype=torch.float64) / 24)
    with pytest.raises(ValueError, match="T >= 3"):
        accel_error(gt[:2], gt[:2])


def test_scenes_to_moves_every_tensor(open_model64):
    s = make_scenes(open_model64, 2, seed=0, preset="narrow")
    t = s.to("cpu")
    assert t is not s and t.crop_size == s.crop_size and torch.equal(t.verts, s.verts)
    m = s.to(torch.device("meta"))
    assert m.verts.device.type == "meta" and s.verts.device.type == "cpu"  # the original is unchanged
