import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from pliks_ref.metrics import auc, mpjpe, mrpe, pa_mpjpe, pck, procrustes_align, procrustes_align_naive, pve


def _pts(B=4, J=14, seed=0):
    return torch.randn(B, J, 3, generator=torch.Generator().manual_seed(seed), dtype=torch.float64) * 0.3


def test_mpjpe_hand_computed():
    gt = torch.zeros(1, 2, 3, dtype=torch.float64)
    pred = gt.clone()
    pred[0, 1] = torch.tensor([0.003, 0.004, 0.0])  # 5 mm on one of two joints
    assert mpjpe(pred, gt, root=None).item() == pytest.approx(2.5)
    assert mpjpe(pred, gt, root=0).item() == pytest.approx(2.5)
    shifted = gt + torch.tensor([0.1, 0.0, 0.0], dtype=torch.float64)
    assert mpjpe(shifted, gt, root=0).item() == pytest.approx(0.0)
    assert mpjpe(shifted, gt, root=None).item() == pytest.approx(100.0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_pa_mpjpe_removes_similarity(dtype):
    gt = _pts().to(dtype)
    R = torch.as_tensor(Rotation.random(4, random_state=1).as_matrix(), dtype=dtype)
    pred = 1.7 * gt @ R.transpose(1, 2) + torch.tensor([0.2, -1.0, 3.0], dtype=dtype)
    assert pa_mpjpe(pred, gt).max().item() < (1e-3 if dtype == torch.float32 else 1e-9)
    assert mpjpe(pred, gt).min().item() > 10


def test_procrustes_matches_naive_twin_and_fixes_reflection():
    gt, pred = _pts(seed=2), _pts(seed=3)
    torch.testing.assert_close(procrustes_align(pred, gt), procrustes_align_naive(pred, gt), atol=1e-12, rtol=0)
    mirrored = gt * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    aligned = procrustes_align(mirrored, gt)
    R_fit = torch.linalg.lstsq(mirrored[0] - mirrored[0].mean(0), aligned[0] - aligned[0].mean(0)).solution
    assert torch.linalg.det(R_fit).item() > 0, "the alignment must be a proper rotation, never a reflection"
    assert pa_mpjpe(mirrored, gt).min().item() > 1.0


def test_procrustes_is_optimal():
    """No small perturbation of the fitted similarity lowers the squared error."""
    gt, pred = _pts(B=1, seed=4), _pts(B=1, seed=5)
    best = ((procrustes_align(pred, gt) - gt) ** 2).sum().item()
    for s in range(20):
        g = torch.Generator().manual_seed(s)
        dR = torch.as_tensor(Rotation.from_rotvec(0.01 * torch.randn(3, generator=g).numpy()).as_matrix())
        al = procrustes_align(pred, gt)
        c = al.mean(1, keepdim=True)
        alt = (1 + 0.01 * torch.randn(1, generator=g).item()) * (al - c) @ dR.T + c
        assert ((alt - gt) ** 2).sum().item() >= best - 1e-12


def test_pve_root_alignment_and_errors():
    v = _pts(B=2, J=50)
    root = torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.1, 0.0]], dtype=torch.float64)
    assert pve(v + root[:, None], v, root, torch.zeros_like(root)).max().item() < 1e-9
    assert pve(v + root[:, None], v)[0].item() == pytest.approx(500.0)
    with pytest.raises(ValueError, match="both"):
        pve(v, v, root, None)
    with pytest.raises(ValueError, match=r"\[B, J, 3\]"):
        mpjpe(v, v[:, :3])


def test_mrpe_parts():
    out = mrpe(torch.tensor([[0.03, -0.04, 1.0]]), torch.tensor([[0.0, 0.0, 1.12]]))
    assert out["mrpe"].item() == pytest.approx(math.sqrt(30 ** 2 + 40 ** 2 + 120 ** 2), rel=1e-5)
    assert (out["x"].item(), out["y"].item()) == (pytest.approx(30, rel=1e-5), pytest.approx(40, rel=1e-5))
    assert out["z"].item() == pytest.approx(120, rel=1e-4)


