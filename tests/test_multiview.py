"""Tests for pliks_ref.multiview: C = 1 is single-view PLIKS, exact recovery, fast = dense, gradients, errors."""
import math

import numpy as np
import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref import multiview as mv
from pliks_ref import pliks
from pliks_ref.experiments.multiview import ring_rig, stereo_rig
from pliks_ref.fast import solver as st
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes

f64 = torch.float64
FUSED_ON = [False, True] if st._kernels() is not None else [False]


@pytest.fixture(scope="module")
def toy_f32(toy_arrays):
    """The toy model with float32-rounded skinning weights, not renormalised: rows sum to 1 only within ~1e-7
    (as SMPL's; exercises the (1 - sum_j W_ij) t_c term of the reduction)."""
    d = dict(toy_arrays, weights=toy_arrays["weights"].astype(np.float32).astype(np.float64))
    m = BodyModel(d, dtype=f64)
    assert 0 < (m.weights.sum(1) - 1).abs().max() < 1e-6
    return m


def _rel(a, b):
    return ((a - b).norm() / b.norm().clamp_min(1e-300)).item()


def _scene(model, B, C, seed=0, angle=10.0):
    """Bodies in a world frame (y down), a ring of C cameras at 3-6 m around the pelvis, exact pixels, R_init."""
    s = make_scenes(model, B, seed=seed)
    g = torch.Generator().manual_seed(seed + 3)
    root = s.joints[:, 0]
    K, R, t = ring_rig(root, C, torch.rand(B, generator=g, dtype=f64) * 3 + 3,
                       torch.rand(B, generator=g, dtype=f64) * 6.3)
    uv, z = mv.project_views(s.verts, K, R, t)
    assert (z > 0).all()
    R0 = random_rotations((B, 24), math.radians(angle), generator=g) @ s.R_world
    return s, K, R, t, uv, R0


# ---------------------------------------------------------------- 1. C = 1, identity extrinsics = pliks.solve
@pytest.mark.parametrize("linearize", ["current", "template"])
def test_single_identity_view_equals_pliks_solve(toy64, linearize):
    s = make_scenes(toy64, 2, seed=1)
    g = torch.Generator().manual_seed(5)
    R0 = random_rotations((2, 24), math.radians(10.0), generator=g) @ s.R_world
    ids = torch.arange(0, toy64.num_verts, 2)
    w = torch.rand(2, len(ids), generator=g, dtype=f64) + 0.1
    kw = dict(w_beta=0.3, beta_prior=s.betas * 0.5, w_pose=torch.tensor([0.2, 0.05]), betas_init=s.betas * 0.7,
              iters=3, vertex_ids=ids, linearize=linearize)
    ref = pliks.solve(toy64, s.uv[:, ids], s.K_crop, R0, w=w, preset="dlt", **kw)
    eye, zero = torch.eye(3, dtype=f64).expand(2, 1, 3, 3), torch.zeros(2, 1, 3, dtype=f64)
    for fused in FUSED_ON:
        out = mv.solve(toy64, s.uv[:, None, ids], s.K_crop[:, None], eye, zero, R0, w=w[:, None], fused=fused, **kw)
        for f in ("pose", "R_world", "betas", "transl", "verts", "joints", "t", "residuals"):
            assert _rel(getattr(out, f), getattr(ref, f)) < 1e-10, f
    naive = mv.solve_naive(toy64, s.uv[:, None, ids], s.K_crop[:, None], eye, zero, R0, w=w[:, None], **kw)
    assert _rel(naive.verts, ref.verts) < 1e-10 and _rel(naive.pose, ref.pose) < 1e-10


def test_single_posed_view_is_pliks_solve_in_its_camera_frame(toy64):
    """C = 1 with real extrinsics: the world fit, moved into the camera frame, is single-view PLIKS there.

    (Only for weights summing to 1: otherwise LBS in the camera frame, sum_j W_ij (R_c T_j + t_c), and the world body
    moved there, R_c sum_j W_ij T_j + t_c, differ by (1 - sum_j W_ij) t_c: two problems ~1e-7 apart.)
    """
    s, K, R, t, uv, R0 = _scene(toy64, 2, 1, seed=6)
    uv = uv + 0.5 * torch.randn(uv.shape, generator=torch.Generator().manual_seed(0), dtype=f64)  # inexact fit
    kw = dict(iters=3, w_beta=0.2, w_pose=0.01)
    ref = pliks.solve(toy64, uv[:, 0], K[:, 0], R[:, 0, None] @ R0, preset="dlt", **kw)
    for fused in FUSED_ON:
        out = mv.solve(toy64, uv, K, R, t, R0, fused=fused, **kw)
        verts_c = torch.einsum("bij,bnj->bni", R[:, 0], out.verts) + t[:, 0, None]
        assert _rel(verts_c, ref.verts) < 1e-10 and _rel(R[:, 0, None] @ out.R_world, ref.R_world) < 1e-10
        assert _rel(out.betas, ref.betas) < 1e-9 and _rel(out.residuals, ref.residuals) < 1e-10


