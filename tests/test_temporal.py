"""Tests for pliks_ref.temporal: T = 1 is pliks.solve, exact recovery, chain solver = dense, gradients, errors."""
import math

import pytest
import torch

from pliks_ref import pliks
from pliks_ref import temporal as tp
from pliks_ref.checks import RankDeficientError
from pliks_ref.fast import chain_frames, use_fused
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes
from pliks_ref.temporal_chain import chain_factor

f64 = torch.float64


def _rel(a, b):
    return ((a - b).norm() / b.norm().clamp_min(1e-300)).item()


def _sequence(model, T, seed=0, angle=8.0):
    """A smooth sequence: one scene's body, its pose and translation drifting linearly, one camera; exact pixels."""
    s = make_scenes(model, 1, seed=seed)
    g = torch.Generator().manual_seed(seed + 11)
    dpose = 0.15 * (torch.rand(1, 24, 3, generator=g, dtype=f64) - 0.5)
    s_f = torch.linspace(0, 1, T, dtype=f64)[:, None, None]  # [T, 1, 1]
    pose = s.pose + s_f * dpose  # [T, 24, 3]
    transl = s.transl + s_f[:, 0] * torch.tensor([0.05, -0.02, 0.1], dtype=f64)  # [T, 3]
    betas = s.betas.expand(T, -1)
    out = model(betas, pose, transl, pose_blendshapes=False)
    K = s.K_crop[0]
    p = out.verts @ K.T  # [T, N, 3]
    uv = p[..., :2] / p[..., 2:]
    R_true = out.T[..., :3, :3]
    R0 = random_rotations((T, 24), math.radians(angle), generator=g) @ R_true
    return dict(betas=s.betas[0], pose=pose, transl=transl, verts=out.verts, R=R_true, K=K, uv=uv, R0=R0)


# ---------------------------------------------------------------- 1. T = 1, lambda = 0 is pliks.solve
def test_single_frame_equals_pliks_solve(toy64):
    s = make_scenes(toy64, 1, seed=1)
    g = torch.Generator().manual_seed(5)
    R0 = random_rotations((1, 24), math.radians(10.0), generator=g) @ s.R_world
    ids = torch.arange(0, toy64.num_verts, 2)
    uv = s.uv[:, ids] + 0.3 * torch.randn(1, len(ids), 2, generator=g, dtype=f64)  # inexact fit
    w = torch.rand(1, len(ids), generator=g, dtype=f64) + 0.1
    kw = dict(w=w, w_beta=0.3, w_pose=0.05, iters=3, vertex_ids=ids)
    ref = pliks.solve(toy64, uv, s.K_crop, R0, betas_init=s.betas * 0.7, beta_prior=s.betas * 0.5, preset="dlt",
                      **kw)
    out = tp.solve(toy64, uv, s.K_crop[0], R0, betas_init=s.betas[0] * 0.7, beta_prior=s.betas[0] * 0.5, **kw)
    for f in ("pose", "R_world", "betas", "transl", "verts", "joints", "t", "residuals"):
        assert _rel(getattr(out, f), getattr(ref, f)) < 1e-8, f
    assert _rel(out.beta, ref.betas[0]) < 1e-8


# ---------------------------------------------------------------- 2. exact recovery, shared beta
def test_exact_recovery_of_a_smooth_sequence(toy64):
    """lambda = 0: every frame and the shared shape recovered from exact pixels after a few passes."""
    q = _sequence(toy64, 4, seed=2)
    out = tp.solve(toy64, q["uv"], q["K"], q["R0"], w_beta=1e-9, iters=6)
    assert _rel(out.beta, q["betas"]) < 1e-6
    assert (out.verts - q["verts"]).abs().max() < 1e-7  # metres
    assert _rel(out.R_world, q["R"]) < 1e-8 and (out.transl - q["transl"]).abs().max() < 1e-7
    assert out.residuals[:, -1].max() < 1e-6 and (out.betas == out.beta).all()


