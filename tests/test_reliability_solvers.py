"""Solver edge cases of multi-view and temporal PLIKS: autograd on every input, float32, input checks, messages."""
import math

import numpy as np
import pytest
import torch

from pliks_ref import multiview as mv
from pliks_ref import pliks
from pliks_ref import temporal as tp
from pliks_ref.experiments.multiview import ring_rig
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes

f64 = torch.float64


def _mv_scene(model, B, C, seed=0):
    s = make_scenes(model, B, seed=seed)
    g = torch.Generator().manual_seed(seed + 3)
    K, R, t = ring_rig(s.joints[:, 0], C, torch.rand(B, generator=g, dtype=f64) * 3 + 3,
                       torch.rand(B, generator=g, dtype=f64) * 6.3)
    uv, _ = mv.project_views(s.verts, K, R, t)
    uv = uv + 0.5 * torch.randn(uv.shape, generator=g, dtype=f64)  # inexact: the prior's gradient is not zero
    R0 = random_rotations((B, 24), math.radians(8.0), generator=g) @ s.R_world
    return s, K, R, t, uv, R0


# ---------------------------------------------------------------- multi-view, default (fused) path: gradients
@pytest.mark.parametrize("arg", ["beta_prior", "w_beta", "w_pose"])
def test_multiview_default_path_keeps_option_gradients(toy64, arg):
    s, K, R, t, uv, R0 = _mv_scene(toy64, 1, 2, seed=1)
    ids = torch.arange(0, toy64.num_verts, 6)
    base = dict(beta_prior=s.betas * 0.5, w_beta=torch.tensor([0.3], dtype=f64), w_pose=torch.tensor([0.2], dtype=f64))
    x = base[arg].clone().requires_grad_(True)

    def f(v):
        out = mv.solve(toy64, uv[:, :, ids], K, R, t, R0, vertex_ids=ids, iters=1, **dict(base, **{arg: v}))
        return out.betas[:, :3], out.transl

    assert f(x)[0].requires_grad
    assert torch.autograd.gradcheck(f, (x,), eps=1e-6, atol=1e-6, rtol=1e-4)


# ---------------------------------------------------------------- temporal
def _seq(model, T, seed=0, angle=8.0, ids=None):
    """T frames of one body drifting in pose and translation, one camera, exact pixels (of ``ids``)."""
    s = make_scenes(model, 1, seed=seed)
    g = torch.Generator().manual_seed(seed + 11)
    sf = torch.linspace(0, 1, T, dtype=f64)[:, None, None]
    pose = s.pose + sf * 0.15 * (torch.rand(1, 24, 3, generator=g, dtype=f64) - 0.5)
    out = model(s.betas.expand(T, -1), pose, s.transl + sf[:, 0] * 0.05, pose_blendshapes=False)
    K = s.K_crop[0]
    v = out.verts if ids is None else out.verts[:, ids]
    p = v @ K.T
    R0 = random_rotations((T, 24), math.radians(angle), generator=g) @ out.T[..., :3, :3]
    return p[..., :2] / p[..., 2:], K, R0, out.verts


@pytest.mark.parametrize("which", ["toy", "open"])
def test_temporal_float32_matches_float64(toy64, open_model64, which):
    model = toy64 if which == "toy" else open_model64
    ids = None if which == "toy" else torch.arange(0, model.num_verts, 40)
    uv, K, R0, verts = _seq(model, 3, seed=2, ids=ids)
    kw = dict(vertex_ids=ids, w_beta=10.0 if which == "toy" else 1e-6, lambda_pose=0.1, iters=3)
    ref = tp.solve(model, uv, K, R0, **kw)
    out = tp.solve(model, uv, K, R0, solve_dtype=torch.float32, **kw)
    out32 = tp.solve(model, uv.float(), K.float(), R0.float(), solve_dtype=torch.float32, **kw)
    assert (out.verts - ref.verts).abs().max() < 1e-9
    assert out32.verts.dtype == torch.float32 and (out32.verts.double() - ref.verts).abs().max() < 1e-4  # metres


