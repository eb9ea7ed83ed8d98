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
from pliks_ref.learn.visibility import part_map
from pliks_ref.metrics import DISTAL_SEGMENTS
from pliks_ref.poses import named_pose
from pliks_ref.skeleton import LIMBS, MIRROR_JOINTS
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


def test_mirror_breakdown_tool_splits_the_rate(model):
    """tools/mirror_breakdown.py: the pair geometry is right on a symmetric body, and the tool runs on the checkpoint."""
    import importlib.util
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("mirror_breakdown", root / "tools" / "mirror_breakdown.py")
    mb = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mb)
    ids = vertex_subset(model, per_segment=40)
    sc = make_scenes(model, 2, seed=1, preset="narrow", poses=torch.zeros(2, 24, 3, dtype=torch.float64), crop_size=64)
    g = targets(model, sc.pose, sc.betas, sc.transl, sc.K_crop, 64, ids)
    sep, gap = mb.limb_pairs(model, ids, g["uvd"], 64)
    assert sep.shape == gap.shape == (2, 12) and (sep > 1).all()      # zero pose: left and right limbs apart ...
    assert gap.max() < 0.1                                            # ... at about the same depth
    vis, mvis = mb.limb_visibility(model, ids, g["verts"], sc.K_crop, 64)
    assert vis.shape == mvis.shape == (2, 12) and ((vis >= 0) & (vis <= 1)).all()
    assert (vis - mvis).abs().max() < 0.3  # zero pose, seen from the front: both sides about equally visible
    lab = part_map(g["verts"], sc.K_crop, 64, model.segments)  # [2, 16, 16]
    right = mb.part_head_counts(lab, lab)  # a perfect part head
    assert right[0] == (lab > 0).sum() and right[1] == right[0] and right[3] == right[2] > 0 and right[4] == 0
    swapped = torch.tensor([0] + [1 + MIRROR_JOINTS[k] for k in range(24)])[lab]  # every label on its mirror
    wrong = mb.part_head_counts(swapped, lab)
    assert wrong[2] == right[2] and wrong[3] == 0 and wrong[4] == wrong[2]
    sil, img = mb.swap_change(model, sc.pose, sc.betas, sc.transl, sc.K_crop, 64)
    assert sil.shape == img.shape == (2, 12)
    assert sil.max() == 0 and img.max() == 0  # zero pose: the swapped body is the same body
    walk = named_pose("walk", torch.float64).expand(2, 24, 3).clone()
    sil, img = mb.swap_change(model, walk, sc.betas, sc.transl, sc.K_crop, 64)
    legs = [i for i, k in enumerate(DISTAL_SEGMENTS) if k in LIMBS["legs"]]
    assert (sil[:, legs] > 0.01).all() and (img[:, legs] > 1).all()  # a stride, swapped, looks different
    r = subprocess.run([sys.executable, str(root / "tools" / "mirror_breakdown.py"),
                        str(root / "data_samples" / "pliks_small.pt"), "--n", "32", "--seed", "10001", "--flip-test",
                        "--shift", "2", "--swap", "--bodies", "--average",
                        str(root / "data_samples" / "pliks_small.pt")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "by view" in r.stdout and "side view" in r.stdout and "> 40 px" in r.stdout
    assert "pliks_small.pt + " in r.stdout  # the ensemble (here of the network with itself)
    assert "(flip test, shift 2 px)" in r.stdout and "| confused | chance | points of the rate |" in r.stdout
    assert "against its mirror limb's" in r.stdout and "changes the silhouette" in r.stdout
    assert "PLIKS-known body (the checkpoint's inference): mirror confusion" in r.stdout
