"""Tests for pliks_ref.pliks: the linear system, its solution, convergence, regularisers, gradients, bad input."""
import math

import numpy as np
import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref.are import estimate_rotations
from pliks_ref.camera import intrinsics_from_fov, project
from pliks_ref.pliks_naive import build_system_naive
from pliks_ref.pliks import (build_system, linear_model_verts, num_unknowns, pose_from_solution, solve as _solve,
                             solve_least_squares, unpack)
from pliks_ref.rotations import axis_angle_to_matrix, matrix_to_axis_angle, random_rotations, rotation_angle
from pliks_ref.toy_model import toy_model_arrays


def solve(*args, **kw):
    """The algebraic solver (``preset="dlt"``): these tests check the DLT rows of Eqs. 6-7 and their passes."""
    if "options" not in kw:
        kw.setdefault("preset", "dlt")
    return _solve(*args, **kw)


DEG = math.pi / 180


def _toy(num_betas=10, kid=False, dtype=torch.float64):
    """The toy model (generic shape space; with ``kid`` an 11th direction)."""
    d = toy_model_arrays(num_betas=num_betas - int(kid), kid=kid)
    return BodyModel(d, num_betas=num_betas, kid=kid, dtype=dtype)


@pytest.fixture(scope="module")
def toy():
    return _toy()


def scene(model, B, seed=0, pose_std=0.3, dtype=torch.float64):
    """Posed bodies (no pose blend shapes) seen by wide-FOV 1280x720 cameras, off-centre, 2-8 m away."""
    g = torch.Generator().manual_seed(seed)
    betas = torch.randn(B, model.num_betas, generator=g, dtype=dtype)
    pose = torch.randn(B, 24, 3, generator=g, dtype=dtype) * pose_std
    upright = axis_angle_to_matrix(torch.tensor([math.pi, 0, 0], dtype=dtype))  # model Y up -> camera y down
    pose[:, 0] = matrix_to_axis_angle(upright @ axis_angle_to_matrix(0.5 * torch.randn(B, 3, generator=g, dtype=dtype)))
    fov = (60 + 30 * torch.rand(B, generator=g, dtype=dtype)) * DEG
    K = torch.stack([intrinsics_from_fov(1280, 720, float(f), dtype=dtype) for f in fov])
    z = 2 + 6 * torch.rand(B, generator=g, dtype=dtype)
    u = 1280 * (0.15 + 0.7 * torch.rand(B, generator=g, dtype=dtype))
    v = 720 * (0.3 + 0.4 * torch.rand(B, generator=g, dtype=dtype))
    ray = torch.linalg.solve(K, torch.stack([u, v, torch.ones_like(u)], -1)[..., None])[..., 0]
    transl = ray * z[:, None]
    out = model(betas.to(model.dtype), pose.to(model.dtype), transl.to(model.dtype), pose_blendshapes=False)
    return dict(betas=betas, pose=pose, transl=transl, K=K, out=out, uv=project(out.verts.to(dtype), K),
                R=out.T[..., :3, :3].to(dtype))


def _perturb(R, deg, seed=1):
    g = torch.Generator().manual_seed(seed)
    return random_rotations(R.shape[:2], deg * DEG, generator=g, dtype=R.dtype) @ R


def _mm(a, b):
    return ((a - b).norm(dim=-1).mean() * 1000).item()


def _subset(model, per_segment, seed=0):
    """``per_segment`` vertices of every segment (sorted indices)."""
    g = torch.Generator().manual_seed(seed)
    ids = [torch.nonzero(model.segments == k).flatten() for k in range(24)]
    return torch.cat([i[torch.randperm(len(i), generator=g)[:per_segment]] for i in ids]).sort().values