@pytest.mark.parametrize("tj", ["all", "root"])
def test_exact_recovery_with_smoothing_of_a_still_body(toy64, tj):
    """lambda > 0: the smoothness terms vanish only on a motionless body; there the truth is the fixed point."""
    q = _sequence(toy64, 3, seed=6)
    still = {k: q[k][:1].expand(3, *q[k].shape[1:]) for k in ("uv", "R", "verts", "transl")}
    R0 = random_rotations((3, 24), math.radians(8.0), generator=torch.Generator().manual_seed(1)) @ still["R"]
    out = tp.solve(toy64, still["uv"], q["K"], R0, lambda_pose=10.0, lambda_transl=100.0, w_beta=1e-9, iters=6,
                   transl_joints=tj)
    assert _rel(out.beta, q["betas"]) < 1e-6 and (out.verts - still["verts"]).abs().max() < 1e-7


def test_smoothing_bias_is_small_for_small_lambda(toy64):
    """On a moving body lambda > 0 biases the fit (the truth has nonzero velocity), continuously in lambda."""
    q = _sequence(toy64, 4, seed=2)
    errs = [(tp.solve(toy64, q["uv"], q["K"], q["R0"], lambda_pose=lam, lambda_transl=lam, w_beta=1e-9, iters=6)
             .verts - q["verts"]).norm(dim=-1).mean().item() for lam in (1e-4, 1e-2, 1.0)]
    assert errs[0] < 1e-5 and errs[0] < errs[1] < errs[2]


# ---------------------------------------------------------------- 3. chain solver = dense stacked system
@pytest.mark.parametrize("T", [1, 2, 5])
@pytest.mark.parametrize("tj", ["all", "root"])
def test_fast_equals_naive(toy64, T, tj):
    q = _sequence(toy64, T, seed=3)
    g = torch.Generator().manual_seed(T)
    uv = q["uv"] + 0.5 * torch.randn(q["uv"].shape, generator=g, dtype=f64)
    w = torch.rand(uv.shape[:2], generator=g, dtype=f64) + 0.5
    kw = dict(w=w, lambda_pose=30.0, lambda_transl=500.0, w_beta=0.5, beta_prior=q["betas"] * 0.5, w_pose=0.01,
              iters=2, transl_joints=tj)
    fast = tp.solve(toy64, uv, q["K"], q["R0"], **kw)
    naive = tp.solve_naive(toy64, uv, q["K"], q["R0"], **kw)
    for f in ("pose", "R_world", "beta", "transl", "verts", "t", "residuals"):
        assert _rel(getattr(fast, f), getattr(naive, f)) < 1e-9, f


