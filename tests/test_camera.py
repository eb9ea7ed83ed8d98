"""Tests for pliks_ref.camera: projection, crop intrinsics (incl. rotated crops), back-projection, defaults."""
import math

import numpy as np
import pytest
import torch

from pliks_ref.camera import (backproject, check_intrinsics, crop_intrinsics, crop_matrix, default_intrinsics,
                              intrinsics, intrinsics_from_fov, project, split_inplane_rotation)

BATCH_SHAPES = [(), (4,), (2, 3)]
DTYPES = [torch.float32, torch.float64]


def _tol(dtype):
    return 1e-3 if dtype == torch.float32 else 1e-9


def _data(shape, dtype, n=7, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(*shape, n, 3, generator=g, dtype=torch.float64) + torch.tensor([0.0, 0.0, 5.0], dtype=torch.float64)
    f = 800 + 400 * torch.rand(shape, generator=g, dtype=torch.float64)
    K = intrinsics(f, f * 1.1, 640 + 10 * torch.randn(shape, generator=g, dtype=torch.float64), 360.0, skew=2.0)
    return X.to(dtype), K.to(dtype)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_project_matches_numpy(shape, dtype):
    X, K = _data(shape, dtype)
    uv = project(X, K)
    assert uv.shape == (*shape, 7, 2) and uv.dtype == dtype
    Xn, Kn = X.double().numpy().reshape(-1, 7, 3), K.double().numpy().reshape(-1, 3, 3)
    ref = np.stack([(k @ x.T).T for x, k in zip(Xn, Kn)])
    ref = (ref[..., :2] / ref[..., 2:]).reshape(*shape, 7, 2)
    np.testing.assert_allclose(uv.double().numpy(), ref, rtol=10 * _tol(dtype), atol=0)


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("dtype", DTYPES)
def test_backproject_inverts_project(shape, dtype):
    X, K = _data(shape, dtype, seed=1)
    c_d = torch.full(shape, 4.0, dtype=dtype)
    uvd = torch.cat([project(X, K), X[..., 2:] - c_d[..., None, None]], -1)  # Eq. 2: root-relative depth
    torch.testing.assert_close(backproject(uvd, K, c_d), X, atol=_tol(dtype), rtol=_tol(dtype))
    torch.testing.assert_close(backproject(uvd, K, 4.0), X, atol=_tol(dtype), rtol=_tol(dtype))


@pytest.mark.parametrize("shape", BATCH_SHAPES)
@pytest.mark.parametrize("rotation", [0.0, 0.4, -2.0])
def test_crop_intrinsics_equals_cropping_the_pixels(shape, rotation):
    X, K = _data(shape, torch.float64, seed=2)
    g = torch.Generator().manual_seed(3)
    center = torch.tensor([600.0, 350.0], dtype=torch.float64) + 50 * torch.randn(*shape, 2, generator=g, dtype=torch.float64)
    size = 300 + 100 * torch.rand(shape, generator=g, dtype=torch.float64)
    Kc = crop_intrinsics(K, center, size, 224, rotation)
    H = crop_matrix(center, size, 224, rotation)
    uv = project(X, K)
    uvh = torch.cat([uv, torch.ones_like(uv[..., :1])], -1) @ H.transpose(-1, -2)
    torch.testing.assert_close(project(X, Kc), uvh[..., :2], atol=1e-9, rtol=0)
    torch.testing.assert_close(Kc[..., 2, :], torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64).expand(*shape, 3))
    # the bbox centre lands on the crop centre
    c1 = torch.cat([center, torch.ones_like(center[..., :1])], -1)
    torch.testing.assert_close((H @ c1[..., None])[..., :2, 0], torch.full((*shape, 2), 112.0, dtype=torch.float64))
    # rotated crop == upper-triangular K' after rolling the camera about z
    Ku, Rz = split_inplane_rotation(Kc)
    assert (Ku[..., 1, 0] == 0).all() and (Ku[..., 1, 1] > 0).all()
    torch.testing.assert_close(project(X @ Rz.transpose(-1, -2), Ku), project(X, Kc), atol=1e-9, rtol=0)
    if rotation == 0.0:
        torch.testing.assert_close(Rz, torch.eye(3, dtype=torch.float64).expand_as(Rz))
        s = 224 / size
        torch.testing.assert_close(Kc[..., 0, 0], K[..., 0, 0] * s)
        torch.testing.assert_close(Kc[..., 1, 1], K[..., 1, 1] * s)
        torch.testing.assert_close(Kc[..., 0, 1], K[..., 0, 1] * s)  # skew kept
        torch.testing.assert_close(Kc[..., 0, 2], (K[..., 0, 2] - center[..., 0]) * s + 112)


