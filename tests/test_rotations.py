import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from pliks_ref.rotations import (axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_quaternion, random_rotations,
                                 rotation_angle, skew)

BATCH_SHAPES = [(), (10,), (7, 5)]
DTYPES = [torch.float32, torch.float64]


def _tol(dtype):
    return 1e-5 if dtype == torch.float32 else 1e-12


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_skew_is_cross_product(shape, dtype):
    g = torch.Generator().manual_seed(0)
    v, u = torch.randn(*shape, 3, generator=g, dtype=dtype), torch.randn(*shape, 3, generator=g, dtype=dtype)
    torch.testing.assert_close((skew(v) @ u[..., None])[..., 0], torch.linalg.cross(v, u), atol=_tol(dtype), rtol=0)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_rodrigues_matches_scipy(shape, dtype):
    g = torch.Generator().manual_seed(1)
    aa = torch.randn(*shape, 3, generator=g, dtype=dtype) * 1.5
    R = axis_angle_to_matrix(aa)
    ref = Rotation.from_rotvec(aa.reshape(-1, 3).double().numpy()).as_matrix().reshape(*shape, 3, 3)
    np.testing.assert_allclose(R.double().numpy(), ref, atol=10 * _tol(dtype))
    assert R.shape == (*shape, 3, 3) and R.dtype == dtype


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_round_trip_axis_angle(shape, dtype):
    g = torch.Generator().manual_seed(2)
    aa = torch.randn(*shape, 3, generator=g, dtype=torch.float64)
    aa = aa / aa.norm(dim=-1, keepdim=True) * torch.rand(*shape, 1, generator=g, dtype=torch.float64) * 3.1
    aa = aa.to(dtype)
    back = matrix_to_axis_angle(axis_angle_to_matrix(aa))
    torch.testing.assert_close(back, aa, atol=100 * _tol(dtype), rtol=0)


def test_round_trip_matrix_uniform_so3():
    R = random_rotations((1000,), generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(axis_angle_to_matrix(matrix_to_axis_angle(R)), R, atol=1e-12, rtol=0)
    ortho = R.transpose(-1, -2) @ R
    torch.testing.assert_close(ortho, torch.eye(3, dtype=R.dtype).expand_as(ortho), atol=1e-12, rtol=0)
    assert torch.allclose(torch.linalg.det(R), torch.ones(1000, dtype=R.dtype))


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-5, 1e-3, math.pi - 1e-7, math.pi - 1e-4, math.pi])
def test_stable_near_zero_and_pi(angle):
    axis = torch.tensor([0.3, -0.5, 0.8], dtype=torch.float64)
    axis = axis / axis.norm()
    aa = axis * angle
    R = axis_angle_to_matrix(aa)
    ref = Rotation.from_rotvec(aa.numpy()).as_matrix()
    np.testing.assert_allclose(R.numpy(), ref, atol=1e-14)
    back = matrix_to_axis_angle(R)
    assert torch.isfinite(back).all()
    # at exactly pi, +axis and -axis are the same rotation
    torch.testing.assert_close(axis_angle_to_matrix(back), R, atol=1e-12, rtol=0)
    assert abs(back.norm().item() - angle) < 1e-7


@pytest.mark.parametrize("angle", [0.0, 1e-8, 0.3, 3.0])
def test_gradients_finite_and_correct(angle):
    axis = torch.tensor([0.6, 0.0, 0.8], dtype=torch.float64)
    aa = (axis * angle).requires_grad_(True)
    assert torch.autograd.gradcheck(axis_angle_to_matrix, (aa,))
    if angle > 0:  # gradcheck perturbs R off SO(3); at R = I we only require finite gradients (below)
        R = axis_angle_to_matrix(aa.detach()).requires_grad_(True)
        assert torch.autograd.gradcheck(matrix_to_axis_angle, (R,))
    R0 = torch.eye(3, dtype=torch.float64, requires_grad=True)
    matrix_to_axis_angle(R0).sum().backward()
    assert torch.isfinite(R0.grad).all()


def test_quaternion_matches_scipy():
    R = random_rotations((200,), generator=torch.Generator().manual_seed(4))
    q = matrix_to_quaternion(R).numpy()
    ref = Rotation.from_matrix(R.numpy()).as_quat()[:, [3, 0, 1, 2]]
    ref = np.where(ref[:, :1] < 0, -ref, ref)
    np.testing.assert_allclose(q, ref, atol=1e-12)


def test_rotation_angle_and_fixed_angle_sampler():
    R = random_rotations((50,), max_angle=0.26, generator=torch.Generator().manual_seed(5))
    torch.testing.assert_close(rotation_angle(R), torch.full((50,), 0.26, dtype=R.dtype), atol=1e-12, rtol=0)


@pytest.mark.parametrize("fn", [skew, axis_angle_to_matrix])
def test_bad_shape_raises(fn):
    with pytest.raises(ValueError, match=r"\[\.\.\., 3\]"):
        fn(torch.zeros(4, 2))
    with pytest.raises(TypeError, match="floating"):
        fn(torch.zeros(4, 3, dtype=torch.long))
    with pytest.raises(ValueError, match=r"\[\.\.\., 3, 3\]"):
        matrix_to_axis_angle(torch.zeros(4, 3))


def test_perturb_rotations_turns_by_exactly_the_angle():
    import math

    from pliks_ref.rotations import perturb_rotations, random_rotations, rotation_angle

    R = random_rotations((3, 24), generator=torch.Generator().manual_seed(0))
    P = perturb_rotations(R, 12.5, seed=4)
    torch.testing.assert_close(rotation_angle(P, R), torch.full((3, 24), math.radians(12.5), dtype=R.dtype))
    torch.testing.assert_close(perturb_rotations(R, 12.5, seed=4), P)  # seeded
    assert not torch.allclose(perturb_rotations(R, 12.5, seed=5), P)
    torch.testing.assert_close(perturb_rotations(R, 0.0), R)
    with pytest.raises(ValueError, match="degrees"):
        perturb_rotations(R, -1.0)
