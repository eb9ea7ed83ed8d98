"""Tests for the reprojection objective (pliks_ref.reprojection) and the solver presets: its rows, its start, the
structured twin, exact-input convergence, gradients, and that it does not collapse on noisy pixels."""
import math

import pytest
import torch

from pliks_ref import reprojection as rp
from pliks_ref.are import estimate_rotations
from pliks_ref.camera import fixed_intrinsics, project
from pliks_ref.experiments.common import gt_uvd, lift_uvd, load_model
from pliks_ref.fast import solver as st
from pliks_ref.pliks import pose_from_solution, solve
from pliks_ref.rotations import axis_angle_to_matrix, random_rotations
from pliks_ref.synth import make_scenes
from pliks_ref.system import PRESETS, SolveOptions

from test_pliks import _mm, _perturb, _subset, _toy, scene

f64 = torch.float64
HAS_NUMBA = st._kernels() is not None


@pytest.fixture(scope="module")
def toy():
    return _toy()


@pytest.fixture(scope="module")
def open_model():
    return load_model()


def test_rows_vanish_at_an_exact_fit_and_carry_the_residual(toy):
    s = scene(toy, 2)
    X = s["out"].verts
    uv_hat, w_gn, D, z_ref = rp.gauss_newton_rows(X, s["uv"], s["K"])
    assert (uv_hat - s["uv"]).abs().max() < 1e-9 and D.abs().max() < 1e-9
    torch.testing.assert_close(z_ref, X[..., 2].mean(-1))
    torch.testing.assert_close(w_gn, z_ref[:, None] / X[..., 2])
    # a pixel residual r becomes the in-plane shift -Z K^-1 r at the vertex's depth: it projects back onto uv
    r = torch.randn(s["uv"].shape, generator=torch.Generator().manual_seed(0), dtype=f64)
    _, _, D, _ = rp.gauss_newton_rows(X, s["uv"] + r, s["K"])
    assert D[..., 2].abs().max() == 0
    torch.testing.assert_close(project(X - D, s["K"]), s["uv"] + r)
    with pytest.raises(ValueError, match="behind the camera"):
        rp.gauss_newton_rows(X * torch.tensor([1.0, 1.0, -1.0], dtype=f64), s["uv"], s["K"])


def test_rigid_translation_is_exact_on_exact_pixels(toy):
    s = scene(toy, 3)
    R, betas = s["R"], s["betas"]
    w = torch.rand(3, toy.num_verts, generator=torch.Generator().manual_seed(1), dtype=f64) + 0.2
    t0 = rp.rigid_translation(toy, s["uv"], s["K"], R, betas, w)
    X = rp.posed_vertices(toy, R, betas, t0)
    assert _mm(X, s["out"].verts) < 1e-6
    out, _, _ = pose_from_solution(toy, R, betas, t0)  # the same body as the solver's own posing
    assert (out.verts - X).abs().max() < 1e-12


@pytest.mark.parametrize("fused", [False] + ([True] if HAS_NUMBA else []))
def test_structured_equals_dense(toy, fused, monkeypatch):
    monkeypatch.setattr(st, "FUSED", fused)
    s = scene(toy, 3, seed=4)
    R = _perturb(s["R"], 10)
    g = torch.Generator().manual_seed(2)
    uv = s["uv"] + 0.5 * torch.randn(s["uv"].shape, generator=g, dtype=f64)
    w = torch.rand(3, toy.num_verts, generator=g, dtype=f64) + 0.3
    for kw in (dict(), dict(iters=2, w_beta=0.3, w_pose=0.1), dict(w_joint=0.0, w_depth=1.0,
                                                                   depth_prior=s["out"].joints[:, 0, 2])):
        ref = solve(toy, uv, s["K"], R, w=w, method="cholesky", **kw)
        out = solve(toy, uv, s["K"], R, w=w, **kw)
        assert (out.verts - ref.verts).abs().max() < 1e-8, kw
        # px; the structured chord step starts from the unrefined factor solution (it is the refinement), the dense
        # one from the refined: they differ by a fraction of the normal equations' rounding
        assert (out.residuals - ref.residuals).abs().max() < 1e-6, kw