# ---------------------------------------------------------------- the linear system
@pytest.mark.parametrize("linear_model", ["blended", "segment"])
def test_build_system_matches_naive(toy, linear_model):
    s = scene(toy, 2)
    ids = _subset(toy, 2)
    g = torch.Generator().manual_seed(5)
    w = torch.rand(2, len(ids), generator=g, dtype=torch.float64)
    betas = torch.randn(2, 10, generator=g, dtype=torch.float64)
    R = _perturb(s["R"], 10)
    K = s["K"].clone()
    K[:, 0, 1] = 3.0  # skew is kept
    for depth_target in ("joint", "t"):
        kw = dict(w=w, vertex_ids=ids, linear_model=linear_model, w_beta=0.3, beta_prior=betas * 0.5, w_pose=0.2,
                  depth_prior=s["transl"][:, 2], w_depth=0.7, depth_target=depth_target)
        A, b = build_system(toy, s["uv"][:, ids], K, R, betas, **kw)
        An, bn = build_system_naive(toy, s["uv"][:, ids], K, R, betas, **kw)
        assert A.shape == (2, 2 * len(ids) + 10 + 72 + 1, num_unknowns(10))
        torch.testing.assert_close(A, An, atol=1e-10, rtol=1e-10)
        torch.testing.assert_close(b, bn, atol=1e-10, rtol=1e-10)


def test_rows_are_dlt_of_linear_model(toy):
    """A x - b (image rows) == w_i (K_r - u_r e3) . X_i(x) for any x, and the row residual is w Z (u_hat - u)."""
    s = scene(toy, 3)
    g = torch.Generator().manual_seed(2)
    x = torch.randn(3, num_unknowns(10), generator=g, dtype=torch.float64) * 0.05
    x[:, -72:] += s["transl"].repeat(1, 24)
    betas = s["betas"] * 0.9
    w = torch.rand(3, toy.num_verts, generator=g, dtype=torch.float64)
    A, b = build_system(toy, s["uv"], s["K"], s["R"], betas, w=w)
    X = linear_model_verts(toy, s["R"], betas, x)  # [3, N, 3]
    uv_hat = project(X, s["K"])
    direct = (w[..., None] * X[..., 2:] * (uv_hat - s["uv"])).reshape(3, -1)
    torch.testing.assert_close((A @ x[..., None])[..., 0] - b, direct, atol=1e-9, rtol=1e-9)


def test_linear_model_is_lbs_at_zero_omega(toy):
    """omega = 0, t_j = LBS skinning translations, dbeta = beta - beta_lin reproduces the posed model exactly."""
    s = scene(toy, 2)
    b_lin = s["betas"] * 0.3
    x = torch.cat([torch.zeros(2, 72, dtype=torch.float64), s["betas"] - b_lin, s["out"].T[..., :3, 3].reshape(2, 72)], 1)
    torch.testing.assert_close(linear_model_verts(toy, s["R"], b_lin, x), s["out"].verts, atol=1e-12, rtol=0)
    om, db, t = unpack(x, 10)
    assert om.shape == (2, 24, 3) and db.shape == (2, 10) and t.shape == (2, 24, 3)


def test_pose_from_solution_round_trip(toy):
    """The root joint's skinning translation t_0 = transl + j_0 - R_0 j_0 (at the true world rotations and betas)
    gives back the posed model, its relative pose and transl."""
    s = scene(toy, 3, seed=2)
    t0 = s["out"].T[:, 0, :3, 3]  # [B, 3] the root's skinning translation
    out, R_rel, transl = pose_from_solution(toy, s["R"], s["betas"], t0)
    torch.testing.assert_close(out.verts, s["out"].verts, atol=1e-12, rtol=0)
    torch.testing.assert_close(transl, s["transl"], atol=1e-12, rtol=0)
    torch.testing.assert_close(R_rel, axis_angle_to_matrix(s["pose"]), atol=1e-12, rtol=0)


@pytest.mark.parametrize("method", ["cholesky", "lstsq", "qr"])
def test_least_squares_matches_numpy(method):
    g = torch.Generator().manual_seed(0)
    for B, M, P in [(1, 40, 10), (3, 200, 154)]:
        A = torch.randn(B, M, P, generator=g, dtype=torch.float64) * torch.logspace(0, 3, P, dtype=torch.float64)
        b = torch.randn(B, M, generator=g, dtype=torch.float64)
        x = solve_least_squares(A, b, method)
        ref = np.stack([np.linalg.lstsq(a, bb, rcond=None)[0] for a, bb in zip(A.numpy(), b.numpy())])
        np.testing.assert_allclose(x.numpy(), ref, rtol=1e-8, atol=1e-10)