# ---------------------------------------------------------------- 2. exact recovery
@pytest.mark.parametrize("C", [2, 3, 4])
def test_exact_recovery_from_several_views(toy64, toy_f32, C):
    toy64 = toy64 if C != 3 else toy_f32  # weights summing to 1 within 1e-7 change nothing
    s, K, R, t, uv, R0 = _scene(toy64, 2, C, seed=C)
    out = mv.solve(toy64, uv, K, R, t, R0, iters=5)
    assert (out.verts - s.verts).norm(dim=-1).max() < 1e-8
    assert (out.joints[:, 0] - s.joints[:, 0]).norm(dim=-1).max() < 1e-9  # world root position
    assert (out.transl - s.transl).abs().max() < 1e-9 and (out.betas - s.betas).abs().max() < 1e-7
    assert out.residuals[:, -1].max() < 1e-6 and out.residuals.shape == (2, 5)


def test_stereo_pair_and_one_rig_for_the_batch(toy64):
    """A stereo pair recovers; a rig given once ([C, 3, 3], [C, 3]) equals it given per batch element."""
    s = make_scenes(toy64, 2, seed=4)
    root = s.joints[:, 0]
    K, R, t = stereo_rig(root, torch.full((2,), 4.0, dtype=f64), torch.zeros(2, dtype=f64))
    uv, _ = mv.project_views(s.verts, K, R, t)
    R0 = random_rotations((2, 24), math.radians(10.0), generator=torch.Generator().manual_seed(0)) @ s.R_world
    out = mv.solve(toy64, uv, K, R, t, R0, iters=5)
    assert (out.verts - s.verts).norm(dim=-1).max() < 1e-7
    K1, R1, t1 = K[:1].expand(2, -1, -1, -1), R[:1].expand(2, -1, -1, -1), t[:1].expand(2, -1, -1)
    uv0, _ = mv.project_views(s.verts, K1, R1, t1)
    b = mv.solve(toy64, uv0, K1, R1, t1, R0, iters=2)
    with pytest.raises(ValueError, match="ambiguous"):  # B = C = 2: [2, 3, 3] could be a rig or one K per body
        mv.solve(toy64, uv0, K[0], R[0], t[0], R0, iters=2)
    a = mv.solve(toy64, uv0[:1], K[0], R[0], t[0], R0[:1], iters=2)  # B = 1 != C: the rig once
    assert (a.verts - b.verts[:1]).abs().max() < 1e-12  # (another batch size: rounding may differ)


# ---------------------------------------------------------------- 3. structured = dense
@pytest.mark.parametrize("weights", ["exact", "float32"])
@pytest.mark.parametrize("B,C", [(1, 1), (1, 3), (3, 2), (2, 4)])
def test_structured_matches_dense(toy64, toy_f32, B, C, weights):
    toy64 = toy64 if weights == "exact" else toy_f32
    s, K, R, t, uv, R0 = _scene(toy64, B, C, seed=B + 10 * C)
    g = torch.Generator().manual_seed(1)
    w = torch.rand(B, C, toy64.num_verts, generator=g, dtype=f64)
    w[..., ::7] = 0.0
    betas = s.betas * 0.6
    A, b = mv.build_system(toy64, uv, K, R, t, R0, betas, w)
    assert A.shape == (B, 2 * C * toy64.num_verts, 154)
    Nd, rd = A.transpose(1, 2) @ A, (A.transpose(1, 2) @ b[..., None])[..., 0]
    for fused in FUSED_ON:
        N, r = mv.normal_equations(toy64, uv, K, R, t, R0, betas, w, fused=fused)
        assert _rel(N, Nd) < 1e-12 and _rel(r, rd) < 1e-12
    kw = dict(w=w, iters=2, w_beta=0.1, w_pose=0.01, betas_init=betas)
    ref = mv.solve_naive(toy64, uv, K, R, t, R0, **kw)
    for fused in FUSED_ON:
        out = mv.solve(toy64, uv, K, R, t, R0, fused=fused, **kw)
        for f in ("pose", "betas", "transl", "verts", "t", "residuals"):
            assert _rel(getattr(out, f), getattr(ref, f)) < 1e-10, (fused, f)


