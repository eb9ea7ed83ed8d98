"""Keypoints as input (pliks_ref.keypoints) and the joint-range pose prior (pliks_ref.pose_prior)."""
from __future__ import annotations

import math

import pytest
import torch

from pliks_ref import BodyModel, relative_to_world, solve
from pliks_ref.keypoints import (COCO17_NAMES, face_vertices, facing_start, heading_starts, keypoint_ids,
                                 keypoint_model, project_keypoints, solve_keypoints)
from pliks_ref.metrics import mpjpe
from pliks_ref.pose_prior import joint_scales, prior_energy, prior_rows
from pliks_ref.poses import sample_poses
from pliks_ref.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from pliks_ref.skeleton import JOINT_NAMES, PARENTS
from pliks_ref.synth import make_scenes


@pytest.fixture(scope="module")
def model():
    return BodyModel.load(dtype=torch.float64)


@pytest.mark.parametrize("blend", [False, True])
def test_joint_vertices_are_the_posed_joints(model, blend):
    km = keypoint_model(model)
    assert km.num_verts == model.num_verts + 24 and km is keypoint_model(model) and keypoint_model(km) is km
    g = torch.Generator().manual_seed(0)
    betas = torch.randn(3, model.num_betas, generator=g, dtype=torch.float64)
    pose = sample_poses(3, seed=1, dtype=torch.float64)
    transl = torch.randn(3, 3, generator=g, dtype=torch.float64)
    a = km(betas=betas, pose=pose, transl=transl, pose_blendshapes=blend)
    b = model(betas=betas, pose=pose, transl=transl, pose_blendshapes=blend)
    torch.testing.assert_close(a.joints, b.joints, rtol=0, atol=1e-12)
    torch.testing.assert_close(a.verts[:, :model.num_verts], b.verts, rtol=0, atol=1e-12)
    torch.testing.assert_close(a.verts[:, model.num_verts:], b.joints, rtol=0, atol=1e-12)


def test_kid_model_joint_vertices():
    kid = BodyModel.load(num_betas=11, dtype=torch.float64)
    km = keypoint_model(kid)
    betas = torch.zeros(1, 11, dtype=torch.float64)
    betas[0, -1] = 0.8
    out = km(betas=betas, pose=sample_poses(1, seed=2, dtype=torch.float64))
    torch.testing.assert_close(out.verts[:, kid.num_verts:], out.joints, rtol=0, atol=1e-12)


def test_face_vertices_sit_where_their_names_say(model):
    f = face_vertices(model)
    v = model.v_template
    head = v[model.segments == JOINT_NAMES.index("head")]
    assert float(v[f["nose"], 2]) == pytest.approx(float(head[:, 2].max()), abs=0.01)  # the most forward point
    assert v[f["left_eye"], 0] > 0.015 and v[f["right_eye"], 0] < -0.015  # +X is the body's left
    assert v[f["left_eye"], 1] > v[f["nose"], 1] and v[f["right_eye"], 1] > v[f["nose"], 1]
    assert v[f["left_ear"], 0] > v[f["left_eye"], 0] and v[f["right_ear"], 0] < v[f["right_eye"], 0]


def test_keypoint_ids(model):
    N = model.num_verts
    ids = keypoint_ids(model, "coco17")
    assert ids.shape == (17,)
    assert ids[5].item() == N + JOINT_NAMES.index("left_shoulder") and ids[16].item() == N + JOINT_NAMES.index(
        "right_ankle")
    assert (ids[:5] < N).all()
    torch.testing.assert_close(keypoint_ids(model, "smpl24"), torch.arange(N, N + 24))
    assert keypoint_ids(model, ["head", "nose"]).tolist() == [N + 15, face_vertices(model)["nose"]]
    with pytest.raises(ValueError, match="unknown name 'elbow'"):
        keypoint_ids(model, ["elbow"])


def test_facing_start_recovers_roll_and_facing(model):
    roll = 0.3
    Rz = axis_angle_to_matrix(torch.tensor([[0.0, 0.0, roll]], dtype=torch.float64))[0]
    for D, want_facing in ((torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64)), True),
                           (torch.diag(torch.tensor([-1.0, -1.0, 1.0], dtype=torch.float64)), False)):
        R = Rz @ D
        out = model(pose=torch.cat([matrix_to_axis_angle(R)[None, None], torch.zeros(1, 23, 3, dtype=torch.float64)],
                                   1), transl=torch.tensor([[0.0, 0.0, 5.0]], dtype=torch.float64))
        K = torch.tensor([[[1000.0, 0, 112], [0, 1000.0, 112], [0, 0, 1]]], dtype=torch.float64)
        uv = project_keypoints(model, out.verts, out.joints, K, keypoint_ids(model, "coco17"))
        R0 = facing_start(uv)
        assert R0.shape == (1, 24, 3, 3)
        angle = matrix_to_axis_angle(R0[0, 0].T @ R).norm()
        assert float(angle) < 0.02, (want_facing, float(angle))


def test_heading_starts_turn_about_the_body_up_axis():
    R = axis_angle_to_matrix(torch.randn(2, 24, 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64))
    out = heading_starts(R, 4)
    assert out.shape == (8, 24, 3, 3)
    torch.testing.assert_close(out[0], R[0], rtol=0, atol=1e-12)  # heading 0 is the start
    up = R[1, 0, :, 1]  # the root's Y in the world
    for k in range(4):
        turn = out[4 + k] @ R[1].transpose(-1, -2)  # [24, 3, 3], one rotation for every segment
        torch.testing.assert_close(turn, turn[:1].expand(24, 3, 3), rtol=0, atol=1e-12)
        aa = matrix_to_axis_angle(turn[0])
        assert float(aa.norm()) == pytest.approx(min(k, 4 - k) * math.pi / 2, abs=1e-9)
        if k in (1, 3):
            torch.testing.assert_close(aa / aa.norm(), up * (1 if k == 1 else -1), rtol=0, atol=1e-9)