# ---------------------------------------------------------------- solve: accuracy
@pytest.mark.parametrize("B", [1, 3])
def test_solve_exact_rotations_recovers_mesh(toy, B):
    s = scene(toy, B, seed=B)
    r = solve(toy, s["uv"], s["K"], s["R"])
    assert _mm(r.verts, s["out"].verts) < 1e-4
    torch.testing.assert_close(r.betas, s["betas"], atol=1e-7, rtol=0)
    torch.testing.assert_close(r.transl, s["transl"], atol=1e-8, rtol=0)  # transl = t_0 - (j_0 - R_0 j_0)
    torch.testing.assert_close(axis_angle_to_matrix(r.pose), axis_angle_to_matrix(s["pose"]), atol=1e-8, rtol=0)
    torch.testing.assert_close(r.t, s["out"].T[..., :3, 3], atol=1e-8, rtol=0)
    torch.testing.assert_close(r.joints, s["out"].joints, atol=1e-8, rtol=0)
    assert r.residuals.shape == (B, 1) and (r.residuals < 1e-5).all()
    assert r.verts.shape == (B, toy.num_verts, 3) and r.R_world.shape == (B, 24, 3, 3)


def test_posed_model_reproduces_linear_solution(toy):
    """At omega -> 0 the linear model's vertices and the posed (pose, betas, transl) model coincide."""
    s = scene(toy, 2)
    R = _perturb(s["R"], 15)
    r = solve(toy, s["uv"], s["K"], R, iters=5)
    A, b = build_system(toy, s["uv"], s["K"], r.R_world, r.betas)
    x = solve_least_squares(A, b)
    om, db, t = unpack(x, 10)
    assert om.abs().max() < 1e-8 and db.abs().max() < 1e-8
    torch.testing.assert_close(linear_model_verts(toy, r.R_world, r.betas, x), r.verts, atol=1e-9, rtol=0)


def test_perturbed_rotations_converge(toy):
    s = scene(toy, 4)
    R = _perturb(s["R"], 15)
    err = {lin: [_mm(solve(toy, s["uv"], s["K"], R, iters=i, linearize=lin).verts, s["out"].verts) for i in (1, 3, 5)]
           for lin in ("current", "template")}
    assert err["current"][1] < 1.0 and err["current"][2] < 1e-4  # quadratic convergence
    assert err["template"][2] > 100 * err["current"][2]  # the paper's scheme converges far slower


def test_residuals_decrease_and_single_K(toy):
    s = scene(toy, 2)
    r = solve(toy, s["uv"], s["K"], _perturb(s["R"], 15), iters=4)
    assert r.residuals.shape == (2, 4) and (r.residuals[:, 1:] < r.residuals[:, :-1]).all()
    assert (r.residuals[:, -1] < 1e-3).all()  # pixels
    one = solve(toy, s["uv"][:1], s["K"][0], s["R"][:1])  # one [3, 3] K for the batch
    assert _mm(one.verts, s["out"].verts[:1]) < 1e-4


def test_methods_and_dtypes_agree(toy):
    s = scene(toy, 2)
    R = _perturb(s["R"], 5)
    ref = solve(toy, s["uv"], s["K"], R, iters=2)
    for method in ("lstsq", "qr"):
        r = solve(toy, s["uv"], s["K"], R, iters=2, method=method)
        torch.testing.assert_close(r.verts, ref.verts, atol=1e-9, rtol=0)
    toy32 = _toy(dtype=torch.float32)
    r32 = solve(toy32, s["uv"].float(), s["K"].float(), R.float(), iters=2)
    assert r32.verts.dtype == torch.float32 and r32.pose.dtype == torch.float32
    assert _mm(r32.verts.double(), ref.verts) < 0.05  # float64 solve inside: float32 inputs stay accurate


def test_vertex_subset_and_weights(toy):
    s = scene(toy, 2)
    ids = _subset(toy, 6)
    r = solve(toy, s["uv"][:, ids], s["K"], _perturb(s["R"], 10), iters=4, vertex_ids=ids)
    assert r.verts.shape == (2, toy.num_verts, 3) and _mm(r.verts, s["out"].verts) < 1e-3
    # outliers with zero weight are ignored
    uv = s["uv"].clone()
    bad = torch.arange(0, toy.num_verts, 7)
    uv[:, bad] += 200.0
    w = torch.ones(2, toy.num_verts, dtype=torch.float64)
    w[:, bad] = 0
    r = solve(toy, uv, s["K"], s["R"], w=w)
    assert _mm(r.verts, s["out"].verts) < 1e-4


