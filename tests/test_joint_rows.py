"""The joint-consistency rows of PLIKS (pliks_ref.system.joint_rows, ``solve(..., w_joint=...)``; not in the
paper): zero at any true skinned pose, consistent with exact pixels, the same in the dense and structured solvers,
differentiable, enforced when heavily weighted, and a bad weight named."""
import pytest
import torch

from pliks_ref.pliks import build_system, num_unknowns, solve as _solve
from pliks_ref.system import J, joint_rows, unpack

from test_pliks import _mm, _perturb, _subset, _toy, scene


def solve(*args, **kw):
    """The algebraic solver (``preset="dlt"``): these tests check the DLT rows of Eqs. 6-7 and their passes."""
    if "options" not in kw:
        kw.setdefault("preset", "dlt")
    return _solve(*args, **kw)


@pytest.fixture(scope="module")
def toy():
    return _toy()


def _x_true(s, nb):
    """The unknowns of the true body at zero correction: omega = 0, delta beta = 0, t = the skinning translations."""
    B = s["uv"].shape[0]
    t = s["out"].T[..., :3, 3].to(torch.float64)  # [B, 24, 3]
    return torch.cat([torch.zeros(B, 3 * J + nb, dtype=torch.float64), t.reshape(B, -1)], -1)  # [B, P]


@pytest.mark.parametrize("which", ["toy", "open"])
def test_joint_rows_vanish_at_a_skinned_pose(which, toy, open_model64):
    m = toy if which == "toy" else open_model64
    s = scene(m, 3, seed=4)
    nb = m.num_betas
    Ak, bk = joint_rows(m, s["R"], s["betas"], num_unknowns(nb))
    assert Ak.shape == (3, 3 * (J - 1), num_unknowns(nb)) and bk.shape == (3, 3 * (J - 1))
    res = (Ak @ _x_true(s, nb)[..., None])[..., 0] - bk  # [B, 69] metres
    assert res.abs().max() < 1e-10
    # and not at a body whose segments drifted apart: move one segment's translation by 5 cm
    x = _x_true(s, nb)
    x[:, 3 * J + nb + 3 * 18] += 0.05  # t of joint 18 (left elbow's segment)
    res = (Ak @ x[..., None])[..., 0] - bk
    assert (res.abs().amax(-1) > 0.049).all()


def test_exact_pixels_stay_exact(toy):
    """A consistent constraint changes nothing: exact pixels and rotations give the body for any weight."""
    s = scene(toy, 2, seed=2)
    for wj in (1.0, 1e6):
        r = solve(toy, s["uv"], s["K"], s["R"], w_joint=wj, betas_init=s["betas"])
        assert _mm(r.verts, s["out"].verts) < 1e-4
    R = _perturb(s["R"], 10)
    r = solve(toy, s["uv"], s["K"], R, w_joint=1e3, iters=5)
    assert _mm(r.verts, s["out"].verts) < 1e-3  # and the passes still converge to it


def test_dense_and_structured_agree(toy):
    s = scene(toy, 3, seed=5)
    ids = _subset(toy, 12)
    g = torch.Generator().manual_seed(3)
    uv = s["uv"][:, ids] + torch.randn(3, len(ids), 2, generator=g, dtype=torch.float64) * 2.0  # 2 px noise
    w = torch.rand(3, len(ids), generator=g, dtype=torch.float64) + 0.2
    R = _perturb(s["R"], 8)
    wj = torch.tensor([0.0, 3e3, 3e5], dtype=torch.float64)  # per-sample weights, one of them off
    kw = dict(w=w, vertex_ids=ids, w_beta=1e3, w_pose=1e3, w_joint=wj, iters=2)
    a = solve(toy, uv, s["K"], R, method="structured", **kw)
    b = solve(toy, uv, s["K"], R, method="cholesky", **kw)
    assert (a.verts - b.verts).abs().max() < 1e-8 and (a.pose - b.pose).abs().max() < 1e-9
    off = solve(toy, uv, s["K"], R, method="cholesky", **dict(kw, w_joint=0.0))
    assert (off.verts[0] - b.verts[0]).abs().max() < 1e-12  # weight 0: the paper's solver
    assert (off.verts[2] - b.verts[2]).abs().max() > 1e-3  # weight > 0: another solution


def test_heavy_weight_ties_the_translations(toy):
    """With a large w_joint the linear solution satisfies the rows; without, the free translations do not."""
    s = scene(toy, 2, seed=6)
    g = torch.Generator().manual_seed(0)
    uv = s["uv"] + torch.randn(s["uv"].shape, generator=g, dtype=torch.float64) * 3.0
    R = _perturb(s["R"], 5)
    nb = toy.num_betas
    Ak, bk = joint_rows(toy, R, torch.zeros(2, nb, dtype=torch.float64), num_unknowns(nb))
    gaps = {}
    for wj in (0.0, 1e9):
        A, b = build_system(toy, uv, s["K"], R, w_beta=1e3, w_joint=wj)
        x = torch.linalg.lstsq(A, b[..., None]).solution[..., 0]
        gaps[wj] = ((Ak @ x[..., None])[..., 0] - bk).abs().max().item()
        omega, _, _ = unpack(x, nb)
        assert torch.isfinite(omega).all()
    assert gaps[1e9] < 1e-3 and gaps[0.0] > 0.1, gaps  # < 1 mm tied, > 10 cm apart free (3 px noise)


def test_gradcheck_with_joint_rows(toy):
    s = scene(toy, 1, seed=3)
    ids = _subset(toy, 4)
    R = _perturb(s["R"], 5)
    uv = s["uv"][:, ids].clone().requires_grad_(True)
    w = (torch.rand(1, len(ids), generator=torch.Generator().manual_seed(0), dtype=torch.float64) + 0.5)
    w.requires_grad_(True)

    def f(uv, w):
        r = solve(toy, uv, s["K"], R, w=w, vertex_ids=ids, iters=2, w_beta=0.1, w_joint=1e3)
        return r.pose, r.betas, r.transl

    assert torch.autograd.gradcheck(f, (uv, w), fast_mode=True)


def test_bad_weight_is_named(toy):
    s = scene(toy, 2)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"w_joint must be a finite float >= 0"):
            solve(toy, s["uv"], s["K"], s["R"], w_joint=bad)
    with pytest.raises(ValueError, match=r"w_joint must be a finite float >= 0 or a \[B=2\] tensor"):
        solve(toy, s["uv"], s["K"], s["R"], w_joint=torch.ones(3, dtype=torch.float64))