def test_exact_pixels_converge_quadratically(toy):
    s = scene(toy, 4)
    R = _perturb(s["R"], 10)
    err = [_mm(solve(toy, s["uv"], s["K"], R, iters=i).verts, s["out"].verts) for i in (1, 2, 3, 4, 5)]
    assert err[4] < 1e-6  # mm
    assert err[2] < 0.2 * err[1] ** 1.5 and err[3] < 0.2 * err[2] ** 1.5  # quadratic, not linear
    assert solve(toy, s["uv"], s["K"], s["R"], iters=5, betas_init=s["betas"]).residuals[:, -1].max() < 1e-6


def test_gradcheck_through_the_robust_solve(toy):
    s = scene(toy, 1)
    ids = _subset(toy, 4)
    R = _perturb(s["R"], 5)
    uv = s["uv"][:, ids].clone().requires_grad_(True)
    w = (torch.rand(1, len(ids), generator=torch.Generator().manual_seed(0), dtype=f64) + 0.5).requires_grad_(True)

    def f(uv, w):
        r = solve(toy, uv, s["K"], R, w=w, vertex_ids=ids, iters=2, w_beta=0.1)
        return r.pose, r.betas, r.transl

    assert torch.autograd.gradcheck(f, (uv, w), fast_mode=True)
    g = torch.autograd.grad(solve(toy, uv, s["K"], R, w=w, vertex_ids=ids, method="cholesky").transl.sum(), uv)[0]
    assert torch.isfinite(g).all() and g.abs().max() > 0


def test_noisy_pixels_do_not_collapse_the_body(open_model):
    """Table 2's protocol (ARE at 7 m with Eq. 2's fixed K, template shape) with 2 px of i.i.d. noise: the algebraic
    rows pull the body near the camera; the default keeps its depth and beats its ARE start."""
    m = open_model
    s = make_scenes(m, 4, seed=3, preset="narrow")
    g = torch.Generator().manual_seed(5)
    uv = s.uv + 2.0 * torch.randn(s.uv.shape, generator=g, dtype=f64)
    _, d = gt_uvd(s.verts, s.joints[:, 0], s.K_crop)
    R0 = estimate_rotations(m, lift_uvd(uv, d, fixed_intrinsics(s.crop_size, batch=4, dtype=f64), 7.0))
    ratio = {}
    for preset in ("robust", "dlt"):
        r = solve(m, uv, s.K_crop, R0, preset=preset)
        ratio[preset] = (r.joints[:, 0, 2] / s.joints[:, 0, 2]).median().item()
        if preset == "robust":
            err = (r.joints - r.joints[:, :1] - s.joints + s.joints[:, :1]).norm(dim=-1).mean().item()
    assert 0.95 < ratio["robust"] < 1.05 and ratio["dlt"] < 0.5
    assert err < 0.015  # m, root-aligned MPJPE (9.3 mm); its ARE start: 43 mm, 22 mm with the true betas


def test_image_units_do_not_depend_on_the_scale_of_w(toy):
    s = scene(toy, 2, seed=6)
    R = _perturb(s["R"], 5)
    w = torch.rand(2, toy.num_verts, generator=torch.Generator().manual_seed(3), dtype=f64) + 0.5
    a = solve(toy, s["uv"], s["K"], R, w=w, w_beta=5.0, method="cholesky")
    b = solve(toy, s["uv"], s["K"], R, w=3 * w, w_beta=5.0, method="cholesky")
    assert (a.verts - b.verts).abs().max() < 1e-9
    c = solve(toy, s["uv"], s["K"], R, w=w, w_beta=5.0, weight_units="raw", method="cholesky")
    d = solve(toy, s["uv"], s["K"], R, w=3 * w, w_beta=5.0, weight_units="raw", method="cholesky")
    assert (c.verts - d.verts).abs().max() > 1e-6  # raw weights compete with rows that grew 3x
    o = rp.raw_weights(SolveOptions(w_beta=2.0, w_joint=0.5), w, s["K"], torch.tensor([4.0, 5.0], dtype=f64),
                       toy.num_verts)
    sw, f2 = (w ** 2).sum(-1), s["K"][:, :2, :2].det().abs()
    torch.testing.assert_close(o.w_beta, 2.0 * sw * torch.tensor([16.0, 25.0], dtype=f64))
    torch.testing.assert_close(o.w_joint, 0.5 * sw * f2)
    assert o.weight_units == "raw" and o.w_pose == 0.0


