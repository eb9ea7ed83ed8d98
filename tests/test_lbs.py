import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref.lbs import kinematic_levels, lbs, lbs_naive, rigid_transforms, rigid_transforms_naive
from pliks_ref.rotations import axis_angle_to_matrix
from pliks_ref.skeleton import PARENTS


def _inputs(B, dtype, seed=0, nb=10):
    g = torch.Generator().manual_seed(seed)
    pose = (0.5 * torch.randn(B, 24, 3, generator=g, dtype=torch.float64)).to(dtype)
    betas = torch.randn(B, nb, generator=g, dtype=torch.float64).to(dtype)
    transl = torch.randn(B, 3, generator=g, dtype=torch.float64).to(dtype)
    return betas, pose, transl


def _args(m):
    return m.v_template, m.shapedirs, m.posedirs, m.J_regressor, m.parents, m.weights


@pytest.mark.parametrize("B", [1, 3, 8])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_lbs_matches_naive(toy_arrays, B, dtype):
    m = BodyModel(toy_arrays, dtype=dtype)
    betas, pose, transl = _inputs(B, dtype)
    fast = lbs(betas, pose, *_args(m), transl)
    slow = lbs_naive(betas, pose, *_args(m), transl)
    tol = 1e-5 if dtype == torch.float32 else 1e-12
    for name in ("verts", "joints", "T", "v_shaped", "joints_rest"):
        torch.testing.assert_close(getattr(fast, name), getattr(slow, name), atol=tol, rtol=0, msg=name)
        assert getattr(fast, name).dtype == dtype


def test_rotmat_and_axis_angle_inputs_agree(toy64):
    betas, pose, transl = _inputs(4, torch.float64)
    a = toy64(betas, pose, transl)
    b = toy64(betas, axis_angle_to_matrix(pose), transl)
    torch.testing.assert_close(a.verts, b.verts, atol=1e-12, rtol=0)


def test_rest_pose_is_template(toy64):
    out = toy64()
    torch.testing.assert_close(out.verts[0], toy64.v_template, atol=1e-12, rtol=0)
    eye = torch.eye(4, dtype=torch.float64).expand(24, 4, 4)
    torch.testing.assert_close(out.T[0], eye, atol=1e-12, rtol=0)


def test_skinning_transforms_move_rigid_points(toy64):
    """T_k maps rest points rigidly attached to joint k to their posed positions; joints follow their parent."""
    betas, pose, transl = _inputs(2, torch.float64, seed=3)
    out = toy64(betas, pose, transl, pose_blendshapes=False)
    Tj = (out.T[..., :3, :3] @ out.joints_rest[..., None])[..., 0] + out.T[..., :3, 3]
    torch.testing.assert_close(Tj, out.joints, atol=1e-12, rtol=0)
    # child joint k is rigidly carried by its parent's transform
    for k in range(1, 24):
        p = PARENTS[k]
        carried = (out.T[:, p, :3, :3] @ out.joints_rest[:, k, :, None])[..., 0] + out.T[:, p, :3, 3]
        torch.testing.assert_close(carried, out.joints[:, k], atol=1e-12, rtol=0)


def test_world_rotation_is_product_along_chain(toy64):
    _, pose, _ = _inputs(2, torch.float64, seed=4)
    R = axis_angle_to_matrix(pose)
    out = toy64(pose=pose)
    for k in range(24):
        Rw, j = R[:, k], PARENTS[k]
        while j >= 0:
            Rw = R[:, j] @ Rw
            j = PARENTS[j]
        torch.testing.assert_close(out.T[:, k, :3, :3], Rw, atol=1e-12, rtol=0)


def test_pose_blendshapes_flag(toy64):
    betas, pose, transl = _inputs(2, torch.float64, seed=5)
    with_bp = toy64(betas, pose, transl).verts
    without = toy64(betas, pose, transl, pose_blendshapes=False).verts
    assert (with_bp - without).abs().max() > 1e-4  # toy model has non-zero correctives
    # at the rest pose the correctives vanish
    torch.testing.assert_close(toy64(betas).verts, toy64(betas, pose_blendshapes=False).verts, atol=1e-12, rtol=0)


def test_translation_added_last(toy64):
    betas, pose, transl = _inputs(3, torch.float64, seed=6)
    a, b = toy64(betas, pose, transl), toy64(betas, pose)
    torch.testing.assert_close(a.verts - b.verts, transl[:, None].expand_as(a.verts), atol=1e-12, rtol=0)
    torch.testing.assert_close(a.joints - b.joints, transl[:, None].expand_as(a.joints), atol=1e-12, rtol=0)


def test_rigid_transforms_naive_twin():
    g = torch.Generator().manual_seed(7)
    R = axis_angle_to_matrix(torch.randn(3, 24, 3, generator=g, dtype=torch.float64))
    J = torch.randn(3, 24, 3, generator=g, dtype=torch.float64)
    t = torch.randn(3, 3, generator=g, dtype=torch.float64)
    for a, b in zip(rigid_transforms(R, J, PARENTS, t), rigid_transforms_naive(R, J, PARENTS, t)):
        torch.testing.assert_close(a, b, atol=1e-12, rtol=0)


def test_kinematic_levels():
    levels = kinematic_levels(PARENTS)
    assert levels[0] == [0] and sorted(sum(levels, [])) == list(range(24))
    for d, level in enumerate(levels[1:], start=1):
        assert all(PARENTS[k] in levels[d - 1] for k in level)
    with pytest.raises(ValueError, match="before its child"):
        kinematic_levels([-1, 2, 0])


def test_gradcheck_forward(toy_arrays):
    m = BodyModel({**toy_arrays}, dtype=torch.float64)
    # keep the gradcheck small: 3 pose joints + betas + transl on one body
    betas, pose, transl = _inputs(1, torch.float64, seed=8)
    betas.requires_grad_(True), pose.requires_grad_(True), transl.requires_grad_(True)

    def f(b, p, t):
        out = m(b, p, t)
        return out.verts[:, ::37], out.joints

    assert torch.autograd.gradcheck(f, (betas, pose, transl), eps=1e-6, atol=1e-6)