def test_regularisers(toy):
    s = scene(toy, 2)
    prior = torch.full((2, 10), 0.3, dtype=torch.float64)
    r = solve(toy, s["uv"], s["K"], s["R"], w_beta=1e12, beta_prior=prior)
    torch.testing.assert_close(r.betas, prior, atol=1e-4, rtol=0)
    R = _perturb(s["R"], 10)
    r = solve(toy, s["uv"], s["K"], R, w_pose=1e14)
    assert rotation_angle(r.R_world, R).max() < 1e-4
    zp = s["out"].joints[:, 0, 2] + 0.5
    r = solve(toy, s["uv"], s["K"], s["R"], depth_prior=zp, w_depth=1e12, iters=3)  # linearised row: iterate
    torch.testing.assert_close(r.joints[:, 0, 2], zp, atol=1e-3, rtol=0)
    r = solve(toy, s["uv"], s["K"], s["R"], depth_prior=zp, w_depth=1e12, depth_target="t", iters=3)
    torch.testing.assert_close(r.t[:, 0, 2], zp, atol=1e-3, rtol=0)
    # a consistent prior changes nothing
    r = solve(toy, s["uv"], s["K"], s["R"], w_beta=5.0, beta_prior=s["betas"], w_pose=5.0,
              depth_prior=s["out"].joints[:, 0, 2], w_depth=5.0)
    assert _mm(r.verts, s["out"].verts) < 1e-4
    # per-sample weights
    r = solve(toy, s["uv"], s["K"], s["R"], w_beta=torch.tensor([0.0, 1e12], dtype=torch.float64))
    assert r.betas[1].abs().max() < 1e-4 and (r.betas[0] - s["betas"][0]).abs().max() < 1e-6


def test_kid_model_11_betas():
    kid = _toy(num_betas=11, kid=True)
    s = scene(kid, 2)
    assert build_system(kid, s["uv"], s["K"], s["R"])[0].shape[-1] == num_unknowns(11) == 155
    r = solve(kid, s["uv"], s["K"], _perturb(s["R"], 10), iters=6)
    assert r.betas.shape == (2, 11) and _mm(r.verts, s["out"].verts) < 1e-3


def test_segment_model_differs(toy):
    s = scene(toy, 2)
    r = solve(toy, s["uv"], s["K"], s["R"], linear_model="segment")
    assert torch.isfinite(r.verts).all() and _mm(r.verts, s["out"].verts) > 1.0  # not exact for blended data


# ---------------------------------------------------------------- gradients
def test_gradcheck_solve(toy):
    s = scene(toy, 1)
    ids = _subset(toy, 4)
    R = _perturb(s["R"], 5)
    uv = s["uv"][:, ids].clone().requires_grad_(True)
    w = torch.rand(1, len(ids), generator=torch.Generator().manual_seed(0), dtype=torch.float64) + 0.5
    w.requires_grad_(True)
    top = s["K"][:, :2].clone().requires_grad_(True)  # K's last row must stay [0, 0, 1]

    def f(uv, w, top):
        K = torch.cat([top, s["K"][:, 2:]], 1)
        r = solve(toy, uv, K, R, w=w, vertex_ids=ids, iters=2, w_beta=0.1)
        return r.pose, r.betas, r.transl

    assert torch.autograd.gradcheck(f, (uv, w, top), fast_mode=True)


def test_gradcheck_are_then_solve(toy):
    """End to end: 3D vertices -> ARE -> PLIKS, differentiable w.r.t. the 3D vertices."""
    s = scene(toy, 1)
    ids = _subset(toy, 4)
    X = s["out"].verts[:, ids].clone().requires_grad_(True)

    def f(X):
        R0 = estimate_rotations(toy, X, vertex_ids=ids)
        return solve(toy, project(X, s["K"]), s["K"], R0, vertex_ids=ids, iters=1, w_beta=0.1).pose

    assert torch.autograd.gradcheck(f, (X,), fast_mode=True)