def test_dense_rows_are_the_camera_frame_dlt(toy64):
    """A_c x - b_c = w (K_r - u_r e3)^T (R_c X(x) + t_c) at random x: the reduction A_c = A' T_c is exact."""
    s, K, R, t, uv, R0 = _scene(toy64, 2, 3, seed=7)
    g = torch.Generator().manual_seed(2)
    w = torch.rand(2, 3, toy64.num_verts, generator=g, dtype=f64)
    A, b = mv.build_system(toy64, uv, K, R, t, R0, s.betas, w)
    x = torch.randn(2, 154, generator=g, dtype=f64) * 0.1
    X = pliks.linear_model_verts(toy64, R0, s.betas, x)  # [B, n, 3] world
    Xc = torch.einsum("bcij,bnj->bcni", R, X) + t[:, :, None]  # [B, C, n, 3]
    e3 = torch.tensor([0.0, 0.0, 1.0], dtype=f64)
    q = (K[:, :, None, :2] - uv[..., None] * e3) * w[..., None, None]  # [B, C, n, 2, 3]
    rows = (q * Xc[..., None, :]).sum(-1).reshape(2, -1)  # [B, C n 2]
    assert _rel((A @ x[..., None])[..., 0] - b, rows) < 1e-12


def test_half_body_unseen_in_one_view_still_recovers(toy64):
    s, K, R, t, uv, R0 = _scene(toy64, 2, 3, seed=3)
    w = torch.ones(uv.shape[:3], dtype=f64)
    w[:, 0, toy64.v_template[:, 0] > 0] = 0.0  # view 0 sees only the right half
    for fused in FUSED_ON:
        out = mv.solve(toy64, uv, K, R, t, R0, w=w, iters=5, fused=fused)
        assert (out.verts - s.verts).norm(dim=-1).max() < 1e-8


# ---------------------------------------------------------------- 4. gradients
def test_gradcheck_wrt_uv(toy64):
    """Few vertices (3 per segment), 2 views, w_beta > 0; outputs: translation, shape, root pose."""
    ids = torch.cat([(toy64.segments == k).nonzero()[:3, 0] for k in range(24)])
    s, K, R, t, uv, R0 = _scene(toy64, 1, 2, seed=2, angle=5.0)
    uv = uv[:, :, ids].clone().requires_grad_(True)

    def f(u):
        r = mv.solve(toy64, u, K, R, t, R0, vertex_ids=ids, iters=2, w_beta=0.1)
        return torch.cat([r.transl.flatten(), r.betas.flatten(), r.pose[:, :2].flatten()])

    assert torch.autograd.gradcheck(f, (uv,), eps=1e-6, atol=1e-6, rtol=1e-4)


# ---------------------------------------------------------------- initialisation helpers
def test_world_rotations_and_are_init(toy64):
    s, K, R, t, uv, R0 = _scene(toy64, 2, 3, seed=5)
    Rcam = R[:, :, None] @ s.R_world[:, None]  # [B, C, 24, 3, 3] camera-frame rotations of each view
    assert _rel(mv.world_rotations(Rcam[:, 1], R[:, 1]), s.R_world) < 1e-14
    g = torch.Generator().manual_seed(0)
    noisy = random_rotations((2, 3, 24), math.radians(5.0), generator=g) @ Rcam
    wts = torch.tensor([[1.0, 3.0, 2.0], [5.0, 1.0, 1.0]], dtype=f64)
    best = mv.are_init(noisy, R, wts)
    assert _rel(best[0], mv.world_rotations(noisy[0:1, 1], R[0:1, 1])[0]) < 1e-14
    assert _rel(best[1], mv.world_rotations(noisy[1:2, 0], R[1:2, 0])[0]) < 1e-14
    mean = mv.are_init(noisy, R, combine="mean")
    assert _rel(mv.are_init(Rcam, R, combine="mean"), s.R_world) < 1e-12
    assert torch.allclose(mean.transpose(-1, -2) @ mean, torch.eye(3, dtype=f64).expand(2, 24, 3, 3), atol=1e-12)
    ang = lambda A: torch.arccos(((A.transpose(-1, -2) @ s.R_world).diagonal(0, -2, -1).sum(-1) - 1) / 2)  # noqa
    assert ang(mean).mean() < 5.0 * math.pi / 180  # the mean of 3 views beats each view's 5 degrees
    with pytest.raises(ValueError, match="combine"):
        mv.are_init(noisy, R, combine="median")


