"""The differentiable fast path (pliks_ref.fast.implicit): fused solve, torch refinement, implicit gradients."""
import math

import pytest
import torch

from pliks_ref.fast import implicit
from pliks_ref.fast import solver as st
from pliks_ref.pliks import solve
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes

from test_structured import _toy

HAS_NUMBA = st._kernels() is not None
f64 = torch.float64
pytestmark = pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed")


def _case(model, B, ids, seed=0, zero_w=True):
    s = make_scenes(model, B, seed=seed)
    g = torch.Generator().manual_seed(seed + 3)
    R = random_rotations((B, 24), 10 * math.pi / 180, generator=g, dtype=f64) @ s.R_world
    w = 0.5 + 0.5 * torch.rand(B, len(ids), generator=g, dtype=f64)
    if zero_w:
        w[:, ::7] = 0.0  # some vertices unseen
    return s, s.uv[:, ids].clone(), R, w


def _kw(s, ids, betas):
    return dict(vertex_ids=ids, betas_init=betas, preset="dlt", iters=2, w_beta=torch.tensor([0.3, 0.1], dtype=f64),
                beta_prior=betas * 0.5, w_pose=0.05, w_joint=0.2, check_front=False)


def _leaves(s, uv, R, w):
    return [t.clone().requires_grad_(True) for t in (uv, w, R, s.betas * 0.7, s.K_crop)]


def _loss(out):
    return out.verts[:, :7].square().sum() + out.betas.sum() + out.joints.sum() + out.residuals.sum()


def test_implicit_path_taken_and_equal_to_autograd(monkeypatch):
    """Same values as the no-grad fused path, same gradients (uv, w, R_init, betas_init and K, through the
    regularisers' priors too) as autograd through the pure-torch moments."""
    model = _toy(verts_per_joint=8)
    ids = torch.arange(0, model.num_verts, 2)
    s, uv, R, w = _case(model, 2, ids)
    calls = []
    spy = lambda *a, _f=st._solve_ne_implicit, **k: calls.append(1) or _f(*a, **k)  # noqa: E731
    monkeypatch.setattr(st, "_solve_ne_implicit", spy)
    monkeypatch.setattr(st, "_moments_torch", lambda *a, _f=st._moments_torch: calls.append(0) or _f(*a))
    grads, outs = [], []
    for fused_grad in (True, False):
        monkeypatch.setattr(implicit, "FUSED_GRAD", fused_grad)
        calls.clear()
        uv_, w_, R_, b_, K_ = _leaves(s, uv, R, w)
        out = solve(model, uv_, K_, R_, w=w_, **_kw(s, ids, b_))
        assert calls == ([1, 1] if fused_grad else [0, 0])  # two passes, each on its path
        grads.append(torch.autograd.grad(_loss(out), (uv_, w_, R_, b_, K_)))
        outs.append(out)
    with torch.no_grad():
        ref = solve(model, uv, s.K_crop, R, w=w, **_kw(s, ids, s.betas * 0.7))
    for name in ("pose", "betas", "transl", "verts", "residuals"):
        for out in outs:
            torch.testing.assert_close(getattr(out, name).detach(), getattr(ref, name), atol=1e-9, rtol=1e-9)
    for a, b, name in zip(*grads, ("uv", "w", "R_init", "betas_init", "K")):
        assert a.abs().max() > 0, name
        torch.testing.assert_close(a, b, atol=1e-8 * b.abs().max(), rtol=1e-6, msg=name)


def test_implicit_gradcheck():
    """float64 gradcheck of the fused solve with implicit gradients (numerical derivatives of the fused forward)."""
    model = _toy(verts_per_joint=6)
    ids = torch.arange(0, model.num_verts, 2)
    s, uv, R, w = _case(model, 1, ids, seed=4, zero_w=False)
    uv_, w_, _, b_, _ = _leaves(s, uv, R, w)

    def f(uv, w, b):
        out = solve(model, uv, s.K_crop, R, w=w, vertex_ids=ids, betas_init=b, preset="dlt", w_beta=0.1,
                    beta_prior=b * 0.5, w_joint=0.2, check_front=False)
        return out.verts[:, :5], out.betas, out.residuals

    # eps 1e-4: the solve's output carries ~1e-10 of rounding noise, which central differences at gradcheck's default
    # 1e-6 amplify to ~1e-4 (the autograd path shows the same); the truncation error at 1e-4 is ~1e-6
    assert torch.autograd.gradcheck(f, (uv_, w_, b_), eps=1e-4, atol=1e-4, rtol=1e-3, fast_mode=True)


def test_reprojection_objective_keeps_autograd(monkeypatch):
    """The robust preset's chord step is not a normal-equations refinement: with gradients it stays pure torch."""
    model = _toy(verts_per_joint=6)
    ids = torch.arange(model.num_verts)
    s, uv, R, w = _case(model, 1, ids)
    calls = []
    monkeypatch.setattr(st, "_solve_ne_implicit", lambda *a, **k: calls.append(1))
    solve(model, uv.requires_grad_(True), s.K_crop, R, w=w)
    assert not calls


def test_skin_equals_torch_and_gradcheck():
    """The numba skinning (posing.Skin) against the torch sparse product, values and gradients; float64 gradcheck."""
    from pliks_ref.fast.posing import _pose

    model = _toy(verts_per_joint=6)
    s = make_scenes(model, 3, seed=5)
    g = torch.Generator().manual_seed(6)
    R = (random_rotations((3, 24), 0.3, generator=g, dtype=f64) @ s.R_world).requires_grad_(True)
    b = s.betas.clone().requires_grad_(True)
    t0 = torch.randn(3, 3, generator=g, dtype=f64, requires_grad=True)
    outs = [_pose(model, R, b, t0, f64, fused=fz) for fz in (True, False)]
    for a, c in zip(*outs):
        torch.testing.assert_close(a, c, atol=1e-12, rtol=0)
    grads = [torch.autograd.grad(o[0].square().sum() + o[1].sum(), (R, b, t0)) for o in outs]
    for a, c in zip(*grads):
        torch.testing.assert_close(a, c, atol=1e-10, rtol=1e-10)
    assert torch.autograd.gradcheck(lambda R_, b_: _pose(model, R_, b_, t0, f64, fused=True)[0][:, ::7],
                                    (R, b), fast_mode=True)
