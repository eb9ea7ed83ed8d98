"""The end-to-end pipeline pieces: conventions, ground truth, ARE / PLIKS stages, losses, schedule."""
import math

import pytest
import torch

from pliks_ref.learn import pipeline as P
from pliks_ref.learn.losses import LOSS_WEIGHTS, body_losses, mesh_loss, weighted_sum
from pliks_ref.metrics import mpjpe
from pliks_ref.synth import make_scenes

S = 128


@pytest.fixture(scope="module")
def kid_model():
    from pliks_ref import BodyModel
    return BodyModel.load(num_betas=11, kid=True)


@pytest.fixture(scope="module")
def scene(kid_model):
    sc = make_scenes(kid_model, 6, seed=3, crop_size=S, preset="wide")
    g = torch.Generator().manual_seed(0)
    seg = kid_model.segments
    ids = torch.cat([(seg == k).nonzero()[:, 0][torch.randperm(int((seg == k).sum()), generator=g)[:30]]
                     for k in range(24)]).sort().values
    gt = P.targets(kid_model, sc.pose, sc.betas, sc.transl, sc.K_crop, S, ids)
    f = sc.K_crop[:, :2, :2].det().abs().sqrt()
    cam = torch.stack([2 * f / (S * gt["joints"][:, 0, 2]), gt["joints2d"][:, 0, 0], gt["joints2d"][:, 0, 1]], -1)
    return sc, ids, gt, cam


def test_normalised_pixels_round_trip():
    uv = torch.rand(3, 5, 2) * 2 - 1
    assert torch.allclose(P.to_normalised(P.to_pixels(uv, S), S), uv, atol=1e-6)
    assert P.to_pixels(torch.tensor([-1.0, 1.0]), S).tolist() == [0.0, S]


def test_targets_match_scene(kid_model, scene):
    sc, ids, gt, _ = scene
    assert torch.allclose(gt["verts"], sc.verts, atol=1e-5)
    assert torch.allclose(P.to_pixels(gt["uvd"][..., :2], S), sc.uv[:, ids], atol=1e-3)
    assert torch.allclose(gt["uvd"][..., 2], sc.verts[:, ids, 2] - sc.joints[:, :1, 2], atol=1e-5)
    assert gt["uvd"][..., :2].abs().max() < 1.0  # the body is inside its crop


def test_lift_mesh_inverts_projection(scene):
    """With the true K, Eq. 2 lifts the ground-truth uvd back onto the vertices exactly."""
    sc, ids, gt, cam = scene
    f = sc.K_crop[:, 0, 0]
    cam_true = cam.clone()
    cam_true[:, 0] = 2 * f / (S * gt["joints"][:, 0, 2])
    X = P.lift_mesh(gt["uvd"], cam_true, S, K=sc.K_crop)
    assert torch.allclose(X, sc.verts[:, ids], atol=1e-4)


def test_weak_perspective_depth_consistent():
    cam = torch.tensor([[0.5, 0.1, -0.2]])
    z = P.weak_perspective_depth(cam, S, 500.0)
    # a 1 m root-relative offset spans s * S / 2 pixels = f / z pixels
    assert math.isclose(float(cam[0, 0] * S / 2), float(500.0 / z[0]), rel_tol=1e-6)


def test_stages_on_ground_truth(kid_model, scene):
    """ARE on the exact mesh is close; PLIKS with the known K then recovers the body almost exactly."""
    sc, ids, gt, cam = scene
    w = torch.ones(len(sc), ids.numel())
    are = P.are_stage(kid_model, gt["uvd"], w, sc.betas, cam, S, ids)
    e_are = mpjpe(are.joints, gt["joints"]).mean()
    pk = P.pliks_stage(kid_model, gt["uvd"], w, sc.betas, cam, S, ids, are.R_world, sc.K_crop, w_beta=10.0)
    e_pk = mpjpe(pk.joints, gt["joints"]).mean()
    assert e_pk < 10.0 < e_are < 150.0, (e_are, e_pk)
    assert ((pk.joints[:, 0] - gt["joints"][:, 0]).norm(dim=-1) / gt["joints"][:, 0, 2]).max() < 0.03  # root within 3 % of depth (one pass)
    # wrong intrinsics cost accuracy: the weak-perspective K is the worst
    Kw = P.solver_intrinsics("weak", sc.K_crop, S)
    pw = P.pliks_stage(kid_model, gt["uvd"], w, sc.betas, cam, S, ids, are.R_world, Kw, w_beta=10.0)
    assert mpjpe(pw.joints, gt["joints"]).mean() > 3 * e_pk


