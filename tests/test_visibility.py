"""The point z-buffer of `pliks_ref.learn.visibility` against the rasteriser's triangle z-buffer, on posed bodies,
and the hidden-vertex heatmap term it feeds (`loss_weights["hidden"]`)."""
import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref.learn.visibility import vertex_visibility, vertex_visibility_naive
from pliks_ref.metrics import segment_means
from pliks_ref.synth import make_scenes


@pytest.fixture(scope="module")
def scenes():
    model = BodyModel.load(num_betas=11, kid=True)
    s = make_scenes(model, 12, seed=3, preset="wide", crop_size=128, bbox_scale=1.0)
    return model, s


def test_point_zbuffer_agrees_with_the_rasteriser(scenes):
    model, s = scenes
    ref = vertex_visibility_naive(s.verts, model.faces, s.K_crop, 128)
    fast = vertex_visibility(s.verts, s.K_crop, 128)
    assert 0.3 < ref.float().mean() < 0.8  # a body shows roughly its front half
    assert (fast == ref).float().mean() > 0.8
    sf, _ = segment_means(fast.float()[..., None], model.segments)  # [B, 24, 1]
    sr, _ = segment_means(ref.float()[..., None], model.segments)
    assert torch.corrcoef(torch.stack([sf.flatten(), sr.flatten()]))[0, 1] > 0.85
    assert ((sf < 0.2) == (sr < 0.2)).float().mean() > 0.9  # mostly hidden segments: the loss's target


def test_a_point_behind_another_is_hidden_and_outside_points_are_not_visible():
    K = torch.tensor([[[100.0, 0, 32], [0, 100, 32], [0, 0, 1]]])
    verts = torch.tensor([[[0.0, 0, 2.0], [0.0, 0, 2.5], [0.3, 0.3, 2.0], [5.0, 0, 2.0], [0.0, 0, -1.0]]])
    vis = vertex_visibility(verts, K, 64)
    assert vis.tolist() == [[True, False, True, False, False]]  # near, behind it, alone, outside, behind the camera
    assert vertex_visibility(verts, K, 64, tol=1.0)[0, 1]  # within the tolerance it counts as the same surface


def test_visibility_rejects_bad_input():
    K = torch.eye(3)[None]
    with pytest.raises(ValueError, match=r"verts must be \[B, N, 3\]"):
        vertex_visibility(torch.zeros(1, 5, 2), K, 64)
    with pytest.raises(ValueError, match=r"K must be \[B, 3, 3\] = \[2, 3, 3\]"):
        vertex_visibility(torch.zeros(2, 5, 3), K, 64)
    with pytest.raises(ValueError, match="size must be a positive int"):
        vertex_visibility(torch.zeros(1, 5, 3), K, 0)
    with pytest.raises(ValueError, match="cell must be > 0"):
        vertex_visibility(torch.zeros(1, 5, 3), K, 64, cell=0)


def test_weighted_heatmap_loss_is_the_mean_over_the_weighted_vertices():
    from pliks_ref.learn.losses import heatmap_loss

    torch.manual_seed(0)
    logits, coord = torch.randn(2, 6, 16), torch.rand(2, 6) * 1.8 - 0.9
    assert heatmap_loss(logits, coord, weight=torch.ones(2, 6)) == pytest.approx(float(heatmap_loss(logits, coord)))
    mask = torch.zeros(2, 6)
    mask[0, 1] = mask[1, 4] = 1.0
    per = [float(heatmap_loss(logits[b:b + 1, i:i + 1], coord[b:b + 1, i:i + 1])) for b, i in ((0, 1), (1, 4))]
    assert float(heatmap_loss(logits, coord, weight=mask)) == pytest.approx(sum(per) / 2, rel=1e-6)
    assert float(heatmap_loss(logits, coord, weight=torch.zeros(2, 6))) == 0.0
    with pytest.raises(ValueError, match="weight must be"):
        heatmap_loss(logits, coord, weight=-mask)


def test_hidden_weight_adds_the_hidden_vertex_heatmap_term(tiny_step):
    """``loss_weights["hidden"]`` adds ``λ · ½ (L_H^u + L_H^v)`` over the hidden vertices; absent, nothing changes."""
    from dataclasses import replace

    from pliks_ref.learn import train as train_mod
    from pliks_ref.learn.losses import heatmap_loss
    from pliks_ref.learn.pipeline import targets
    from pliks_ref.learn.train import CONFIGS

    model, net, batch = tiny_step
    K, base = batch["K"], CONFIGS["tiny"]
    with torch.no_grad():
        t0 = train_mod.step_losses(net, model, batch, base, "pre", 10.0, 0.0)
        t3 = train_mod.step_losses(net, model, batch, replace(base, loss_weights=dict(base.loss_weights, hidden=3.0)),
                                   "pre", 10.0, 0.0)
        out = net(batch["image"])
        gt = targets(model, batch["pose"], batch["betas"], batch["transl"], K, 64, net.vertex_ids)
        hid = (~vertex_visibility(gt["verts"], K, 64)[:, net.vertex_ids]).float()
        want = 0.5 * (heatmap_loss(out["logits_u"], gt["uvd"][..., 0], 1.0, hid)
                      + heatmap_loss(out["logits_v"], gt["uvd"][..., 1], 1.0, hid))
    assert "hidden" not in t0 and 0.2 < float(hid.mean()) < 0.9
    assert float(t3["hidden"]) == pytest.approx(float(want), rel=1e-5)
    assert float(t3["loss"]) == pytest.approx(float(t0["loss"]) + 3.0 * float(want), rel=1e-5)