@pytest.mark.parametrize("name", ["w_beta", "w_pose", "lambda_pose", "lambda_transl"])
def test_temporal_zero_dim_tensor_weights_keep_their_gradient(toy64, name):
    ids = torch.arange(0, toy64.num_verts, 6)
    uv, K, R0, _ = _seq(toy64, 2, seed=3, ids=ids)
    uv = uv + 0.5 * torch.randn(uv.shape, generator=torch.Generator().manual_seed(0), dtype=f64)
    base = dict(w_beta=0.5, w_pose=0.2, lambda_pose=1.0, lambda_transl=1.0)
    x = torch.tensor(base[name], dtype=f64, requires_grad=True)

    def f(v):
        out = tp.solve(toy64, uv, K, R0, vertex_ids=ids, iters=1, **dict(base, **{name: v}))
        return out.beta[:3], out.transl

    assert f(x)[0].requires_grad
    # eps 1e-4: the fit's rounding noise (~1e-11) swamps central differences for smaller steps
    assert torch.autograd.gradcheck(f, (x,), eps=1e-4, atol=1e-5, rtol=1e-3)


def test_temporal_tiny_confidences_are_named_badly_scaled(toy64):
    uv, K, R0, _ = _seq(toy64, 2, seed=4)
    with pytest.raises(ValueError, match="badly scaled"):
        tp.solve(toy64, uv, K, R0, w=torch.full(uv.shape[:2], 1e-200, dtype=f64), w_beta=0.1)


# ---------------------------------------------------------------- multi-view: rig shapes, chunks, messages
def test_multiview_rig_without_batch_dim_is_refused_when_b_equals_c(toy64):
    s, K, R, t, uv, R0 = _mv_scene(toy64, 2, 2, seed=2)
    with pytest.raises(ValueError, match=r"K of shape \[2, 3, 3\] is ambiguous.*\[B, C, 3, 3\]"):
        mv.solve(toy64, uv, K[:, 0], R, t, R0)  # one camera per body, not a rig
    with pytest.raises(ValueError, match=r"t_cam of shape \[2, 3\] is ambiguous"):
        mv.solve(toy64, uv, K, R, t[0], R0)
    ref = mv.solve(toy64, uv[:1], K[0], R[0], t[0], R0[:1], iters=1)  # B != C: [C, 3, 3] is one rig, as before
    out = mv.solve(toy64, uv[:1], K[:1], R[:1], t[:1], R0[:1], iters=1)
    assert torch.equal(ref.verts, out.verts)


@pytest.mark.parametrize("fused", [None, False])
def test_multiview_chunks_equal_one_solve(toy64, monkeypatch, fused):
    from pliks_ref.fast import views
    s, K, R, t, uv, R0 = _mv_scene(toy64, 5, 2, seed=3)
    ids = torch.arange(0, toy64.num_verts, 3)
    kw = dict(vertex_ids=ids, iters=2, fused=fused, w_beta=torch.linspace(0.1, 0.5, 5, dtype=f64),
              beta_prior=s.betas * 0.5, betas_init=s.betas * 0.7)
    ref = mv.solve(toy64, uv[:, :, ids], K, R, t, R0, **kw)
    monkeypatch.setattr(views, "VIEWS_CHUNK", 4)  # 2 bodies per chunk: chunks of 2, 2, 1
    out = mv.solve(toy64, uv[:, :, ids], K, R, t, R0, **kw)
    for f in ("pose", "R_world", "betas", "transl", "verts", "t", "residuals"):
        assert (getattr(out, f) - getattr(ref, f)).abs().max() < 1e-10, f
    w = torch.ones(uv.shape[:3], dtype=f64)
    w[3] = 1e-200  # body 3 (the second chunk): w^2 underflows
    with pytest.raises(ValueError, match=r"batch elements \[3\].*batch element 3 are badly scaled"):
        mv.solve(toy64, uv, K, R, t, R0, w=w, **dict(kw, vertex_ids=None))


def test_multiview_huge_confidences_are_named_badly_scaled(toy64):
    s, K, R, t, uv, R0 = _mv_scene(toy64, 1, 2, seed=4)
    with pytest.raises(ValueError, match="badly scaled"):
        mv.solve(toy64, uv, K, R, t, R0, w=torch.full(uv.shape[:3], 1e150, dtype=f64))


def test_boolean_vertex_ids_are_refused_by_name(toy64):
    s, K, R, t, uv, R0 = _mv_scene(toy64, 1, 2, seed=4)
    mask = torch.zeros(toy64.num_verts, dtype=torch.bool)
    mask[::2] = True
    with pytest.raises(ValueError, match="vertex_ids must hold vertex indices, got a boolean mask"):
        mv.solve(toy64, uv[:, :, mask], K, R, t, R0, vertex_ids=mask)
    with pytest.raises(ValueError, match="boolean mask"):
        pliks.solve(toy64, s.uv[:, mask], s.K_crop, R0, vertex_ids=mask)