def test_solver_intrinsics_fov(scene):
    sc, _, _, _ = scene
    K = P.solver_intrinsics("fov", sc.K_crop, S, sc.K, sc.bbox_center, sc.bbox_size)
    W, H = sc.image_size
    f_guess = math.hypot(W, H) * S / sc.bbox_size  # [B]
    assert torch.allclose(K[:, 0, 0], f_guess.to(K.dtype), rtol=1e-5)
    assert torch.allclose(K[:, :2, 2], sc.K_crop[:, :2, 2], atol=1e-3)  # same crop: same principal point
    with pytest.raises(ValueError, match="mode"):
        P.solver_intrinsics("orthographic", sc.K_crop, S)
    with pytest.raises(ValueError, match="K_full"):
        P.solver_intrinsics("fov", sc.K_crop, S)


def test_losses_zero_at_ground_truth(kid_model, scene):
    sc, ids, gt, cam = scene
    st = P.StageOutput(R_rel=gt["R_rel"], R_world=gt["R_rel"], betas=gt["betas"], transl=sc.transl, verts=gt["verts"],
                       joints=gt["joints"], joints2d=gt["joints2d"])
    t = body_losses(st, gt)
    assert all(float(v) < 1e-10 for v in t.values())
    assert float(mesh_loss(gt["uvd"], gt["uvd"])) == 0.0
    t2 = {k: torch.tensor(1.0) for k in ("pose", "betas", "j2d", "j3d", "mesh")}
    assert math.isclose(float(weighted_sum(t2)), sum(LOSS_WEIGHTS.values()), rel_tol=1e-6)
    with pytest.raises(ValueError, match="keys"):
        weighted_sum({"bogus": torch.tensor(1.0)})
    with pytest.raises(ValueError, match="same shape"):
        mesh_loss(gt["uvd"], gt["uvd"][:, :-1])


def test_pipeline_gradients_reach_network_outputs(kid_model, scene):
    """End to end differentiable: ARE and PLIKS pass gradients to uvd, w, betas (float32 network side)."""
    sc, ids, gt, cam = scene
    uvd = (gt["uvd"] + 0.01 * torch.randn_like(gt["uvd"])).float().requires_grad_(True)
    w = torch.full((len(sc), ids.numel()), 0.7, requires_grad=True)
    betas = sc.betas.float().clone().requires_grad_(True)
    m32 = kid_model
    are = P.are_stage(m32, uvd, w, betas, cam.float(), S, ids)
    pk = P.pliks_stage(m32, uvd, w, betas, cam.float(), S, ids, are.R_world, sc.K_crop.float(), w_beta=10.0)
    loss = weighted_sum(body_losses(pk, {k: v.float() for k, v in gt.items()}))
    loss.backward()
    for name, t in (("uvd", uvd), ("w", w), ("betas", betas)):
        assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0, name


def test_training_losses_same_on_the_differentiable_fast_path(kid_model, scene, monkeypatch):
    """A fixed batch through ARE and PLIKS (float32 network side): the losses and the gradients on uvd, w, betas are
    the same with the fused solve and implicit gradients (pliks_ref.fast.implicit) as with autograd through the
    pure-torch moments, to float32 tolerance."""
    from pliks_ref.fast import implicit

    sc, ids, gt, cam = scene
    g = torch.Generator().manual_seed(3)
    uvd0 = (gt["uvd"] + 0.01 * torch.randn(gt["uvd"].shape, generator=g, dtype=gt["uvd"].dtype)).float()
    out = []
    for on in (True, False):
        monkeypatch.setattr(implicit, "FUSED_GRAD", on)
        uvd = uvd0.clone().requires_grad_(True)
        w = torch.full((len(sc), ids.numel()), 0.7, requires_grad=True)
        betas = sc.betas.float().clone().requires_grad_(True)
        are = P.are_stage(kid_model, uvd, w, betas, cam.float(), S, ids)
        pk = P.pliks_stage(kid_model, uvd, w, betas, cam.float(), S, ids, are.R_world, sc.K_crop.float(), w_beta=10.0,
                           w_pose=1.0, w_joint=0.3)
        loss = weighted_sum(body_losses(pk, {k: v.float() for k, v in gt.items()}))
        loss.backward()
        out.append((loss.detach(), uvd.grad, w.grad, betas.grad))
    for a, b in zip(*out):
        torch.testing.assert_close(a, b, atol=1e-5 * float(b.abs().max()), rtol=1e-4)