def test_chain_solve_equals_dense_inverse():
    """The bordered block-tridiagonal solver on a random SPD system of that structure."""
    g = torch.Generator().manual_seed(0)
    T, m, nb = 4, tp.NL, 3
    P = T * m + nb
    X = torch.randn(P + 5, P, generator=g, dtype=f64)
    N = X.T @ X
    mask = torch.zeros(P, P, dtype=torch.bool)
    for f in range(T):
        for h in range(max(f - 1, 0), min(f + 2, T)):
            mask[f * m:(f + 1) * m, h * m:(h + 1) * m] = True
    for f in range(1, T):  # the frame couplings are block diagonal in 3x3 blocks
        blk = torch.block_diag(*[torch.ones(3, 3)] * (m // 3)).bool()
        mask[f * m:(f + 1) * m, (f - 1) * m:f * m] = blk
        mask[(f - 1) * m:f * m, f * m:(f + 1) * m] = blk
    mask[T * m:], mask[:, T * m:] = True, True
    N = N * mask + P * torch.eye(P, dtype=f64)  # still SPD (diagonally dominant enough)
    r = torch.randn(P, generator=g, dtype=f64)
    A = torch.stack([N[f * m:(f + 1) * m, f * m:(f + 1) * m] for f in range(T)])
    k = torch.arange(m // 3)
    B = torch.stack([N[f * m:(f + 1) * m, (f - 1) * m:f * m].reshape(m // 3, 3, m // 3, 3)[k, :, k, :]
                     for f in range(1, T)])  # [T-1, 48, 3, 3]
    C = torch.stack([N[f * m:(f + 1) * m, T * m:] for f in range(T)])
    y, z = tp.chain_solve(A, B, C, N[T * m:, T * m:], r[:T * m].view(T, m), r[T * m:])
    x = torch.linalg.solve(N, r)
    assert _rel(torch.cat([y.reshape(-1), z]), x) < 1e-12
    if use_fused(A):  # the numba chain (pliks_ref.fast.chain_frames) on the frames' full normal matrices
        P1 = m + nb  # each frame's public order [omega, beta, t], its shape block D / T
        loc = torch.cat([torch.arange(72), torch.arange(72 + nb, P1)])
        diag = torch.zeros(T, m // 3, 3, 3, dtype=f64)  # half of the diagonal 3x3 blocks as the smoothness terms
        k = torch.arange(m // 3)
        for f in range(T):
            diag[f] = 0.5 * A[f].reshape(m // 3, 3, m // 3, 3)[k, :, k, :]

        def frames(A):
            Nf = torch.zeros(T, P1, P1, dtype=f64)
            Nf[:, loc[:, None], loc] = A - torch.stack([torch.block_diag(*d) for d in diag])
            Nf[:, loc, 72:72 + nb], Nf[:, 72:72 + nb, loc] = C, C.transpose(1, 2)
            return Nf
        D = N[T * m:, T * m:]
        yf, zf = chain_frames(frames(A), loc, diag, B, D)(r[:T * m].view(T, m), r[T * m:])
        assert _rel(torch.cat([yf.reshape(-1), zf]), x) < 1e-12
        for T_ in (1, 2, 3):  # the twist at either end
            Nt = N[:T_ * m, :T_ * m]
            Nt = torch.cat([torch.cat([Nt, N[:T_ * m, T * m:]], 1), torch.cat([N[T * m:, :T_ * m], D], 1)])
            rt = torch.cat([r[:T_ * m], r[T * m:]])
            yt, zt = chain_frames(frames(A)[:T_], loc, diag[:T_], B[:T_ - 1], D)(rt[:T_ * m].view(T_, m), rt[T_ * m:])
            assert _rel(torch.cat([yt.reshape(-1), zt]), torch.linalg.solve(Nt, rt)) < 1e-12, T_
        for f in range(T):  # an indefinite pivot in any frame: None (the torch twin names it, below)
            bad = A.clone()
            bad[f, 0, 1] = bad[f, 1, 0] = 10 * (bad[f, 0, 0] * bad[f, 1, 1]).sqrt()
            assert chain_frames(frames(bad), loc, diag, B, D) is None, f
        with pytest.raises(RankDeficientError) as e:
            chain_factor(bad, B, C, D)
        assert T - 1 in e.value.batch


def test_rotation_rows_match_the_cross_product():
    g = torch.Generator().manual_seed(1)
    R = random_rotations((2, 24), generator=g).to(f64)
    om = torch.randn(2, 24, 3, generator=g, dtype=f64)
    from pliks_ref.rotations import skew
    G = tp.rotation_rows(R)
    assert torch.allclose((G @ om[..., None])[..., 0], (skew(om) @ R).reshape(2, 24, 9), atol=1e-14)
    assert torch.allclose(G.transpose(-1, -2) @ G, 2 * torch.eye(3, dtype=f64).expand(2, 24, 3, 3), atol=1e-13)


# ---------------------------------------------------------------- 4. gradients
def test_gradcheck_through_solve(toy64):
    q = _sequence(toy64, 2, seed=4)
    ids = torch.arange(0, toy64.num_verts, 6)
    uv = q["uv"][:, ids].clone().requires_grad_(True)

    def f(uv_):
        out = tp.solve(toy64, uv_, q["K"], q["R0"], vertex_ids=ids, lambda_pose=1.0, lambda_transl=1.0, w_beta=0.1,
                       iters=1)
        return out.verts[:, ::40], out.beta

    # eps 1e-4: the fit's rounding noise (~1e-11 m) swamps central differences below ~1e-5 px
    assert torch.autograd.gradcheck(f, (uv,), eps=1e-4, atol=1e-5, rtol=1e-3)


# ---------------------------------------------------------------- 5. bad inputs
def test_bad_inputs_name_the_argument(toy64):
    q = _sequence(toy64, 2, seed=5)
    uv, K, R0 = q["uv"], q["K"], q["R0"]
    nb = toy64.num_betas
    cases = [
        (dict(uv=uv[0]), r"uv must have shape \[T, n, 2\]"),
        (dict(uv=uv[:, :10]), r"uv must have shape \[2, %d, 2\]" % toy64.num_verts),
        (dict(K=K[:2]), r"K must have shape \[2, 3, 3\]"),
        (dict(R_init=R0[:1]), r"R_init must have shape \[2, 24, 3, 3\]"),
        (dict(R_init=R0 * 1.1), "R_init must hold rotations"),
        (dict(w=torch.ones(2, 5, dtype=f64)), r"w must have shape \[2, %d\]" % toy64.num_verts),
        (dict(w=torch.zeros(2, toy64.num_verts, dtype=f64)), "w is all zero for frames"),
        (dict(betas_init=torch.zeros(2, nb, dtype=f64)), r"betas_init must have shape \[%d\]" % nb),
        (dict(beta_prior=torch.zeros(nb + 1, dtype=f64)), r"beta_prior must have shape \[%d\]" % nb),
        (dict(lambda_pose=-1.0), "lambda_pose must be"),
        (dict(lambda_transl=torch.ones(2)), "lambda_transl must be a float"),
        (dict(iters=0), "iters must be an int"),
        (dict(transl_joints="limbs"), "transl_joints must be"),
        (dict(uv=torch.full_like(uv, float("nan"))), "uv contains NaN"),
    ]
    for over, msg in cases:
        kw = dict(uv=uv, K=K, R_init=R0, w_beta=0.1)
        kw.update(over)
        with pytest.raises(ValueError, match=msg):
            tp.solve(toy64, **kw)


# ---------------------------------------------------------------- 6. the reprojection objective
def test_reprojection_single_frame_equals_pliks_solve(toy64):
    """T = 1, lambda = 0, objective="reprojection": single-view solve's Gauss-Newton rows (raw units, no joint rows,
    no chord step), weighted, noisy."""
    s = make_scenes(toy64, 1, seed=4)
    g = torch.Generator().manual_seed(6)
    R0 = random_rotations((1, 24), math.radians(10.0), generator=g) @ s.R_world
    uv = s.uv + 0.5 * torch.randn(s.uv.shape, generator=g, dtype=f64)
    w = torch.rand(uv.shape[:2], generator=g, dtype=f64) + 0.2
    ref = pliks.solve(toy64, uv, s.K_crop, R0, w, objective="reprojection", weight_units="raw", w_joint=0.0,
                      chord_limit=0.0, w_beta=0.3, iters=3)
    out = tp.solve(toy64, uv, s.K_crop[0], R0, w, objective="reprojection", w_beta=0.3, iters=3)
    for f in ("pose", "betas", "transl", "verts", "residuals"):
        assert _rel(getattr(out, f), getattr(ref, f)) < 1e-8, f


@pytest.mark.parametrize("T", [1, 3])
def test_reprojection_fast_equals_naive(toy64, T):
    q = _sequence(toy64, T, seed=7)
    g = torch.Generator().manual_seed(T + 20)
    uv = q["uv"] + 0.5 * torch.randn(q["uv"].shape, generator=g, dtype=f64)
    kw = dict(lambda_pose=30.0, lambda_transl=500.0, w_beta=0.5, iters=2, objective="reprojection")
    fast = tp.solve(toy64, uv, q["K"], q["R0"], **kw)
    naive = tp.solve_naive(toy64, uv, q["K"], q["R0"], **kw)
    for f in ("pose", "beta", "transl", "verts", "residuals"):
        assert _rel(getattr(fast, f), getattr(naive, f)) < 1e-9, f


def test_reprojection_keeps_the_scale_under_noise(toy64):
    """Under pixel noise the algebraic rows pull the body towards the camera; the reprojection rows do not."""
    q = _sequence(toy64, 4, seed=8)
    g = torch.Generator().manual_seed(9)
    uv = q["uv"] + 0.5 * torch.randn(q["uv"].shape, generator=g, dtype=f64)
    depth = q["verts"][..., 2].mean(-1)
    kw = dict(lambda_pose=10.0, lambda_transl=100.0, w_beta=100.0, iters=4)
    alg = tp.solve(toy64, uv, q["K"], q["R0"], check_front=False, **kw)  # may collapse through the camera
    rep = tp.solve(toy64, uv, q["K"], q["R0"], objective="reprojection", **kw)
    ratio = lambda r: (r.verts[..., 2].mean(-1) / depth).mean().item()  # noqa: E731
    assert abs(ratio(rep) - 1) < 0.02 and ratio(alg) < 0.5, (ratio(rep), ratio(alg))  # measured 1.002 and 0.31
