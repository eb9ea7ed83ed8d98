"""Flip test-time augmentation (pliks_ref.learn.flip_test): the mirror map of the vertex subset, the mapping of a
flipped crop's outputs back to the original crop (checked against the ground truth of the mirrored body), and
the averaged prediction's symmetry."""
import pytest
import torch

from pliks_ref import BodyModel
from pliks_ref.learn.data import flip_batch
from pliks_ref.learn.flip_test import flip_test, subset_mirror, unflip_outputs
from pliks_ref.learn.models import build_network
from pliks_ref.learn.models.subset import vertex_subset
from pliks_ref.learn.pipeline import targets
from pliks_ref.synth import make_scenes


@pytest.fixture(scope="module")
def model():
    torch.set_num_threads(1)
    return BodyModel.load(num_betas=11, kid=True, dtype=torch.float64)


def test_subset_mirror_points_at_the_mirror_vertex(model):
    ids = vertex_subset(model, per_segment=40)
    p = subset_mirror(ids, model.mirror_index)
    ok = p >= 0
    assert p.shape == ids.shape and 0.5 < float(ok.float().mean()) < 1.0  # 791 of 930 for the open model
    assert torch.equal(ids[p[ok]], model.mirror_index[ids[ok]])
    assert not set(model.mirror_index[ids[~ok]].tolist()) & set(ids.tolist())  # -1: really not predicted
    assert torch.equal(p[p[ok]], torch.nonzero(ok)[:, 0])  # the mirror of the mirror is the vertex itself
    full = subset_mirror(torch.arange(model.num_verts), model.mirror_index)
    assert torch.equal(full, model.mirror_index)
    with pytest.raises(ValueError, match="vertex_ids must lie in"):
        subset_mirror(torch.tensor([0, model.num_verts]), model.mirror_index)


@pytest.mark.parametrize("size", [64, 128])
def test_unflip_maps_the_mirrored_bodys_labels_onto_the_originals(model, size):
    """The ground truth of a flipped batch (the mirrored body), unflipped, is the original ground truth."""
    sc = make_scenes(model, 4, seed=5, preset="wide", crop_size=size)
    ids = vertex_subset(model, per_segment=40)
    batch = {"image": torch.zeros(4, 3, size, size), "pose": sc.pose, "betas": sc.betas, "transl": sc.transl,
             "K": sc.K_crop}
    fb = flip_batch(batch, which=torch.ones(4, dtype=torch.bool))
    g0 = targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], size, ids)
    g1 = targets(model, fb["pose"], fb["betas"], fb["transl"], fb["K"], size, ids)
    w = torch.rand(4, ids.numel(), dtype=torch.float64)
    cam = torch.tensor([[1.2, 0.1, -0.2]], dtype=torch.float64).repeat(4, 1)
    p = subset_mirror(ids, model.mirror_index)
    back = unflip_outputs({"uvd": g1["uvd"], "w": w, "betas": sc.betas, "cam": cam}, p, size)
    ok = p >= 0
    assert (back["uvd"][:, ok] - g0["uvd"][:, ok]).abs().max() < 1e-9
    assert torch.isnan(back["uvd"][:, ~ok]).all() and torch.equal(back["w"][:, ok], w[:, p[ok]])
    # the camera's t_x maps as a point: project the same point with the flipped camera and mirror the pixel
    u = cam[:, 0] * 0.3 + cam[:, 1]
    u_flip = cam[:, 0] * -0.3 + back["cam"][:, 1]  # the point at x = -0.3 in the flipped crop
    assert torch.allclose(u_flip, -u - 2.0 / size)


def test_flip_test_is_symmetric_and_averages(model):
    """For any network: flip_test(flipped crop), unflipped, is flip_test(crop) where the mirror is predicted."""
    torch.manual_seed(0)
    net = build_network(model.to(torch.float32), backbone="hrnet", image_size=64, per_segment=40, width=8,
                        stem_width=8, modules=(1, 1), blocks=1).eval()
    model.to(torch.float64)
    img = torch.rand(2, 3, 64, 64)
    p = subset_mirror(net.vertex_ids, model.mirror_index)
    with torch.no_grad():
        a = flip_test(net, img, p)
        b = unflip_outputs(flip_test(net, img.flip(-1), p), p, 64)
        one = net(img)
    ok = p >= 0
    assert (a["uvd"][:, ok] - b["uvd"][:, ok]).abs().max() < 1e-5
    assert (a["cam"] - b["cam"]).abs().max() < 1e-5 and (a["betas"] - b["betas"]).abs().max() < 1e-6
    assert torch.equal(a["uvd"][:, ~ok], one["uvd"][:, ~ok])  # one pass where the mirror is not predicted
    assert (a["uvd"][:, ok] - one["uvd"][:, ok]).abs().max() > 1e-4  # and really an average elsewhere
    with pytest.raises(ValueError, match=r"image must be \[B, 3, S, S\]"):
        flip_test(net, img[:, :, :32], p)