# ---------------------------------------------------------------- unvalidated inputs
def test_are_init_weights_are_checked():
    from pliks_ref.rotations import random_rotations as rr
    g = torch.Generator().manual_seed(0)
    Rv, Rc = rr((2, 3, 24), 1.0, generator=g), rr((2, 3), 1.0, generator=g)
    ok = torch.ones(2, 3)
    assert mv.are_init(Rv, Rc, ok, "mean").shape == (2, 24, 3, 3)
    for wts, match in [(torch.zeros(2, 3), r"all zero over the views for batch elements \[0, 1\]"),
                       (ok - 2, "finite and >= 0"), (ok[:, 0], r"weights must have shape \[B, C\]"),
                       (torch.ones(2, 3, 5), r"\[2, 3, 24\]")]:
        for combine in ("best", "mean"):
            with pytest.raises(ValueError, match=match):
                mv.are_init(Rv, Rc, wts, combine)


@pytest.mark.parametrize("value, match", [
    ("shape", r"'mirror_index' must be \[72\]"), ("range", "mirror_index"), ("cycle", "involution"),
    ("float", "integer"), ("names", r"'joint_names' must be \[24\] strings")])
def test_model_mirror_index_and_joint_names_are_checked(value, match):
    from pliks_ref import BodyModel
    from pliks_ref.smpl_io import ModelFileError
    from pliks_ref.toy_model import toy_model_arrays
    d = toy_model_arrays(verts_per_joint=3)
    N = d["v_template"].shape[0]
    m = np.arange(N)
    m[:2] = [1, 0]
    BodyModel(dict(d, mirror_index=m, joint_names=[f"j{k}" for k in range(24)]))  # valid
    bad = {"shape": dict(mirror_index=m[:-1]), "range": dict(mirror_index=np.where(m == 5, N, m)),
           "cycle": dict(mirror_index=np.r_[[1, 2, 0], np.arange(3, N)]), "float": dict(mirror_index=m.astype(float)),
           "names": dict(joint_names=["a", "b", "c"])}[value]
    with pytest.raises(ModelFileError, match=match):
        BodyModel(dict(d, **bad))


def test_subset_mirror_refuses_a_non_involution():
    from pliks_ref.learn.flip_test import subset_mirror
    assert torch.equal(subset_mirror(torch.arange(4), torch.tensor([1, 0, 3, 2])), torch.tensor([1, 0, 3, 2]))
    for m in (torch.tensor([1, 2, 0, 3]), torch.tensor([1, 0, 4, 2])):
        with pytest.raises(ValueError, match="mirror_index must be an involution"):
            subset_mirror(torch.arange(3), m)


@pytest.mark.parametrize("iters", [1, 2])
def test_temporal_gradcheck_on_a_minimal_problem(iters):
    """72 vertices (3 per segment, 144 image rows per frame for its 144 unknowns): gradcheck at a tight step, and the
    structured solve equals the dense stacked one (both need the refinement residual formed per vertex)."""
    from pliks_ref import BodyModel
    from pliks_ref.toy_model import toy_model_arrays
    m = BodyModel(toy_model_arrays(verts_per_joint=3), dtype=f64)
    uv, K, R0, _ = _seq(m, 2, seed=3)
    uv = uv + 0.3 * torch.randn(uv.shape, generator=torch.Generator().manual_seed(0), dtype=f64)
    kw = dict(iters=iters, w_beta=0.1, lambda_pose=0.5, lambda_transl=0.5)
    with torch.no_grad():
        a, b = tp.solve(m, uv, K, R0, **kw), tp.solve_naive(m, uv, K, R0, **kw)
    assert (a.verts - b.verts).abs().max() < 1e-11
    sel = torch.zeros_like(uv, dtype=torch.bool)
    sel[:, ::9] = True  # a few pixels as gradcheck's inputs (the rest fixed)
    x = uv[sel].clone().requires_grad_(True)

    def f(v):
        return tp.solve(m, uv.masked_scatter(sel, v), K, R0, **kw).transl

    assert torch.autograd.gradcheck(f, (x,), eps=1e-6, atol=1e-7, rtol=1e-5)