def test_pck_and_auc_hand_computed():
    gt = torch.zeros(1, 4, 3, dtype=torch.float64)
    pred = gt.clone()
    pred[0, 1, 0], pred[0, 2, 0], pred[0, 3, 0] = 0.05, 0.1, 0.2  # 50, 100, 200 mm; joint 0 is the root
    assert pck(pred, gt, 150.0).item() == pytest.approx(0.75)
    assert pck(pred, gt, 75.0).item() == pytest.approx(0.5)
    # AUC over thresholds 0..150 step 5: root always in; 50 mm in from t=50 (21 of 31), 100 mm from t=100 (11 of 31)
    assert auc(pred, gt).item() == pytest.approx((31 + 21 + 11 + 0) / (4 * 31))


def test_pixel_error_quantiles():
    from pliks_ref.metrics import pixel_error

    gt = torch.zeros(2, 5, 2, dtype=torch.float64)
    pred = gt.clone()
    pred[0, :, 0] = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0])  # distances 1..5 px
    assert pixel_error(pred, gt).tolist() == [3.0, 0.0]
    assert pixel_error(pred, gt, q=1.0)[0].item() == pytest.approx(5.0)
    with pytest.raises(ValueError, match="uv and uv_gt"):
        pixel_error(pred[..., :1], gt)
    with pytest.raises(ValueError, match="q must be"):
        pixel_error(pred, gt, q=1.5)


def test_mirror_confusion_detects_swapped_limbs():
    from pliks_ref.metrics import DISTAL_SEGMENTS, mirror_confusion
    from pliks_ref.skeleton import MIRROR_JOINTS

    g = torch.Generator().manual_seed(0)
    seg = torch.arange(24).repeat_interleave(3)  # 3 vertices per segment, [72]
    centre = torch.rand(24, 2, generator=g, dtype=torch.float64) * 100  # well separated segment centroids
    gt = centre[seg][None] + torch.randn(1, 72, 2, generator=g, dtype=torch.float64) * 0.1  # [1, 72, 2]
    assert not mirror_confusion(gt, gt, seg).any()
    swapped = gt[:, [int(i) for i in torch.cat([torch.nonzero(seg == MIRROR_JOINTS[int(s)])[:, 0] for s in seg[::3]])]]
    conf = mirror_confusion(swapped, gt, seg)  # every segment placed at its mirror's ground truth
    assert conf.shape == (1, len(DISTAL_SEGMENTS)) and bool(conf.all())
    with pytest.raises(ValueError, match="every distal segment"):
        mirror_confusion(gt[:, :30], gt[:, :30], seg[:30])
    with pytest.raises(ValueError, match="segments must have shape"):
        mirror_confusion(gt, gt, seg[:5])


def test_metric_input_errors_and_degenerate_predictions():
    """Int inputs raise, half precision works, an all-zero prediction is finite, auc step > 0."""
    gt = _pts()
    with pytest.raises(TypeError, match="pred must be a floating-point tensor"):
        mpjpe(gt.long(), gt)
    assert torch.allclose(mpjpe(gt.half(), gt.half()), torch.zeros(4), atol=1e-3)
    assert pa_mpjpe(gt.half(), gt.half()).dtype == torch.float32
    zero = torch.zeros_like(gt)
    e = pa_mpjpe(zero, gt)
    assert torch.isfinite(e).all()
    torch.testing.assert_close(e, (gt - gt.mean(1, keepdim=True)).norm(dim=-1).mean(-1) * 1000)  # aligned to the centroid
    with pytest.raises(ValueError, match="step_mm"):
        auc(gt, gt, step_mm=0)


def test_segment_means_match_a_loop_over_segments():
    """pliks_ref.metrics.segment_means: the mean of each segment's vertices (0 and count 0 for an empty segment),
    for any trailing width, against an explicit loop; a misshapen input is refused."""
    from pliks_ref.metrics import segment_means

    g = torch.Generator().manual_seed(3)
    segments = torch.randint(0, 23, (50,), generator=g)  # segment 23 left empty
    for D, dtype in ((1, torch.float64), (2, torch.float32), (3, torch.float64)):
        x = torch.randn(4, 50, D, generator=g, dtype=dtype)
        mean, count = segment_means(x, segments)
        assert mean.shape == (4, 24, D) and mean.dtype == dtype
        for k in range(24):
            sel = segments == k
            assert int(count[k]) == int(sel.sum())
            want = x[:, sel].mean(1) if sel.any() else torch.zeros(4, D, dtype=dtype)
            torch.testing.assert_close(mean[:, k], want)
    with pytest.raises(ValueError, match=r"x must have shape \[B, n, D\]"):
        segment_means(torch.zeros(4, 50), segments)
    with pytest.raises(ValueError, match="segments"):
        segment_means(torch.zeros(4, 49, 2), segments)
