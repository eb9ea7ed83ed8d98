"""Tests for pliks_ref.are: weighted Kabsch, world <-> relative rotations, per-segment ARE."""
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pliks_ref import BodyModel
from pliks_ref.are import estimate_rotations, kabsch, kabsch_naive, relative_to_world, world_to_relative
from pliks_ref.rotations import axis_angle_to_matrix, random_rotations, rotation_angle
from pliks_ref.toy_model import toy_model_arrays

BATCH_SHAPES = [(), (5,), (3, 4)]
DTYPES = [torch.float32, torch.float64]


def _tol(dtype):
    return 1e-4 if dtype == torch.float32 else 1e-10


def _points(shape, n, dtype, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(*shape, n, 3, generator=g, dtype=torch.float64)
    R = random_rotations(shape, generator=g)
    t = torch.randn(*shape, 1, 3, generator=g, dtype=torch.float64) * 3
    Y = X @ R.transpose(-1, -2) + t + 0.05 * torch.randn(*shape, n, 3, generator=g, dtype=torch.float64)
    w = torch.rand(*shape, n, generator=g, dtype=torch.float64)
    return X.to(dtype), Y.to(dtype), w.to(dtype), R.to(dtype)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("weighted_centroid", [True, False])
def test_kabsch_matches_naive(shape, dtype, weighted_centroid):
    X, Y, w, _ = _points(shape, 12, dtype)
    R = kabsch(X, Y, w, weighted_centroid=weighted_centroid)
    assert R.shape == (*shape, 3, 3) and R.dtype == dtype
    torch.testing.assert_close(R, kabsch_naive(X, Y, w, weighted_centroid=weighted_centroid),
                               atol=10 * _tol(dtype), rtol=0)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_kabsch_matches_scipy(shape):
    X, Y, w, _ = _points(shape, 15, torch.float64, seed=1)
    R = kabsch(X, Y, w).reshape(-1, 3, 3)
    Xf, Yf, wf = X.reshape(-1, 15, 3), Y.reshape(-1, 15, 3), w.reshape(-1, 15)
    for k in range(Xf.shape[0]):
        xc = Xf[k] - (wf[k, :, None] * Xf[k]).sum(0) / wf[k].sum()
        yc = Yf[k] - (wf[k, :, None] * Yf[k]).sum(0) / wf[k].sum()
        ref, _ = Rotation.align_vectors(yc.numpy(), xc.numpy(), weights=wf[k].numpy())  # min sum w |y - R x|^2
        np.testing.assert_allclose(R[k].numpy(), ref.as_matrix(), atol=1e-10)


@pytest.mark.parametrize("dtype", DTYPES)
def test_kabsch_exact_and_reflection(dtype):
    g = torch.Generator().manual_seed(2)
    X = torch.randn(6, 20, 3, generator=g, dtype=dtype)
    R = random_rotations((6,), generator=g, dtype=dtype)
    torch.testing.assert_close(kabsch(X, X @ R.transpose(-1, -2) + 2.0), R, atol=_tol(dtype), rtol=0)
    # the best orthogonal map onto a mirrored set is a reflection: the det fix still returns a rotation
    Rm = kabsch(X, X * torch.tensor([1.0, 1.0, -1.0], dtype=dtype))
    torch.testing.assert_close(torch.det(Rm), torch.ones(6, dtype=dtype), atol=_tol(dtype), rtol=0)
    torch.testing.assert_close(Rm @ Rm.transpose(-1, -2), torch.eye(3, dtype=dtype).expand(6, 3, 3),
                               atol=_tol(dtype), rtol=0)


def test_kabsch_centroid_choice_and_empty_set():
    X, Y, _, _ = _points((4,), 10, torch.float64)
    torch.testing.assert_close(kabsch(X, Y, weighted_centroid=True), kabsch(X, Y, weighted_centroid=False))
    w = torch.ones(4, 10, dtype=torch.float64)
    w[2] = 0
    X.requires_grad_(True)
    R, valid = kabsch(X, Y, w, return_valid=True)
    assert valid.tolist() == [True, True, False, True]
    torch.testing.assert_close(R[2], torch.eye(3, dtype=torch.float64))
    R.sum().backward()
    assert torch.isfinite(X.grad).all() and X.grad[2].abs().max() == 0


def test_kabsch_gradcheck():
    X, Y, w, _ = _points((2,), 8, torch.float64, seed=4)
    for wc in (True, False):
        assert torch.autograd.gradcheck(lambda X, Y, w: kabsch(X, Y, w, weighted_centroid=wc),
                                        (X.requires_grad_(), Y.requires_grad_(), w.requires_grad_()))


def test_kabsch_bad_input():
    X = torch.zeros(4, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match="X and Y must both have shape"):
        kabsch(X, torch.zeros(5, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="w must have shape"):
        kabsch(X, X, torch.ones(3, dtype=torch.float64))


# ---------------------------------------------------------------- world <-> relative (Eq. 4)
@pytest.mark.parametrize("shape", BATCH_SHAPES)
def test_world_relative_round_trip(toy64, shape):
    g = torch.Generator().manual_seed(5)
    R_rel = random_rotations((*shape, 24), generator=g)
    R_w = relative_to_world(R_rel, toy64.parents)
    torch.testing.assert_close(world_to_relative(R_w, toy64.parents), R_rel, atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match="R_world must have shape"):
        world_to_relative(R_w[..., :23, :, :], toy64.parents)


def test_world_rotations_are_lbs_T(toy64):
    g = torch.Generator().manual_seed(6)
    pose = torch.randn(3, 24, 3, generator=g, dtype=torch.float64)
    out = toy64(pose=pose)
    torch.testing.assert_close(relative_to_world(axis_angle_to_matrix(pose), toy64.parents), out.T[..., :3, :3])


# ---------------------------------------------------------------- ARE
def _posed(model, B, seed=0, pose_std=0.3):
    g = torch.Generator().manual_seed(seed)
    betas = torch.randn(B, model.num_betas, generator=g, dtype=model.dtype)
    pose = torch.randn(B, 24, 3, generator=g, dtype=model.dtype) * pose_std
    transl = torch.randn(B, 3, generator=g, dtype=model.dtype)
    return betas, model(betas, pose, transl, pose_blendshapes=False)


@pytest.fixture(scope="module")
def rigid_toy():
    """Toy model with one-hot (rigid) skinning weights: ARE is exact on it."""
    d = toy_model_arrays()
    d["weights"] = np.eye(24)[d["weights"].argmax(1)]
    return BodyModel(d, dtype=torch.float64)


@pytest.mark.parametrize("weighted_centroid", [True, False])
def test_are_exact_on_rigid_segments(rigid_toy, weighted_centroid):
    betas, out = _posed(rigid_toy, 4)
    w = torch.rand(4, rigid_toy.num_verts, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    R = estimate_rotations(rigid_toy, out.verts, betas, w=w, weighted_centroid=weighted_centroid)
    torch.testing.assert_close(R, out.T[..., :3, :3], atol=1e-10, rtol=0)


def _are_naive(model, verts, betas, w, weighted_centroid, blend_power):
    """Segment loop: kabsch_naive on each segment's vertices."""
    x = model.v_template + torch.einsum("bl,nkl->bnk", betas, model.shapedirs)
    a = model.weights.max(1).values ** blend_power * w
    out = torch.zeros(verts.shape[0], 24, 3, 3, dtype=verts.dtype)
    for k in range(24):
        i = model.segments == k
        out[:, k] = kabsch_naive(x[:, i], verts[:, i], a[:, i], weighted_centroid=weighted_centroid)
    return out


@pytest.mark.parametrize("weighted_centroid", [True, False])
@pytest.mark.parametrize("blend_power", [1.0, 2.0])
def test_are_matches_naive(toy64, weighted_centroid, blend_power):
    betas, out = _posed(toy64, 3, seed=1)
    w = torch.rand(3, toy64.num_verts, generator=torch.Generator().manual_seed(1), dtype=torch.float64) + 0.1
    R = estimate_rotations(toy64, out.verts, betas, w=w, weighted_centroid=weighted_centroid, blend_power=blend_power)
    torch.testing.assert_close(R, _are_naive(toy64, out.verts, betas, w, weighted_centroid, blend_power),
                               atol=1e-10, rtol=0)


def test_are_vertex_subset(toy64):
    betas, out = _posed(toy64, 2, seed=2)
    ids = torch.arange(0, toy64.num_verts, 3)
    R_sub = estimate_rotations(toy64, out.verts[:, ids], betas, vertex_ids=ids)
    w = torch.zeros(2, toy64.num_verts, dtype=torch.float64)
    w[:, ids] = 1
    torch.testing.assert_close(R_sub, estimate_rotations(toy64, out.verts, betas, w=w), atol=1e-12, rtol=0)
    assert rotation_angle(R_sub, out.T[..., :3, :3]).max() < 0.2


def test_are_occluded_segment_falls_back_to_parent(toy64):
    betas, out = _posed(toy64, 2, seed=3)
    w = torch.ones(2, toy64.num_verts, dtype=torch.float64)
    w[:, toy64.segments == 18] = 0  # left elbow (parent 16) occluded
    w[:, toy64.segments == 20] = 0  # and its child, left wrist: falls back to 16 too
    w[1, toy64.segments == 0] = 0  # root occluded in item 1: identity
    verts = out.verts.clone().requires_grad_(True)
    R, valid = estimate_rotations(toy64, verts, betas, w=w, return_valid=True)
    assert not valid[:, 18].any() and not valid[:, 20].any() and valid[0, 0] and not valid[1, 0]
    torch.testing.assert_close(R[:, 18], R[:, 16])
    torch.testing.assert_close(R[:, 20], R[:, 16])
    torch.testing.assert_close(R[1, 0], torch.eye(3, dtype=torch.float64))
    R.sum().backward()
    assert torch.isfinite(R).all() and torch.isfinite(verts.grad).all()


def test_are_gradcheck(toy64):
    betas, out = _posed(toy64, 1, seed=4)
    ids = torch.arange(0, toy64.num_verts, 8)
    X = out.verts[:, ids].clone().requires_grad_(True)
    b = betas.clone().requires_grad_(True)
    w = torch.rand(1, len(ids), generator=torch.Generator().manual_seed(2), dtype=torch.float64).add(0.5).requires_grad_()
    assert torch.autograd.gradcheck(lambda X, b, w: estimate_rotations(toy64, X, b, w=w, vertex_ids=ids),
                                    (X, b, w), fast_mode=True)


def test_are_bad_input(toy64):
    betas, out = _posed(toy64, 2)
    N = toy64.num_verts
    with pytest.raises(ValueError, match="verts must have shape"):
        estimate_rotations(toy64, out.verts[:, :10], betas)
    with pytest.raises(ValueError, match="betas must have shape"):
        estimate_rotations(toy64, out.verts, betas[:, :3])
    with pytest.raises(ValueError, match="w must have shape"):
        estimate_rotations(toy64, out.verts, betas, w=torch.ones(2, N - 1, dtype=torch.float64))
    with pytest.raises(ValueError, match="w must be finite and >= 0"):
        estimate_rotations(toy64, out.verts, betas, w=-torch.ones(2, N, dtype=torch.float64))
    bad = out.verts.clone()
    bad[0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="verts contains NaN"):
        estimate_rotations(toy64, bad, betas)
    with pytest.raises(ValueError, match="vertex_ids must be in"):
        estimate_rotations(toy64, out.verts[:, :4], betas, vertex_ids=torch.tensor([0, 1, 2, N]))


def test_are_choices_measurement(open_model64):
    """The defaults (weighted centroid, squared blend weight) beat the alternatives on exact posed vertices."""
    betas, out = _posed(open_model64, 16, seed=0)
    err = {}
    for wc in (True, False):
        for p in (1.0, 2.0):
            R = estimate_rotations(open_model64, out.verts, betas, weighted_centroid=wc, blend_power=p)
            err[wc, p] = (rotation_angle(R, out.T[..., :3, :3]).mean() * 180 / torch.pi).item()
    assert err[True, 2.0] == min(err.values()), err
    assert err[True, 2.0] < 3.5, err


def test_kabsch_all_zero_weights_identity_in_both_twins():
    g = torch.Generator().manual_seed(5)
    X, Y = torch.randn(2, 5, 3, generator=g, dtype=torch.float64), torch.randn(2, 5, 3, generator=g, dtype=torch.float64)
    w = torch.zeros(2, 5, dtype=torch.float64)
    w[1] = 1.0
    fast, slow = kabsch(X, Y, w), kabsch_naive(X, Y, w)
    torch.testing.assert_close(fast, slow)
    torch.testing.assert_close(fast[0], torch.eye(3, dtype=torch.float64))


def test_kabsch_backward_exact_and_safe_on_degenerate_sets():
    """The polar backward equals the SVD's on generic sets and stays finite where the SVD's is not."""
    from pliks_ref.are import _PolarRotation

    g = torch.Generator().manual_seed(0)
    C = torch.randn(6, 3, 3, dtype=torch.float64, generator=g)
    C[0] = torch.diag(torch.tensor([2.0, 1.0, -0.5], dtype=torch.float64))  # a reflection: the det fix is active
    assert torch.autograd.gradcheck(_PolarRotation.apply, (C.clone().requires_grad_(),))

    def svd_rotation(C):  # the forward with torch's generic SVD backward
        U, _, Vh = torch.linalg.svd(C)
        d = torch.det(U @ Vh)
        D = torch.cat([torch.ones_like(d)[..., None].expand(d.shape + (2,)), d[..., None]], -1)
        return U @ (D[..., :, None] * Vh)

    G = torch.randn(6, 3, 3, dtype=torch.float64, generator=g)
    Cg = C.clone().requires_grad_()
    g1, = torch.autograd.grad((_PolarRotation.apply(Cg) * G).sum(), Cg)
    g2, = torch.autograd.grad((svd_rotation(Cg) * G).sum(), Cg)
    torch.testing.assert_close(g1, g2, rtol=1e-9, atol=1e-9)
    Y = torch.randn(1, 12, 3, dtype=torch.float64, generator=g)
    line = torch.linspace(0, 0.3, 12, dtype=torch.float64)[None, :, None] * torch.tensor([1.0, 2.0, 3.0],
                                                                                          dtype=torch.float64)
    for X in (torch.full((1, 12, 3), 0.3, dtype=torch.float64), line):  # coincident, collinear (repeated s = 0)
        X = X.clone().requires_grad_()
        grad, = torch.autograd.grad((kabsch(X, Y) * G[0]).sum(), X)
        assert torch.isfinite(grad).all()
        Xs = X.detach().clone().requires_grad_()
        gs, = torch.autograd.grad((svd_rotation(_cov(Xs, Y)) * G[0]).sum(), Xs)
        assert not torch.isfinite(gs).all() or gs.abs().max() > 1e3 * grad.abs().max()  # what the SVD gave


def _cov(X, Y):
    xc, yc = X - X.mean(-2, keepdim=True), Y - Y.mean(-2, keepdim=True)
    return torch.einsum("...na,...nb->...ab", yc, xc)