# ---------------------------------------------------------------- bad input
def test_bad_inputs(toy):
    s = scene(toy, 2)
    uv, K, R = s["uv"], s["K"], s["R"]
    N = toy.num_verts

    def raises(match, **kw):
        args = dict(uv=uv, K=K, R_init=R)
        args.update(kw)
        with pytest.raises(ValueError, match=match):
            solve(toy, **args)

    raises("uv must have shape", uv=uv[0])
    raises("uv must have shape", uv=uv[:, :10])
    raises("K must have shape", K=K[:1])
    raises("K must have shape", K=K[0, :2])
    raises("R_init must have shape", R_init=R[:1])
    raises("R_init must have shape", R_init=R[:, :23])
    nan = uv.clone()
    nan[0, 3, 1] = float("nan")
    raises("uv contains NaN", uv=nan)
    Kinf = K.clone()
    Kinf[1, 0, 0] = float("inf")
    raises("K contains NaN", K=Kinf)
    Kbad = K.clone()
    Kbad[:, 2, 0] = 0.1
    raises(r"last row \[0, 0, 1\]", K=Kbad)
    raises("w must have shape", w=torch.ones(2, N - 1, dtype=torch.float64))
    raises("w must be >= 0", w=-torch.ones(2, N, dtype=torch.float64))
    w0 = torch.ones(2, N, dtype=torch.float64)
    w0[1] = 0
    raises("w is all zero for batch elements \\[1\\]", w=w0)
    raises("w is all zero", w=w0, w_beta=1.0, w_pose=1.0)  # regularisers cannot pin the 72 translations
    raises("betas_init must have shape", betas_init=torch.zeros(2, 9, dtype=torch.float64))
    raises("beta_prior must have shape", beta_prior=torch.zeros(3, 10, dtype=torch.float64), w_beta=1.0)
    raises("w_beta must be", w_beta=-1.0)
    raises("needs depth_prior", w_depth=1.0)
    raises("depth_prior must have shape", w_depth=1.0, depth_prior=torch.zeros(2, 1, dtype=torch.float64))
    raises("iters must be", iters=0)
    raises("method must be", method="svd")
    raises("linearize must be", linearize="foo")
    raises("linear_model must be", linear_model="foo")
    raises("vertex_ids must be in", uv=uv[:, :100], vertex_ids=torch.arange(N - 50, N + 50))
    raises("vertex_ids must not repeat", uv=uv[:, :100], vertex_ids=torch.zeros(100, dtype=torch.long))
    raises("equations for 154 unknowns", uv=uv[:, :20], vertex_ids=torch.arange(20))
    # a body behind the camera: mirror the points' depth by flipping the camera (uv through K with f < 0)
    Kflip = K.clone()
    Kflip[:, :2, :2] *= -1
    raises("behind the camera", K=Kflip)
    # a joint with no weighted vertex: its omega/t have no equation
    wj = torch.ones(2, N, dtype=torch.float64)
    wj[:, toy.weights[:, 23] > 0] = 0
    raises("rank deficient", w=wj)


# ---------------------------------------------------------------- the open body model (done-when figures)
def test_open_model_accuracy(open_model64):
    m = open_model64
    s = scene(m, 3, seed=7)
    r = solve(m, s["uv"], s["K"], s["R"])
    assert _mm(r.verts, s["out"].verts) < 1e-4
    R = _perturb(s["R"], 15)
    errs = [_mm(solve(m, s["uv"], s["K"], R, iters=i).verts, s["out"].verts) for i in (3, 4)]
    assert errs[0] <= 0.1 and errs[1] <= 1e-3, errs


def test_open_model_are_then_pliks(open_model64):
    m = open_model64
    s = scene(m, 3, seed=8)
    R0 = estimate_rotations(m, s["out"].verts)  # exact 3D vertices, unknown shape
    mpjpe = [_mm(solve(m, s["uv"], s["K"], R0, iters=i).joints, s["out"].joints) for i in (2, 3)]
    assert mpjpe[0] <= 2.0 and mpjpe[1] <= 0.01, mpjpe