def test_presets(toy):
    assert PRESETS["robust"] == PRESETS["robust"] and PRESETS["robust"].objective == "reprojection"
    p = PRESETS["paper"]
    assert (p.objective, p.weight_units, p.linearize, float(p.w_joint)) == ("algebraic", "raw", "template", 0.0)
    assert PRESETS["dlt"].linearize == "current" and PRESETS["dlt"].objective == "algebraic"
    s = scene(toy, 1)
    R = _perturb(s["R"], 5)
    a = solve(toy, s["uv"], s["K"], R, preset="paper", iters=2)
    b = solve(toy, s["uv"], s["K"], R, objective="algebraic", weight_units="raw", w_joint=0.0, linearize="template",
              iters=2)
    assert torch.equal(a.verts, b.verts)
    with pytest.raises(TypeError, match="preset must be one of"):
        solve(toy, s["uv"], s["K"], R, preset="fast")
    with pytest.raises(TypeError, match="preset= goes with option keywords only"):
        solve(toy, s["uv"], s["K"], R, preset="dlt", options=SolveOptions())
    with pytest.raises(ValueError, match="needs linearize='current'"):
        solve(toy, s["uv"], s["K"], R, linearize="template")
    with pytest.raises(ValueError, match="objective must be"):
        solve(toy, s["uv"], s["K"], R, objective="geometric")
    with pytest.raises(ValueError, match="weight_units must be"):
        solve(toy, s["uv"], s["K"], R, weight_units="pixels")
    assert math.isfinite(float(a.residuals[0, -1]))


@pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed")
def test_fused_start_and_rows_equal_torch(toy):
    from pliks_ref.fast.plan import _plan
    from pliks_ref.fast.reproj import gauss_newton_inputs, start_rows
    from pliks_ref.fast.solver import _xg

    B = 12  # enough bodies for every numba thread to run several (per-thread scratch arrays)
    s = scene(toy, B, seed=7)
    g = torch.Generator().manual_seed(8)
    uv = s["uv"] + torch.randn(s["uv"].shape, generator=g, dtype=f64)
    X = s["out"].verts + 0.01 * torch.randn(s["out"].verts.shape, generator=g, dtype=f64)
    beta = 0.5 * torch.randn(B, toy.num_betas, generator=g, dtype=f64)
    R = random_rotations((B, 24), 0.2, generator=g, dtype=f64) @ s["R"]
    ids = torch.randperm(toy.num_verts, generator=g)[:toy.num_verts // 2]  # a vertex subset, shuffled
    for w in (None, torch.rand(B, toy.num_verts, generator=g, dtype=f64) + 0.1):
        w_ = None if w is None else w[:, ids]
        for lm in ("blended", "segment"):  # one kernel on the plan's skinning groups; posing + rows (segment)
            plan = _plan(toy, ids, lm, f64)
            fz = start_rows(toy, plan, R, beta, ids, uv[:, ids], s["K"], w_, True, xg=_xg(plan, beta),
                            skin_groups=lm == "blended")
            tr = start_rows(toy, plan, R, beta, ids, uv[:, ids], s["K"], w_, False)
            o_ = plan.groups[2]  # the fused outputs are in group order, D as [B, 3, n]
            tr = (tr[0][:, o_], tr[1][:, o_], tr[2][:, o_].transpose(1, 2), tr[3])
            for a, b in zip(fz, tr):
                torch.testing.assert_close(a, b, atol=1e-9, rtol=1e-12)
        order = torch.randperm(toy.num_verts, generator=g).numpy()  # a group order
        c, sn = math.cos(0.5), math.sin(0.5)  # and a rotated crop: K's 2 x 2 block full
        K_rot = s["K"].clone()
        K_rot[:, :2, :2] = torch.tensor([[c, -sn], [sn, c]], dtype=f64) @ s["K"][:, :2, :2]
        off = 0.02 * torch.randn(B, 3, generator=g, dtype=f64)
        for K, o in ((s["K"], None), (K_rot, off)):
            fz = gauss_newton_inputs(X, uv, K, w, True, order, offset=o)
            tr = gauss_newton_inputs(X, uv, K, w, False, offset=o)
            tr = (tr[0][:, order], tr[1][:, order], tr[2][:, order].transpose(1, 2), tr[3])  # group order
            for a, b in zip(fz, tr):
                torch.testing.assert_close(a, b, atol=1e-10, rtol=1e-12)


@pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed")
def test_fused_rotate_equals_rodrigues():
    from pliks_ref.fast.reproj import rotate

    g = torch.Generator().manual_seed(11)
    R = random_rotations((5, 24), 3.0, generator=g, dtype=f64)
    for scale in (0.0, 1e-4, 1e-2, 1.0, 3.0):  # zero, the Taylor branch (theta^2 < 1e-6) and beyond
        omega = scale * torch.randn(5, 24, 3, generator=g, dtype=f64)
        torch.testing.assert_close(rotate(R, omega, True), axis_angle_to_matrix(omega) @ R, atol=1e-14, rtol=0)


@pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed")
def test_fused_joint_rows_and_their_chord_residual_equal_torch(toy):
    from pliks_ref.fast.reproj import add_joint_rows, joint_chord_residual
    from pliks_ref.reprojection import chord_rotations
    from pliks_ref.system import num_unknowns, unpack

    B = 12  # enough bodies for every numba thread to run several (per-thread scratch arrays)
    s = scene(toy, B, seed=9)
    g = torch.Generator().manual_seed(10)
    nb = toy.num_betas
    P = num_unknowns(nb)
    bl = 0.5 * torch.randn(B, nb, generator=g, dtype=f64)
    x = 0.05 * torch.randn(B, P, generator=g, dtype=f64)
    w = torch.rand(B, generator=g, dtype=f64) * 5 + 0.1
    N0 = torch.randn(B, P, P, generator=g, dtype=f64)
    r0 = torch.randn(B, P, generator=g, dtype=f64)
    out = [add_joint_rows(toy, s["R"], bl, w, N0.clone(), r0.clone(), fz) for fz in (True, False)]
    for a, b in zip(out[0][:2], out[1][:2]):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)
    Rx = chord_rotations(s["R"], unpack(x, nb)[0])
    fz, tr = (joint_chord_residual(toy, s["R"], Rx, bl, x, o[2], w, f) for o, f in zip(out, (True, False)))
    torch.testing.assert_close(fz, tr, atol=1e-12, rtol=0)
    assert fz.abs().max() > 1e-6  # a real residual, not zeros on both sides


@pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed")
def test_fused_chord_limit_equals_torch():
    from pliks_ref.fast import gn_kernels

    g = torch.Generator().manual_seed(12)
    x0 = torch.randn(6, 154, generator=g, dtype=f64)
    x0[0, :72] = 0.0  # a zero step: the floor alone
    for scale in (1e-6, 0.01, 1.0):  # corrections that pass whole, and larger ones that are scaled down
        x1 = x0 + scale * torch.randn(6, 154, generator=g, dtype=f64)
        out = x1.clone()
        gn_kernels.chord_limit(x0.numpy(), out.numpy(), 72, 0.2, rp.CHORD_FLOOR)
        torch.testing.assert_close(out, rp.chord_limit(x0, x1, 0.2), atol=1e-14, rtol=0)
