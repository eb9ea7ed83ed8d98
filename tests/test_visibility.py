"""The point z-buffer of `pliks_ref.learn.visibility` against the rasteriser's triangle z-buffer, on posed bodies,
the hidden-vertex heatmap term it feeds (`loss_weights["hidden"]`), and the part map with its part-segmentation term
(`loss_weights["parts"]`)."""
import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref.learn.visibility import part_map, part_map_naive, vertex_visibility, vertex_visibility_naive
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


def test_part_map_matches_its_loop_version(scenes):
    model, s = scenes
    V, K = s.verts[:3].double(), s.K_crop[:3].double()
    fast = part_map(V, K, 128, model.segments)
    assert fast.shape == (3, 32, 32) and fast.dtype == torch.long
    assert torch.equal(fast, part_map_naive(V, K, 128, model.segments))
    assert torch.equal(part_map(V, K, 128, model.segments, cell=8), part_map_naive(V, K, 128, model.segments, cell=8))
    assert 0.1 < float((fast > 0).float().mean()) < 0.6 and int(fast.max()) <= 24


def test_part_map_agrees_with_the_rasterised_segments(scenes):
    """Rasterise each vertex's segment as its colour (no shading): on the cells both call body, the point map's label
    is the cell's majority segment most of the time and one of the segments it shows almost always."""
    import numpy as np

    from pliks_ref.learn.data.render import render_mesh

    model, s = scenes
    V, K = s.verts.double(), s.K_crop.double()
    pm = part_map(V, K, 128, model.segments).numpy()  # [B, 32, 32]
    seg = model.segments.numpy()
    colors = np.zeros((V.shape[1], 3))
    colors[:, 0] = (seg + 1) * 10 / 255.0  # segment s -> red channel 10 (s + 1), exact at pixels inside one segment
    same, shown, body, edge = [], [], 0, 0
    for b in range(V.shape[0]):
        img, mask, _ = render_mesh(V[b].numpy(), model.faces.numpy(), K[b].numpy(), (128, 128), colors)
        lab = np.where(mask, np.rint(img[..., 0] / 10.0).astype(int), 0)  # [128, 128] pixel segment + 1
        cells = lab.reshape(32, 4, 32, 4).transpose(0, 2, 1, 3).reshape(32, 32, 16)  # [32, 32, 16] pixels per cell
        for r in range(32):
            for c in range(32):
                px = cells[r, c][cells[r, c] > 0]
                if px.size == 0 or pm[b, r, c] == 0:
                    edge += (px.size > 0) != (pm[b, r, c] > 0)
                    continue
                body += 1
                same.append(np.bincount(px, minlength=25).argmax() == pm[b, r, c])
                shown.append(pm[b, r, c] in set(px.tolist()))
    assert np.mean(same) > 0.8 and np.mean(shown) > 0.93
    assert edge / (V.shape[0] * 32 * 32) < 0.04  # body against background: only silhouette cells differ


def test_part_map_labels_the_nearest_point_and_leaves_empty_cells_background():
    K = torch.tensor([[[100.0, 0, 32], [0, 100, 32], [0, 0, 1]]])
    verts = torch.tensor([[[0.0, 0, 2.0], [0.0, 0, 2.5], [0.3, 0.3, 2.0], [5.0, 0, 2.0], [0.0, 0, -1.0]]])
    seg = torch.tensor([3, 7, 11, 5, 9])
    pm = part_map(verts, K, 64, seg, cell=4)  # [1, 16, 16]; the first two points share the cell (8, 8)
    assert pm[0, 8, 8] == 4 and pm[0, 11, 11] == 12  # the near point's segment wins; the lone point keeps its own
    assert int((pm > 0).sum()) == 2  # outside the crop and behind the camera: no label
    with pytest.raises(ValueError, match="cell must be an int dividing size"):
        part_map(verts, K, 64, seg, cell=5)
    with pytest.raises(ValueError, match=r"segments must be a LongTensor \[N\] = \[5\]"):
        part_map(verts, K, 64, seg[:4], cell=4)


def test_parts_weight_adds_the_part_cross_entropy(tiny_step):
    """A network with ``parts=24`` returns ``logits_parts [B, 25, S/4, S/4]``; ``loss_weights["parts"]`` adds
    ``λ · CE(logits_parts, part_map)``; without a part head the weight is refused."""
    from dataclasses import asdict, replace

    from pliks_ref.learn import train as train_mod
    from pliks_ref.learn.pipeline import targets
    from pliks_ref.learn.train import CONFIGS

    model, net, batch = tiny_step
    base = CONFIGS["tiny"]
    cfg = replace(base, backbone_kw=dict(base.backbone_kw, parts=24), loss_weights=dict(base.loss_weights, parts=2.0))
    torch.manual_seed(0)
    pnet = train_mod.build(asdict(cfg), model).eval()
    with torch.no_grad():
        out = pnet(batch["image"])
        t0 = train_mod.step_losses(pnet, model, batch, base, "pre", 10.0, 0.0)
        t2 = train_mod.step_losses(pnet, model, batch, cfg, "pre", 10.0, 0.0)
        gt = targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], 64, pnet.vertex_ids)
        want = torch.nn.functional.cross_entropy(out["logits_parts"], part_map(gt["verts"], batch["K"], 64,
                                                                                model.segments))
    assert out["logits_parts"].shape == (2, 25, 16, 16) and "logits_parts" not in net(batch["image"])
    assert "parts" not in t0 and float(t2["parts"]) == pytest.approx(float(want), rel=1e-5)
    assert float(t2["loss"]) == pytest.approx(float(t0["loss"]) + 2.0 * float(want), rel=1e-5)
    with pytest.raises(ValueError, match="needs a network with a part head"):
        train_mod.step_losses(net, model, batch, cfg, "pre", 10.0, 0.0)
    with pytest.raises(ValueError, match="parts must be an int >= 0"):
        train_mod.build(asdict(replace(base, backbone_kw=dict(base.backbone_kw, parts=-1))), model)


def test_a_part_head_starts_from_a_checkpoint_without_one(tmp_path, tiny_step):
    from dataclasses import asdict, replace

    from pliks_ref.learn import train as train_mod
    from pliks_ref.learn.train import CONFIGS

    model, net, batch = tiny_step
    torch.save({"network": net.state_dict()}, tmp_path / "model.pt")
    base = CONFIGS["tiny"]
    pnet = train_mod.build(asdict(replace(base, backbone_kw=dict(base.backbone_kw, parts=24))), model).eval()
    assert sorted(train_mod.load_init(pnet, tmp_path / "model.pt")) == ["part_head.bias", "part_head.weight"]
    with torch.no_grad():
        a, b = net(batch["image"]), pnet(batch["image"])
    assert torch.equal(a["uvd"], b["uvd"])  # the part head reads the features; it changes no output