def test_linear_model_verts_accepts_no_betas(toy):
    R = random_rotations((2, 24), generator=torch.Generator().manual_seed(9))
    x = torch.zeros(2, num_unknowns(toy.num_betas), dtype=torch.float64)
    zero = torch.zeros(2, toy.num_betas, dtype=torch.float64)
    torch.testing.assert_close(linear_model_verts(toy, R, None, x), linear_model_verts(toy, R, zero, x))


def test_r_init_must_be_rotations():
    """R_init must hold rotations: a scaled one would otherwise give a 'perfect' fit with det(R_world) = 1.331."""
    from pliks_ref.synth import make_scenes

    model = BodyModel.load(dtype=torch.float64)
    s = make_scenes(model, 2, seed=0, preset="narrow")
    R = axis_angle_to_matrix(s.pose)
    from pliks_ref.are import relative_to_world
    Rw = relative_to_world(R, model.parents)
    solve(model, s.uv, s.K_crop, Rw)  # rotations: fine
    with pytest.raises(ValueError, match=r"R_init must hold rotations.*batch element 0, joint 0"):
        solve(model, s.uv, s.K_crop, 1.1 * Rw)
    Rm = Rw.clone()
    Rm[1, 5] = Rm[1, 5] @ torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64))  # a reflection
    with pytest.raises(ValueError, match=r"batch element 1, joint 5 .*det = -1"):
        solve(model, s.uv, s.K_crop, Rm)


@pytest.mark.parametrize("method", ["structured", "cholesky"])
def test_solver_follows_in_place_model_edits(method):
    """The structured solver's cached plan must not outlive an in-place edit of the model."""
    from pliks_ref.are import relative_to_world
    from pliks_ref.synth import make_scenes

    model = BodyModel.load(dtype=torch.float64)
    s = make_scenes(model, 2, seed=1, preset="narrow")
    Rw = relative_to_world(axis_angle_to_matrix(s.pose), model.parents)
    solve(model, s.uv, s.K_crop, Rw, method=method)  # builds (and caches) the plan
    with torch.no_grad():
        model.v_template[:, 1] += 0.05  # everything 5 cm up, in place
        model.shapedirs.mul_(1.2)
    fast = solve(model, s.uv, s.K_crop, Rw, method=method)
    ref = solve(model, s.uv, s.K_crop, Rw, method="lstsq")  # dense, no cache
    assert (fast.verts - ref.verts).abs().max() < 1e-6


@pytest.mark.parametrize("method", ["structured", "cholesky", "qr", "lstsq"])
def test_empty_batch_and_dtype_errors(method):
    """B = 0 gives empty results; bad dtypes and types raise up front naming the argument."""
    model = BodyModel.load(dtype=torch.float64)
    f64 = dict(dtype=torch.float64)
    uv, K = torch.zeros(0, 6890, 2, **f64), torch.eye(3, **f64).expand(0, 3, 3)
    R = torch.eye(3, **f64).expand(0, 24, 3, 3)
    res = solve(model, uv, K, R, method=method, iters=2)
    assert res.verts.shape == (0, 6890, 3) and res.pose.shape == (0, 24, 3) and res.residuals.shape == (0, 2)
    assert model(betas=torch.zeros(0, 10, **f64)).verts.shape == (0, 6890, 3)
    if method != "structured":
        return
    X = torch.rand(1, 6890, 3, **f64)
    for dt in (torch.float16, torch.int64):
        with pytest.raises(TypeError, match="solve_dtype must be"):
            solve(model, torch.zeros(1, 6890, 2, **f64), torch.eye(3, **f64)[None], torch.eye(3, **f64).expand(1, 24, 3, 3),
                  solve_dtype=dt)

        with pytest.raises(TypeError, match="verts must be float32 or float64"):
            estimate_rotations(model, X.to(dt), torch.zeros(1, 10, **f64))
    with pytest.raises(TypeError, match="betas must be a torch.Tensor"):
        estimate_rotations(model, X, np.zeros((1, 10)))
    with pytest.raises(TypeError, match="w must be a torch.Tensor"):
        estimate_rotations(model, X, torch.zeros(1, 10, **f64), w=np.ones((1, 6890)))
    with pytest.raises(TypeError, match="num_betas must be a positive int"):
        BodyModel.load(num_betas="10")