def test_heatmap_loss_minimum_and_mask():
    from pliks_ref.learn.losses import heatmap_loss

    h = 16
    coord = torch.tensor([[-0.3, 0.55, 2.0]], dtype=torch.float64)  # the last lies outside the crop
    j = torch.arange(h, dtype=torch.float64)
    jstar = (coord + 1) * h / 2 - 0.5
    perfect = (-0.5 * (j - jstar[..., None]) ** 2).requires_grad_()  # log of the label itself: the minimum
    base = heatmap_loss(perfect, coord)
    base.backward()
    assert perfect.grad[0, :2].abs().max() < 1e-12  # stationary at the label
    assert perfect.grad[0, 2].abs().max() == 0  # outside the crop: no gradient
    worse = heatmap_loss(perfect.detach().roll(1, -1), coord)
    assert float(worse) > float(base.detach())
    with pytest.raises(ValueError, match="logits must be"):
        heatmap_loss(perfect.detach(), coord[:, :2])


def test_pliks_stage_solver_choice(kid_model, scene):
    """``solver="dlt"`` is the default bit for bit; ``"robust"`` is solve's robust preset with unscaled weights."""
    from pliks_ref.pliks import solve

    sc, ids, gt, cam = scene
    g = torch.Generator().manual_seed(1)
    uvd = gt["uvd"].clone()
    uvd[..., :2] += torch.randn(uvd[..., :2].shape, generator=g, dtype=uvd.dtype) * (2 * 2.0 / S)  # 2 px noise
    w = torch.full((len(sc), ids.numel()), 0.8, dtype=uvd.dtype)
    are = P.are_stage(kid_model, uvd, w, sc.betas, cam, S, ids)
    kw = dict(w_beta=30.0, w_pose=3.0, w_joint=0.3)
    args = (kid_model, uvd, w, sc.betas, cam, S, ids, are.R_world, sc.K_crop)
    base = P.pliks_stage(*args, **kw)
    dlt = P.pliks_stage(*args, **kw, solver="dlt")
    for f in ("R_world", "betas", "transl", "verts", "joints", "joints2d"):
        assert torch.equal(getattr(base, f), getattr(dlt, f)), f
    rob = P.pliks_stage(*args, **kw, solver="robust")
    assert (rob.joints - dlt.joints).abs().max() > 1e-3  # another solver, another answer
    ref = solve(kid_model, P.to_pixels(uvd[..., :2], S), sc.K_crop, are.R_world, w=w, betas_init=sc.betas,
                preset="robust", beta_prior=sc.betas, vertex_ids=ids, check_front=False, **kw)
    assert torch.allclose(rob.joints, ref.joints, atol=1e-9)  # the weights go in unscaled (image units)
    # w_joint = 0 means the robust preset's own joint rows (1.0), not none
    r0 = P.pliks_stage(*args, w_beta=30.0, w_pose=3.0, w_joint=0.0, solver="robust")
    r1 = P.pliks_stage(*args, w_beta=30.0, w_pose=3.0, w_joint=1.0, solver="robust")
    assert torch.equal(r0.joints, r1.joints)
    # on exact pixels the robust solver recovers the body too
    are_gt = P.are_stage(kid_model, gt["uvd"], torch.ones_like(w), sc.betas, cam, S, ids)
    pk = P.pliks_stage(kid_model, gt["uvd"], torch.ones_like(w), sc.betas, cam, S, ids, are_gt.R_world, sc.K_crop,
                       w_beta=10.0, solver="robust")
    assert mpjpe(pk.joints, gt["joints"]).mean() < 10.0
    with pytest.raises(ValueError, match="solver"):
        P.pliks_stage(*args, solver="gauss")
