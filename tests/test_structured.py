"""Tests for pliks_ref.fast.solver: A^T A / A^T b without A equal the dense system's, same solutions, same gradients."""
import copy
import math

import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref.fast import solver as st
from pliks_ref.fast import split as sp
from pliks_ref.pliks import build_system, solve as _solve, solve_least_squares
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes
from pliks_ref.toy_model import toy_model_arrays

f64 = torch.float64
HAS_NUMBA = st._kernels() is not None
FUSED = [False, pytest.param(True, marks=pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed"))]
FUSED_ON = [False, True] if HAS_NUMBA else [False]


def _toy(kid=False, verts_per_joint=24):
    nb = 11 if kid else 10
    return BodyModel(toy_model_arrays(verts_per_joint=verts_per_joint, num_betas=nb - int(kid), kid=kid),
                     num_betas=nb, kid=kid, dtype=f64)


@pytest.fixture(scope="module")
def toy():
    return _toy()


def _rel(a, b):
    return ((a - b).norm() / b.norm()).item()


def _inputs(model, B, ids=None, seed=0, zero_w=True):
    """Scenes, perturbed rotations, a linearisation shape and confidences (some exactly zero)."""
    s = make_scenes(model, B, seed=seed)
    g = torch.Generator().manual_seed(seed + 7)
    R = random_rotations((B, 24), 10 * math.pi / 180, generator=g, dtype=f64) @ s.R_world
    n = model.num_verts if ids is None else len(ids)
    w = torch.rand(B, n, generator=g, dtype=f64)
    if zero_w:
        w[:, ::5] = 0.0
    uv = s.uv if ids is None else s.uv[:, ids]
    return s, uv, R, s.betas * 0.7, w


def _regs(s, depth_target="joint"):
    return dict(w_beta=0.3, beta_prior=s.betas * 0.5, w_pose=torch.tensor([0.2, 0.05]), depth_prior=s.transl[:, 2],
                w_depth=0.7, depth_target=depth_target)


def _dense(model, uv, K, R, betas, w, ids, linear_model="blended", **kw):
    A, b = build_system(model, uv, K, R, betas, w, ids, linear_model, **kw)
    return A.transpose(1, 2) @ A, (A.transpose(1, 2) @ b[..., None])[..., 0], A, b


@pytest.mark.parametrize("kid", [False, True])
@pytest.mark.parametrize("linear_model", ["blended", "segment"])
def test_normal_equations_match_dense_toy(kid, linear_model):
    """Toy model (11 betas with kid), vertex subset, zero confidences, every regulariser; both implementations."""
    model = _toy(kid)
    ids = torch.arange(0, model.num_verts, 2)
    s, uv, R, betas, w = _inputs(model, 2, ids)
    for depth_target in ("joint", "t"):
        kw = _regs(s, depth_target)
        Nd, rd, A, b = _dense(model, uv, s.K_crop, R, betas, w, ids, linear_model, **kw)
        xd = solve_least_squares(A, b)
        for fused in FUSED_ON:
            N, r = st.normal_equations(model, uv, s.K_crop, R, betas, w, ids, linear_model, fused=fused, **kw)
            assert N.shape == Nd.shape == (2, 144 + model.num_betas, 144 + model.num_betas)
            assert _rel(N, Nd) < 1e-12 and _rel(r, rd) < 1e-12
            x = st.solve_normal_equations(model, uv, s.K_crop, R, betas, w, ids, linear_model, fused=fused, **kw)
            assert _rel(x, xd) < 1e-10


@pytest.mark.parametrize("num_betas", [10, 11])
def test_normal_equations_match_dense_open_model(num_betas):
    """Open model: full mesh (N = 6,890, no regulariser) and a 900-vertex subset with all of them (kid: 11 betas)."""
    model = BodyModel.load(num_betas=num_betas, dtype=f64)
    sub = torch.randperm(model.num_verts, generator=torch.Generator().manual_seed(0))[:900].sort().values
    for ids, regs in ((None, False), (sub, True)) if num_betas == 10 else ((sub, True),):
        s, uv, R, betas, w = _inputs(model, 2, ids, seed=num_betas)
        kw = _regs(s) if regs else {}
        Nd, rd, A, b = _dense(model, uv, s.K_crop, R, betas, w, ids, **kw)
        xd = solve_least_squares(A, b)
        for fused in FUSED_ON:
            N, r = st.normal_equations(model, uv, s.K_crop, R, betas, w, ids, fused=fused, **kw)
            assert _rel(N, Nd) < 1e-12 and _rel(r, rd) < 1e-12
            x = st.solve_normal_equations(model, uv, s.K_crop, R, betas, w, ids, fused=fused, **kw)
            assert _rel(x, xd) < 1e-10


@pytest.mark.parametrize("linear_model", ["blended", "segment"])
def test_image_residual_matches_dense(toy, linear_model):
    """``image_residual`` (fused and torch) is the dense image rows' A^T (b - A x) at a random x."""
    ids = torch.arange(1, toy.num_verts, 2)
    s, uv, R, betas, w = _inputs(toy, 3, ids)
    _, _, A, b = _dense(toy, uv, s.K_crop, R, betas, w, ids, linear_model)
    x = 0.01 * torch.randn(3, A.shape[-1], generator=torch.Generator().manual_seed(3), dtype=f64)
    ref = (A.transpose(1, 2) @ (b - (A @ x[..., None])[..., 0])[..., None])[..., 0]
    for fused in FUSED_ON:
        r = st.image_residual(toy, uv, s.K_crop, R, x, betas, w, ids, linear_model, fused=fused)
        assert r.shape == ref.shape and _rel(r, ref) < 1e-10


def test_split_cat_joins_consecutive_views_without_a_copy():
    """The parts of a preallocated output come back as one view of it; other pieces are concatenated."""
    buf = torch.arange(24.0, dtype=f64).view(6, 4)
    joined = sp._joined([buf[:2], buf[2:5], buf[5:]])
    assert joined.data_ptr() == buf.data_ptr() and torch.equal(joined, buf)
    gap = sp._joined([buf[:2], buf[3:]])  # not consecutive: a copy
    assert gap.data_ptr() != buf.data_ptr() and torch.equal(gap, torch.cat([buf[:2], buf[3:]]))
    other = sp._joined([buf[:2], buf[2:].clone()])  # another tensor's rows: a copy
    assert torch.equal(other, buf) and other.data_ptr() != buf.data_ptr()


def test_fused_and_torch_moments_agree(toy, monkeypatch):
    if not HAS_NUMBA:
        pytest.skip("numba not installed")
    ids = torch.arange(3, toy.num_verts, 3)
    s, uv, R, betas, w = _inputs(toy, 3, ids)
    plan = st._plan(toy, ids, "blended", f64)
    for a, b in zip(st._moments(plan, uv, s.K_crop, R, betas, w, True),
                    st._moments(plan, uv, s.K_crop, R, betas, w, False)):
        assert _rel(a, b) < 1e-13
    x = torch.randn(3, 154, generator=torch.Generator().manual_seed(1), dtype=f64) * 0.1
    for a, b in zip(st._refine_moments(plan, uv, s.K_crop, R, betas, w, x, True),
                    st._refine_moments(plan, uv, s.K_crop, R, betas, w, x, False)):
        assert _rel(a, b) < 1e-13
    one = betas[:1].expand(3, -1)  # a shared shape: the kernels read one [1, 3, n] row for the whole batch
    assert st._xg(plan, one, shared=True).shape[0] == 1 and st._xg(plan, betas, shared=True).shape[0] == 3
    for a, b in zip(st._moments(plan, uv, s.K_crop, R, one, w, True),
                    st._moments(plan, uv, s.K_crop, R, one, w, False)):
        assert _rel(a, b) < 1e-13
    for a, b in zip(st._refine_moments(plan, uv, s.K_crop, R, one, w, x, True),
                    st._refine_moments(plan, uv, s.K_crop, R, one, w, x, False)):
        assert _rel(a, b) < 1e-13
    monkeypatch.setattr(st, "Y_REUSED", 0)  # u_beta summed in the kernel (a long sequence's batch), no Y
    for bt in (betas, one):  # per-body shapes, and one shape ([1, 3, n]) for the batch
        for a, b in zip(st._refine_moments(plan, uv, s.K_crop, R, bt, w, x, True),
                        st._refine_moments(plan, uv, s.K_crop, R, bt, w, x, False)):
            assert _rel(a, b) < 1e-13
    verts, joints, transl, rms, zmin = st.pose_report(toy, R, betas, s.t_joint[:, 0], ids, uv, w, s.K_crop)
    for a, b in zip((verts, joints, transl), st._pose(toy, R, betas, s.t_joint[:, 0], f64)):
        assert _rel(a, b) < 1e-13
    X = verts[:, ids]
    err2 = ((X[..., :2] @ s.K_crop[:, :2, :2].transpose(1, 2) + X[..., 2:] * s.K_crop[:, None, :2, 2]) / X[..., 2:]
            - uv).square().sum(-1)
    torch.testing.assert_close(rms, ((w * err2).sum(-1) / w.sum(-1)).sqrt(), rtol=1e-12, atol=0)
    torch.testing.assert_close(zmin, X[..., 2].amin(-1), rtol=0, atol=0)
    from pliks_ref.fast import skin_kernels
    kernel, rests = skin_kernels.pose_residual, []
    monkeypatch.setattr(skin_kernels, "pose_residual", lambda *a: (rests.append(a[13].shape[0]), kernel(*a)))
    for shared in (one, one.contiguous()):  # one rest mesh for the batch (a stride-0 or an equal-rows shape)
        verts1 = st.pose_report(toy, R, shared, s.t_joint[:, 0], ids, uv, w, s.K_crop)[0]
        assert _rel(verts1, st._pose(toy, R, shared, s.t_joint[:, 0], f64)[0]) < 1e-13
    assert rests == [1, 1]  # the kernel read the one [1, N, 3] rest mesh


@pytest.mark.parametrize("fused", FUSED)
def test_solve_structured_equals_dense(toy, fused, monkeypatch):
    """Every output of solve, two passes, regularisers, subset, w with zeros; also across batch chunks."""
    monkeypatch.setattr(st, "FUSED", fused)
    monkeypatch.setattr(st, "BATCH_CHUNK", 2)  # 3 bodies -> chunks of 2 and 1
    monkeypatch.setattr(st, "FUSED_CHUNK", 2)
    monkeypatch.setattr(st, "VB_BUDGET", 300)  # pure torch: one body per chunk
    ids = torch.arange(1, toy.num_verts, 2)
    s, uv, R, betas, w = _inputs(toy, 3, ids)
    kw = dict(w=w, betas_init=betas, vertex_ids=ids, iters=2, w_beta=0.3, beta_prior=s.betas * 0.5, w_pose=0.1,
              depth_prior=s.transl[:, 2], w_depth=0.7)
    ref = solve(toy, uv, s.K_crop, R, method="cholesky", **kw)
    out = solve(toy, uv, s.K_crop, R, **kw)  # structured is the default
    for name in ("pose", "R_world", "betas", "transl", "verts", "joints", "t", "residuals"):
        assert _rel(getattr(out, name), getattr(ref, name)) < 1e-10, name
    out32 = solve(toy, uv.float(), s.K_crop.float(), R.float(), **{**kw, "w": w.float(), "betas_init": betas.float()})
    assert out32.verts.dtype == torch.float32 and _rel(out32.verts.double(), ref.verts) < 1e-6


def test_open_model_solve_equals_dense():
    model = BodyModel.load(dtype=f64)
    s, uv, R, betas, w = _inputs(model, 2, None, zero_w=False)
    ref = solve(model, uv, s.K_crop, R, method="cholesky")
    out = solve(model, uv, s.K_crop, R)
    for name in ("pose", "betas", "transl", "verts", "residuals"):
        assert _rel(getattr(out, name), getattr(ref, name)) < 1e-10, name


def test_gradcheck_structured():
    """float64 gradcheck of the structured path (pure torch: autograd) on a small toy model and a subset."""
    model = _toy(verts_per_joint=8)
    ids = torch.arange(0, model.num_verts, 2)
    s, uv, R, betas, w = _inputs(model, 1, ids, zero_w=False)
    uv = uv.clone().requires_grad_(True)
    w = (0.5 + 0.5 * w).requires_grad_(True)

    def f(uv_, w_):
        out = solve(model, uv_, s.K_crop, R, w=w_, vertex_ids=ids, w_beta=0.1, iters=2)
        return out.verts[:, :5], out.betas, out.residuals

    assert torch.autograd.gradcheck(f, (uv, w), fast_mode=True)
    g = [torch.autograd.grad(sum(o.sum() for o in f(uv, w)), (uv, w))]
    dense = lambda uv_, w_: solve(model, uv_, s.K_crop, R, w=w_, vertex_ids=ids, w_beta=0.1, iters=2,  # noqa: E731
                                  method="cholesky")
    o = dense(uv, w)
    g.append(torch.autograd.grad(o.verts[:, :5].sum() + o.betas.sum() + o.residuals.sum(), (uv, w)))
    for a, b in zip(*g):
        assert _rel(a, b) < 1e-9


def test_fused_not_used_with_grad(toy, monkeypatch):
    """With gradients the fully fused path is off: autograd through the pure-torch moments, unless the differentiable
    fast path (fused solve, torch refinement; tests/test_implicit.py) is on."""
    from pliks_ref.fast import implicit

    calls = []
    monkeypatch.setattr(st, "_moments_torch", lambda *a, _f=st._moments_torch: calls.append(1) or _f(*a))
    monkeypatch.setattr(implicit, "FUSED_GRAD", False)
    s, uv, R, betas, w = _inputs(toy, 1)
    solve(toy, uv.requires_grad_(True), s.K_crop, R)
    assert calls  # autograd needs the pure-torch path
    calls.clear()
    with torch.no_grad():
        solve(toy, uv, s.K_crop, R)
    assert bool(calls) != (HAS_NUMBA and st.FUSED)  # PLIKS_FUSED=0 turns the fused path off


@pytest.mark.parametrize("fused", FUSED)
def test_rank_deficient_raises(toy, fused, monkeypatch):
    monkeypatch.setattr(st, "FUSED", fused)
    s, uv, R, betas, w = _inputs(toy, 2)
    w[1, toy.segments == 5] = 0.0  # joint 5 unseen: its omega and t have no equation
    w[1, toy.weights[:, 5] > 0] = 0.0
    with pytest.raises(ValueError, match=r"rank deficient for batch elements \[1\]"):
        solve(toy, uv, s.K_crop, R, w=w)


@pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("workers", [2, 3])
def test_split_batch_same_result_and_errors(toy, workers, monkeypatch):
    """The fused path's batch split over threads: same result as one batch (to rounding: GEMMs of another batch size
    may round differently); an error names the global batch index."""
    monkeypatch.setattr(sp, "split_workers", lambda: workers)
    monkeypatch.setattr(st, "FUSED", True)
    B = st.SPLIT_MIN + 3
    s, uv, R, betas, w = _inputs(toy, B)
    kw = dict(w=w, betas_init=betas, w_beta=torch.linspace(0.1, 1, B, dtype=f64), iters=2)
    calls = []
    monkeypatch.setattr(sp, "_solve_part", lambda *a, _f=sp._solve_part, **k: calls.append(1) or _f(*a, **k))
    with torch.no_grad():
        out = solve(toy, uv, s.K_crop, R, **kw)
        assert len(calls) == workers
        monkeypatch.setattr(st, "SPLIT_MIN", 10 ** 9)
        ref = solve(toy, uv, s.K_crop, R, **kw)
        for f in ("pose", "betas", "transl", "verts", "residuals"):
            assert _rel(getattr(out, f), getattr(ref, f)) < 1e-12, f
        monkeypatch.setattr(st, "SPLIT_MIN", 2)
        w[B - 2, toy.weights[:, 5] > 0] = 0.0  # joint 5 unseen in one body of the last part
        with pytest.raises(ValueError, match=rf"rank deficient for batch elements \[{B - 2}\]"):
            solve(toy, uv, s.K_crop, R, **kw)


def solve(*args, **kw):
    """The algebraic solver (``preset="dlt"``): these tests check the DLT rows of Eqs. 6-7 and their passes."""
    if "options" not in kw:
        kw.setdefault("preset", "dlt")
    return _solve(*args, **kw)


@pytest.mark.skipif(not HAS_NUMBA, reason="numba not installed")
@pytest.mark.parametrize("P", [1, 7, 154, 165])
def test_numba_cholesky_matches_torch(P):
    """The fused path's blocked Cholesky (any size, 4-padding), its solve and re-solve, and its info on failure."""
    kn = st._kernels()
    g = torch.Generator().manual_seed(P)
    B = 5
    A = torch.randn(B, 2 * P + 3, P, generator=g, dtype=f64) * torch.logspace(-2, 3, P, dtype=f64)  # badly scaled
    N, rhs = A.transpose(1, 2) @ A, torch.randn(B, P, generator=g, dtype=f64)
    Pp = kn.padded(P)
    L, d, x, info = (torch.empty(B, Pp, Pp, dtype=f64), torch.empty(B, P, dtype=f64), torch.empty(B, P, dtype=f64),
                     torch.empty(B, dtype=torch.int64))
    N0 = N.clone()
    kn.chol_solve(N.numpy(), rhs.numpy(), L.numpy(), d.numpy(), x.numpy(), info.numpy())
    assert torch.equal(N, N0) and (info == 0).all()
    dd = torch.diagonal(N, dim1=-2, dim2=-1).sqrt()
    Lt = torch.linalg.cholesky(N / (dd[:, :, None] * dd[:, None, :]))
    torch.testing.assert_close(L[:, :P, :P], Lt, rtol=0, atol=1e-12)
    assert torch.equal(L[:, P:, P:], torch.eye(Pp - P, dtype=f64).expand(B, -1, -1)) and not L[:, P:, :P].any()
    ref = torch.cholesky_solve(rhs[..., None], torch.linalg.cholesky(N))[..., 0]
    assert _rel(x, ref) < 1e-12
    x2 = x.clone()
    kn.chol_resolve(L.numpy(), d.numpy(), rhs.numpy(), x2.numpy())  # x + N^-1 rhs = 2 x
    assert _rel(x2, 2 * x) < 1e-14
    if P > 1:  # an indefinite matrix: info = 1 + the first failing pivot, the other bodies unaffected
        N[2, P - 1, P - 1] = -1.0
        kn.chol_solve(N.numpy(), rhs.numpy(), L.numpy(), d.numpy(), x.numpy(), info.numpy())
        assert info.tolist() == [0, 0, P, 0, 0]


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu(toy):
    s, uv, R, betas, w = _inputs(toy, 2)
    ref = solve(toy, uv, s.K_crop, R, w=w, w_beta=0.1)
    out = solve(copy.deepcopy(toy).cuda(), uv.cuda(), s.K_crop.cuda(), R.cuda(), w=w.cuda(), w_beta=0.1)
    assert _rel(out.verts.cpu(), ref.verts) < 1e-10


def test_input_finiteness_check_fast_path(toy):
    """solve's validation sums before the element-wise isfinite: NaN / inf still raise, huge finite inputs still pass."""
    from pliks_ref.checks import check_tensor as _check
    big = torch.full((2, 5, 2), 1e308, dtype=f64)  # finite entries whose sum overflows to inf
    _check("uv", big, (2, 5, 2), "B, n, 2")
    for bad in (float("nan"), float("inf"), -float("inf")):
        x = torch.zeros(2, 5, 2, dtype=f64)
        x[1, 3, 0] = bad
        with pytest.raises(ValueError, match="uv contains NaN or inf"):
            _check("uv", x, (2, 5, 2), "B, n, 2")
    s, uv, R, betas, w = _inputs(toy, 2)
    uv = uv.clone()
    uv[0, 7, 1] = float("nan")
    with pytest.raises(ValueError, match="uv contains NaN or inf"):
        solve(toy, uv, s.K_crop, R)


# ---------------------------------------------------------------- the rank-deficiency message names the cause
@pytest.mark.parametrize("method", ["structured", "cholesky"])
def test_rank_deficient_names_the_cause(toy, method):
    from pliks_ref.checks import RankDeficientError

    s, uv, R, betas, w = _inputs(toy, 2)
    w = w.clone()
    w[1, toy.weights[:, 5] > 0] = 0.0  # joint 5 unseen
    with pytest.raises(RankDeficientError, match=rf"\[1\]: joint\(s\) \[[^]]*'{toy.joint_names[5]}'[^]]*\] of batch "
                                                 r"element 1 have fewer than 3 vertices") as e:
        solve(toy, uv, s.K_crop, R, w=w, method=method)
    assert e.value.batch == [1] and isinstance(e.value, ValueError)
    # scaling: w^2 underflows in the normal equations (float64)
    w = torch.ones_like(w)
    w[0] *= 1e-170
    with pytest.raises(RankDeficientError, match=r"\[0\]: the confidences w of batch element 0 are badly scaled"):
        solve(toy, uv, s.K_crop, R, w=w, method=method)


def test_rank_cause_detects_a_rigid_shape_space():
    from pliks_ref.checks import rank_cause

    arrays = toy_model_arrays(num_betas=4)
    model = BodyModel(arrays, num_betas=4, dtype=f64)
    w = torch.ones(1, model.num_verts, dtype=f64)
    assert rank_cause(model, w, [0]) is None  # the toy's quadratic shape fields hold no rigid motion
    rigid = dict(arrays)
    sd = arrays["shapedirs"].copy()
    sd[:, :, 2] = 0.0
    sd[:, 0, 2] = 0.01  # beta_2 translates the whole body along x: absorbed by the joints' free translations
    rigid["shapedirs"] = sd
    m2 = BodyModel(rigid, num_betas=4, dtype=f64)
    msg = rank_cause(m2, w, [0])
    assert msg is not None and msg.startswith("the shape space holds a rigid motion")
    assert rank_cause(m2, w, [0], w_beta=1.0) is None  # a shape prior removes it


def test_fused_relative_pose_equals_torch():
    """The fused relative rotations and axis-angle vectors (``fast.posing.relative_pose``) are ``world_to_relative``
    and ``matrix_to_axis_angle``'s, near the identity and near pi as well (every pivot of Shepperd's method)."""
    if not HAS_NUMBA:
        pytest.skip("numba not installed")
    from pliks_ref.are import world_to_relative
    from pliks_ref.fast.posing import relative_pose
    from pliks_ref.rotations import axis_angle_to_matrix, matrix_to_axis_angle
    g = torch.Generator().manual_seed(5)
    model = BodyModel.load(dtype=f64)
    aa = torch.randn(6, 24, 3, generator=g, dtype=f64)
    aa = aa / aa.norm(dim=-1, keepdim=True) * torch.tensor([1e-9, 1e-5, 0.3, 2.0, math.pi - 1e-6, math.pi])[:, None, None]
    R = axis_angle_to_matrix(aa)
    R_rel, pose = relative_pose(model, R)
    ref = world_to_relative(R, model.parents)
    assert (R_rel - ref).abs().max() < 1e-15
    torch.testing.assert_close(pose, matrix_to_axis_angle(ref), rtol=0, atol=1e-12)