def test_crop_matrix_matches_opencv():
    cv2 = pytest.importorskip("cv2")
    center, size, out, rot = (612.5, 301.0), 350.0, 256, 0.3
    M = cv2.getRotationMatrix2D(center, math.degrees(rot), out / size)
    M[:, 2] += np.array([out / 2, out / 2]) - np.array(center)
    H = crop_matrix(torch.tensor(center, dtype=torch.float64), size, out, rot)
    np.testing.assert_allclose(H[:2].numpy(), M, atol=1e-10)
    # non-square crop to a non-square output
    H2 = crop_matrix(torch.tensor(center, dtype=torch.float64), torch.tensor([200.0, 400.0], dtype=torch.float64),
                     (100, 300))
    np.testing.assert_allclose(H2[:2, :2].numpy(), np.diag([0.5, 0.75]))


def test_default_intrinsics_and_fov():
    K = intrinsics_from_fov(1280, 720, math.radians(90))
    torch.testing.assert_close(K[0, 0], torch.tensor(640.0, dtype=torch.float64))
    # a point on the edge of a 60 degree vertical FOV projects to the image's top row
    K = intrinsics_from_fov(1280, 720, math.radians(60), axis="vertical")
    X = torch.tensor([[[0.0, -math.tan(math.radians(30)), 1.0]]], dtype=torch.float64)
    torch.testing.assert_close(project(X, K[None])[0, 0, 1], torch.tensor(0.0, dtype=torch.float64), atol=1e-9, rtol=0)
    Kd = intrinsics_from_fov(1280, 720, math.radians(50), axis="diagonal")
    assert abs(Kd[0, 0].item() - math.hypot(1280, 720) / 2 / math.tan(math.radians(25))) < 1e-9
    K = default_intrinsics(1280, 720)
    assert abs(K[0, 0].item() - math.hypot(1280, 720)) < 1e-9 and K[0, 2] == 640 and K[1, 2] == 360
    assert default_intrinsics(1280, 720, focal=1000)[1, 1] == 1000


def test_gradcheck_camera():
    X, K = _data((2,), torch.float64, n=4)
    X.requires_grad_(True)
    top = K[..., :2, :].clone().requires_grad_(True)  # perturbing the last row would (rightly) be rejected
    last = K[..., 2:, :]

    def full(top):
        return torch.cat([top, last], -2)

    assert torch.autograd.gradcheck(lambda X, t: project(X, full(t)), (X, top))
    uvd = torch.cat([project(X, K), X[..., 2:] - 4], -1).detach().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda u, t: backproject(u, full(t), 4.0), (uvd, top))
    c = torch.tensor([[600.0, 300.0], [500.0, 400.0]], dtype=torch.float64, requires_grad=True)
    s = torch.tensor([300.0, 250.0], dtype=torch.float64, requires_grad=True)
    r = torch.tensor([0.2, -0.1], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t, c, s, r: crop_intrinsics(full(t), c, s, 224, r), (top, c, s, r))


def test_bad_inputs():
    X, K = _data((2,), torch.float64)
    bad = K.clone()
    bad[0, 2, 1] = 0.5
    with pytest.raises(ValueError, match=r"last row \[0, 0, 1\]"):
        project(X, bad)
    bad = K.clone()
    bad[1, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="K contains NaN"):
        project(X, bad)
    with pytest.raises(ValueError, match="K is singular"):
        check_intrinsics(torch.diag(torch.tensor([0.0, 1.0, 1.0], dtype=torch.float64)))
    with pytest.raises(ValueError, match=r"points must have shape \[\.\.\., 3\]"):
        project(X[..., :2], K)
    with pytest.raises(ValueError, match="K must have shape"):
        project(X, K[..., :2, :])
    with pytest.raises(TypeError, match="points must be a torch.Tensor"):
        project(X.numpy(), K)
    with pytest.raises(ValueError, match="uvd must have shape"):
        backproject(X[..., :2], K)
    with pytest.raises(ValueError, match="depth_offset contains NaN"):
        backproject(X, K, float("inf"))
    c = torch.tensor([600.0, 300.0], dtype=torch.float64)
    with pytest.raises(ValueError, match="bbox_size must be > 0"):
        crop_matrix(c, -3.0, 224)
    with pytest.raises(ValueError, match="bbox_size must be a float"):
        crop_matrix(c, torch.ones(3, dtype=torch.float64), 224)
    with pytest.raises(ValueError, match="out_size must be > 0"):
        crop_matrix(c, 100.0, 0)
    with pytest.raises(ValueError, match="rotation contains NaN"):
        crop_matrix(c, 100.0, 224, float("nan"))
    with pytest.raises(ValueError, match="fov must be in"):
        intrinsics_from_fov(100, 100, 4.0)
    with pytest.raises(ValueError, match="axis must be"):
        intrinsics_from_fov(100, 100, 1.0, axis="x")
    with pytest.raises(ValueError, match="fx, fy > 0"):
        intrinsics(-1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="width and height"):
        default_intrinsics(0, 10)