def test_prior_rows_are_the_linearised_energy():
    """At any pose ||b||^2 is the prior's energy; the rows' slope is the energy's slope at the rest pose (exact
    there, the left Jacobian dropped elsewhere)."""
    g = torch.Generator().manual_seed(4)
    pose = sample_poses(2, seed=5, dtype=torch.float64)
    R = relative_to_world(axis_angle_to_matrix(pose), PARENTS)
    A, b = prior_rows(R, 154, 1.0)
    assert A.shape == (2, 69, 154) and b.shape == (2, 69)
    torch.testing.assert_close((b ** 2).sum(-1), prior_energy(pose), rtol=1e-10, atol=0)
    assert (A[:, :, 72:] == 0).all()
    # the slope at the rest pose: theta_j(omega) for small omega vs the rows' A omega
    R0 = axis_angle_to_matrix(torch.zeros(1, 3, dtype=torch.float64)).expand(1, 24, 3, 3).contiguous()
    A0, b0 = prior_rows(R0, 154, 1.0)
    assert (b0 == 0).all()
    om = 1e-6 * torch.randn(1, 24, 3, generator=g, dtype=torch.float64)
    R1 = axis_angle_to_matrix(om) @ R0
    _, b1 = prior_rows(R1, 154, 1.0)
    pred = (A0[..., :72] @ om.reshape(1, 72, 1))[..., 0]  # S (theta(omega) - 0) to first order = -b1
    torch.testing.assert_close(pred, -b1, rtol=0, atol=1e-10)
    assert joint_scales().shape == (23, 3) and (joint_scales() > 0).all()


def test_prior_dense_and_structured_agree(model):
    s = make_scenes(model, 3, seed=6, preset="narrow")
    ids = keypoint_ids(model, "coco17")
    uv = project_keypoints(model, s.verts, s.joints, s.K_crop, ids)
    km = keypoint_model(model)
    R0 = facing_start(uv)
    prior = sample_poses(3, seed=7, dtype=torch.float64)
    kw = dict(vertex_ids=ids, iters=3, w_pose=1.0, w_beta=1.0, w_prior=torch.tensor([0.5, 1.0, 2.0]),
              pose_prior=prior, check_front=False)
    a = solve(km, uv, s.K_crop, R0, method="structured", **kw)
    b = solve(km, uv, s.K_crop, R0, method="cholesky", **kw)
    torch.testing.assert_close(a.joints, b.joints, rtol=0, atol=1e-8)
    c = solve(km, uv, s.K_crop, R0, preset="dlt", weight_units="image", w_joint=1.0, **kw)  # algebraic rows too
    assert torch.isfinite(c.joints).all()


def test_prior_bad_input(model):
    s = make_scenes(model, 2, seed=8, preset="narrow")
    R0 = s.R_world
    with pytest.raises(ValueError, match="pose_prior must have shape \\[2, 24, 3\\]"):
        solve(model, s.uv, s.K_crop, R0, w_prior=1.0, pose_prior=torch.zeros(2, 23, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="w_prior must be a finite float >= 0"):
        solve(model, s.uv, s.K_crop, R0, w_prior=-1.0)
    from pliks_ref import temporal
    with pytest.raises(ValueError, match="w_prior"):
        temporal.solve(model, s.uv, s.K_crop, R0, w_prior=1.0)


def test_solve_keypoints_beats_the_zero_pose_oracle(model):
    """From exact COCO-17 pixels alone (no depth, no rotations given): well below the zero-pose oracle's error,
    and the heading search does better than the facing start alone."""
    s = make_scenes(model, 8, seed=0, preset="narrow")
    ids = keypoint_ids(model, "coco17")
    uv = project_keypoints(model, s.verts, s.joints, s.K_crop, ids)
    fit = solve_keypoints(model, uv, s.K_crop, iters=3)
    assert fit.verts.shape == (8, model.num_verts, 3)
    p0 = torch.zeros_like(s.pose)
    p0[:, 0] = s.pose[:, 0]
    oracle = mpjpe(model(betas=s.betas, pose=p0, transl=s.transl).joints, s.joints).mean()
    e = mpjpe(fit.joints, s.joints).mean()
    one = mpjpe(solve_keypoints(model, uv, s.K_crop, iters=3, headings=1).joints, s.joints).mean()
    assert e < 0.6 * oracle, (float(e), float(oracle))
    assert e < one, (float(e), float(one))
    assert float(fit.residuals[:, -1].median()) < 2.0  # px: the fit reproduces its keypoints


def test_solve_keypoints_bad_input(model):
    K = torch.eye(3, dtype=torch.float64)
    with pytest.raises(ValueError, match="uv must have shape \\[B, 17, 2\\]"):
        solve_keypoints(model, torch.zeros(1, 12, 2, dtype=torch.float64), K)
    with pytest.raises(ValueError, match="headings must be an int >= 1"):
        solve_keypoints(model, torch.zeros(1, 17, 2, dtype=torch.float64), K, headings=0)
    with pytest.raises(ValueError, match="needs the keypoints"):
        facing_start(torch.zeros(1, 2, 2), names=["nose", "left_eye"])
    assert len(COCO17_NAMES) == 17