# ---------------------------------------------------------------- 5. bad inputs
def test_bad_inputs_raise_clear_errors(toy64):
    s, K, R, t, uv, R0 = _scene(toy64, 1, 2, seed=0)
    ok = dict(model=toy64, uv=uv, K=K, R_cam=R, t_cam=t, R_init=R0)

    def bad(match, **kw):
        with pytest.raises((ValueError, TypeError), match=match):
            mv.solve(**(ok | kw))

    bad(r"uv must have shape \[B, C, n, 2\]", uv=uv[:, 0])
    bad(r"uv must have shape \[1, 2, 576, 2\]", uv=uv[:, :, :10])
    bad(r"K must have shape \[1, 2, 3, 3\]", K=K[:, :1])
    K2 = K.clone()
    K2[0, 1, 2, 0] = 1.0
    bad("K must have last row", K=K2)
    bad("R_cam must hold rotations.*view 1", R_cam=R * torch.tensor([1.0, 1.1], dtype=f64)[None, :, None, None])
    bad(r"R_cam must have shape \[1, 2, 3, 3\]", R_cam=R[..., :2])
    bad(r"t_cam must have shape \[1, 2, 3\]", t_cam=t[:, :1])
    bad("t_cam contains NaN", t_cam=t * float("nan"))
    bad("R_init must hold rotations", R_init=R0 * 2)
    bad(r"w must have shape \[1, 2, 576\]", w=torch.ones(1, 576, dtype=f64))
    bad("w must be >= 0", w=-torch.ones(1, 2, 576, dtype=f64))
    bad("all zero", w=torch.zeros(1, 2, 576, dtype=f64))
    bad("does not support depth_prior", w_depth=1.0, depth_prior=torch.ones(1, dtype=f64))
    bad("iters", iters=0)
    bad("linearize", linearize="x")
    bad(r"betas_init must have shape \[1, 10\]", betas_init=torch.zeros(1, 3, dtype=f64))
    ids = torch.arange(10)
    bad("equations for 154 unknowns", uv=uv[:, :, ids], vertex_ids=ids)
    # a view that sees the body behind itself: the DLT rows are sign-blind, check_front is not
    R2 = R.clone()
    R2[:, 1] = torch.diag(torch.tensor([-1.0, 1.0, -1.0], dtype=f64)) @ R[:, 1]  # camera 1 turned around
    t2 = t.clone()
    t2[:, 1] = t[:, 1] * torch.tensor([-1.0, 1.0, -1.0], dtype=f64)
    uv2, z2 = mv.project_views(s.verts, K, R2, t2)
    assert (z2[:, 1] < 0).all()
    with pytest.raises(ValueError, match=r"behind a camera .* \[\[0, 1\]\]"):
        mv.solve(toy64, uv2, K, R2, t2, R0, iters=3)


def test_open_model_subset(open_model64):
    """The open model (float32 weights: sum_j W_ij = 1 within 3e-8), 985 vertices, 2 views: fast = dense, exact fit."""
    ids = torch.arange(0, open_model64.num_verts, 7)
    s, K, R, t, uv, R0 = _scene(open_model64, 1, 2, seed=9)
    uv = uv[:, :, ids]
    ref = mv.solve_naive(open_model64, uv, K, R, t, R0, vertex_ids=ids, iters=4)
    for fused in FUSED_ON:
        out = mv.solve(open_model64, uv, K, R, t, R0, vertex_ids=ids, iters=4, fused=fused)
        assert _rel(out.verts, ref.verts) < 1e-10 and _rel(out.betas, ref.betas) < 1e-9
    assert (out.verts - s.verts).norm(dim=-1).max() < 1e-8


def test_experiment_runs_small(toy64):
    """The experiment's protocol on the toy model: 8 rows per noise level; exact pixels are fitted exactly."""
    from pliks_ref.experiments.multiview import run

    res = run(n=2, noise_px=(0.0,), model=toy64, iters=7)  # the thin toy body converges slower than the open model
    assert len(res["rows"]) == 8 and "| rig |" in res["markdown"]
    assert all(r["mpjpe"] < 1e-6 and r["root"] < 1e-6 for r in res["rows"])
