"""Shift test-time augmentation (pliks_ref.learn.shift_test): the translation of a crop, the mapping of its
outputs back (exact for a translation-equivariant predictor), the average over the five offsets, bad input."""
import pytest
import torch

from pliks_ref.learn.pipeline import to_normalised, to_pixels, weak_perspective_project
from pliks_ref.learn.shift_test import cross_offsets, shift_image, shift_test, unshift_outputs


def bright_spot_net(image):
    """A translation-equivariant 'network': one vertex at the brightest pixel, the camera's t at it too."""
    B, _, S, _ = image.shape
    idx = image.sum(1).flatten(1).argmax(1)  # [B]
    px = torch.stack([idx % S, idx // S], -1).to(torch.float64)  # [B, 2] (u_px, v_px)
    uv = to_normalised(px, S)  # [B, 2]
    d = image.mean((1, 2, 3)).to(torch.float64)  # [B] translation-invariant away from the border
    uvd = torch.cat([uv, d[:, None]], -1)[:, None].repeat(1, 3, 1)  # [B, 3, 3]
    cam = torch.cat([torch.full((B, 1), 1.3, dtype=torch.float64), uv], -1)  # [B, 3]
    return {"uvd": uvd, "w": torch.full((B, 3), 0.7, dtype=torch.float64), "betas": torch.zeros(B, 2), "cam": cam}


@pytest.mark.parametrize("dx,dy", [(0, 0), (3, 0), (-2, 5), (4, -4)])
def test_shift_image_moves_content_by_whole_pixels(dx, dy):
    img = torch.zeros(2, 3, 32, 32)
    img[0, :, 10, 12] = 1.0  # (v, u) = (10, 12)
    img[1, 1, 20, 7] = 2.0
    out = shift_image(img, dx, dy)
    assert out.shape == img.shape
    assert out[0, 0, 10 + dy, 12 + dx] == 1.0 and out[1, 1, 20 + dy, 7 + dx] == 2.0
    assert torch.equal(out[:, :, 8:24, 8:24], img[:, :, 8 - dy:24 - dy, 8 - dx:24 - dx])  # the interior is a copy
    ramp = torch.arange(32.0).expand(1, 1, 32, 32)  # u_px in every row
    edge = shift_image(ramp, dx, 0)
    if dx > 0:  # the uncovered columns repeat the edge column (u_px = 0), no zeros injected
        assert (edge[..., :dx + 1] == 0).all() and edge[..., -1].eq(31 - dx).all()
    elif dx < 0:
        assert (edge[..., dx - 1:] == 31).all() and edge[..., 0].eq(-dx).all()
    assert torch.equal(shift_image(img, 0, 0), img)


def test_unshift_is_exact_for_an_equivariant_predictor():
    torch.manual_seed(0)
    img = torch.rand(4, 3, 48, 48) * 0.1
    for b, (v, u) in enumerate([(20, 20), (25, 30), (14, 22), (30, 17)]):
        img[b, :, v, u] = 1.0
    base = bright_spot_net(img)
    for dx, dy in [(4, 0), (-4, 0), (0, 4), (0, -4), (3, -2)]:
        back = unshift_outputs(bright_spot_net(shift_image(img, dx, dy)), dx, dy, 48)
        assert torch.allclose(back["uvd"][..., :2], base["uvd"][..., :2], atol=1e-12)
        assert torch.allclose(back["cam"], base["cam"], atol=1e-12)
        assert torch.equal(back["w"], base["w"]) and torch.equal(back["betas"], base["betas"])
    avg = shift_test(bright_spot_net, img, 4)
    assert torch.allclose(avg["uvd"][..., :2], base["uvd"][..., :2], atol=1e-12)
    assert torch.allclose(avg["cam"], base["cam"], atol=1e-12)


def test_camera_translation_maps_like_a_point():
    """A point projected with the unshifted camera lands where the shifted camera put it, minus the offset."""
    X = torch.tensor([[[0.0, 0.0, 3.0], [0.2, -0.1, 3.1]]], dtype=torch.float64)  # [1, 2, 3], root first
    cam_shifted = torch.tensor([[1.4, 0.05, -0.1]], dtype=torch.float64)
    dummy = {"uvd": torch.zeros(1, 1, 3, dtype=torch.float64), "w": torch.ones(1, 1), "betas": torch.zeros(1, 2),
             "cam": cam_shifted}
    back = unshift_outputs(dummy, 5, -3, 64)
    px_shifted = to_pixels(weak_perspective_project(X, cam_shifted), 64)  # [1, 2, 2]
    px_back = to_pixels(weak_perspective_project(X, back["cam"]), 64)
    assert torch.allclose(px_shifted - px_back, torch.tensor([5.0, -3.0], dtype=torch.float64).expand(1, 2, 2))


def test_shift_test_averages_the_five_passes():
    calls = []

    def fwd(im):
        calls.append(im)
        return bright_spot_net(im)

    img = torch.rand(2, 3, 32, 32)
    out = shift_test(fwd, img, 2)
    assert len(calls) == 5 and set(out) == {"uvd", "w", "betas", "cam"}
    manual = [unshift_outputs(bright_spot_net(shift_image(img, dx, dy)), dx, dy, 32)["uvd"]
              for dx, dy in cross_offsets(2)]
    assert torch.allclose(out["uvd"], torch.stack(manual).mean(0))
    assert cross_offsets(2) == ((0, 0), (2, 0), (-2, 0), (0, 2), (0, -2))


def test_bad_input_is_named():
    img = torch.rand(1, 3, 16, 16)
    with pytest.raises(ValueError, match="shift must be a whole number of pixels >= 1"):
        cross_offsets(0)
    with pytest.raises(ValueError, match="shift must be a whole number"):
        cross_offsets(1.5)
    with pytest.raises(ValueError, match=r"dx, dy must be whole pixels with \|dx\|, \|dy\| < S = 16"):
        shift_image(img, 16, 0)
    with pytest.raises(ValueError, match=r"image must be \[B, C, S, S\]"):
        shift_image(img[:, :, :8], 1, 0)
    with pytest.raises(ValueError, match=r"image must be \[B, 3, S, S\]"):
        shift_test(bright_spot_net, img[0], 2)
