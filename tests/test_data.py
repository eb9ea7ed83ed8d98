"""Tests of the synthetic image dataset: renderer geometry, ground-truth frames, cache, errors."""
import json
import math
import os

import cv2
import numpy as np
import pytest
import torch

from pliks_ref import BodyModel, DEFAULT_MODEL_PATH
from pliks_ref.camera import crop_intrinsics, project, split_inplane_rotation
from pliks_ref.learn.data import ImageDataset, generate, load_labels, render_mesh, vertex_normals
from pliks_ref.learn.data.render import augment_image, clothing_colors, random_background
from pliks_ref.rotations import axis_angle_to_matrix, matrix_to_axis_angle
from pliks_ref.synth import PRESETS, make_scenes

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL_PATH.exists(), reason="embedded open model not built")


@pytest.fixture(scope="module")
def model64():
    torch.set_num_threads(1)
    return BodyModel.load(num_betas=11, kid=True, dtype=torch.float64)


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    """12 jittered samples at 64 px, half children, with silhouettes."""
    out = tmp_path_factory.mktemp("data") / "train"
    return generate(out, n=12, seed=3, size=64, kid_fraction=0.5, chunk=6, progress=False, save_masks=True)


def _tri_mask(uv, faces, W, H):
    """Reference silhouette: pixel centres inside any projected triangle (numpy edge functions)."""
    ys, xs = np.mgrid[0:H, 0:W]
    m = np.zeros((H, W), bool)
    for a, b, c in faces:
        (x0, y0), (x1, y1), (x2, y2) = uv[a], uv[b], uv[c]
        A = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(A) < 1e-12:
            continue
        w0 = ((x1 - xs) * (y2 - ys) - (x2 - xs) * (y1 - ys)) / A
        w1 = ((x2 - xs) * (y0 - ys) - (x0 - xs) * (y2 - ys)) / A
        m |= (w0 >= 0) & (w1 >= 0) & (1 - w0 - w1 >= 0)
    return m


def test_pixel_centre_convention():
    """A triangle covers exactly the integer pixel centres inside its projection (camera.project)."""
    rng = np.random.default_rng(0)
    K = np.array([[40.0, 0.0, 16.0], [0.0, 40.0, 16.0], [0.0, 0.0, 1.0]])
    for _ in range(5):
        verts = np.c_[rng.uniform(-0.35, 0.35, (3, 2)), np.full(3, 1.0)] * rng.uniform(1, 3)
        faces = np.array([[0, 1, 2]])
        _, mask, depth = render_mesh(verts, faces, K, (32, 32), np.full((3, 3), 0.5))
        uv = project(torch.from_numpy(verts), torch.from_numpy(K)).numpy()
        assert (mask == _tri_mask(uv, faces, 32, 32)).all()
        assert np.allclose(depth[mask], verts[0, 2])  # a fronto-parallel triangle: constant depth


def test_silhouette_matches_projected_mesh(model64):
    """Body render: mask == union of projected triangles; every vertex is in (or 1 px next to) the mask.

    (Exactly-in-pixel is ~85% at 48 px: fingers are sub-pixel triangles that cover no pixel centre.)
    """
    sc = make_scenes(model64, 2, seed=1, preset="agora", crop_size=48)
    faces = model64.faces.numpy()
    for i in range(2):
        verts, K = sc.verts[i].numpy(), sc.K_crop[i].numpy()
        _, mask, _ = render_mesh(verts, faces, K, (48, 48), np.full(verts.shape, 0.7))
        ref = _tri_mask(sc.uv[i].numpy(), faces, 48, 48)
        iou = (mask & ref).sum() / (mask | ref).sum()
        assert iou >= 0.999, iou
        px = np.clip(np.rint(sc.uv[i].numpy()).astype(int), 0, 47)
        near = cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        assert near[px[:, 1], px[:, 0]].mean() >= 0.995 and mask[px[:, 1], px[:, 0]].mean() >= 0.8


def test_zbuffer_order():
    """The near triangle wins wherever both cover a pixel, whatever the drawing order."""
    K = np.array([[20.0, 0.0, 10.0], [0.0, 20.0, 10.0], [0.0, 0.0, 1.0]])
    tri = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    verts = np.r_[tri * 2 + [0, 0, 2], tri * 4 + [0, 0, 4]]  # same image footprint, z = 2 (near) and z = 4 (far)
    verts[3:, :2] += 0.4  # shift the far one so both are partly visible
    col = np.r_[np.tile([1.0, 0, 0], (3, 1)), np.tile([0, 1.0, 0], (3, 1))]
    for faces in (np.array([[0, 1, 2], [3, 4, 5]]), np.array([[3, 4, 5], [0, 1, 2]])):
        img, mask, depth = render_mesh(verts, faces, K, (20, 20), col)
        assert img[10, 10].tolist() == [255, 0, 0] and depth[10, 10] == pytest.approx(2.0)
        far = (depth > 3) & mask
        assert far.any() and (img[far] == [0, 255, 0]).all()
        assert np.isinf(depth[~mask]).all()


def test_normals_outward_and_shading(model64):
    """Vertex normals of the rest mesh point outward; lit from the front the body is brighter."""
    v = model64.v_template.numpy()
    n = vertex_normals(v, model64.faces.numpy())
    seg = model64.segments.numpy()
    cent = np.stack([v[seg == k].mean(0) for k in range(24)])[seg]  # [N, 3] segment centroids
    assert ((n * (v - cent)).sum(1) > 0).mean() > 0.8
    cam = v @ np.diag([1.0, -1.0, -1.0]) + [0, 0, 2.5]  # facing the camera
    K = np.array([[60.0, 0, 32], [0, 60.0, 32], [0, 0, 1]])
    albedo = np.full(v.shape, 0.8)
    front, m, _ = render_mesh(cam, model64.faces.numpy(), K, (64, 64), albedo, light_dir=[0, 0, -1])
    back, _, _ = render_mesh(cam, model64.faces.numpy(), K, (64, 64), albedo, light_dir=[0, 0, 1])
    assert front[m].mean() > back[m].mean() + 50


def test_labels_round_trip(small_set, model64):
    """Body model of stored (betas, pose, transl) == stored joints; its projection == the stored silhouette."""
    lab = load_labels(small_set)
    n = 12
    assert {k: v.shape for k, v in lab.items()} == dict(
        pose=(n, 24, 3), betas=(n, 11), transl=(n, 3), K=(n, 3, 3), joints=(n, 24, 3), K_full=(n, 3, 3),
        bbox_center=(n, 2), bbox_size=(n,), rotation=(n,), preset=(n,))
    assert all(v.dtype == np.float32 for v in lab.values())
    assert np.abs(lab["K"][:, 1, 0]).max() == 0 and np.allclose(lab["K"][:, 2], [0, 0, 1])
    kid = lab["betas"][:, 10]
    assert ((kid == 0) | ((kid > 0) & (kid <= 1))).all() and 0 < (kid > 0).sum() < n
    t = {k: torch.from_numpy(lab[k]).double() for k in ("betas", "pose", "transl", "K", "joints")}
    out = model64(betas=t["betas"], pose=t["pose"], transl=t["transl"], pose_blendshapes=False)
    assert (out.joints - t["joints"]).abs().max() < 1e-4
    uv = project(out.verts, t["K"]).numpy()  # [n, N, 2]
    inside = ((uv > -0.5) & (uv < 63.5)).all(-1).mean(-1)  # [n]; jitter (scale 1.1 + shift + roll) may truncate
    assert inside.min() > 0.9 and np.median(inside) == 1.0
    masks = np.load(small_set / "masks.npy")
    faces = model64.faces.numpy()
    for i in range(0, n, 3):
        _, m, _ = render_mesh(out.verts[i].numpy(), faces, lab["K"][i], (64, 64), np.full((6890, 3), 0.5))
        assert (m & masks[i]).sum() / (m | masks[i]).sum() > 0.99
    images = np.load(small_set / "images.npy")
    assert images.shape == (n, 64, 64, 3) and images.dtype == np.uint8 and images.std() > 20


def test_rotation_jitter_frame(small_set, model64):
    """Rolled crops: K == split(crop_intrinsics(K_full, ...)), rolled GT projects like the unrolled one."""
    lab = {k: torch.from_numpy(v).double() for k, v in load_labels(small_set).items()}
    assert (lab["rotation"] != 0).any() and (lab["rotation"].abs() <= math.radians(30) + 1e-6).all()
    K_crop = crop_intrinsics(lab["K_full"], lab["bbox_center"], lab["bbox_size"], 64, lab["rotation"])
    K_up, Rz = split_inplane_rotation(K_crop)
    assert torch.allclose(K_up, lab["K"], atol=1e-3)
    X = lab["joints"] @ Rz  # [n, 24, 3]: back to the scene camera's frame (Rz^T applied per row)
    assert (project(X, K_crop) - project(lab["joints"], lab["K"])).abs().max() < 1e-3
    for i in range(12):
        W, H = PRESETS[("narrow", "wide", "agora")[int(lab["preset"][i])]]["image_size"]
        uv = project(X[i:i + 1], lab["K_full"][i])[0]
        assert (uv[:, 0] > -1).all() and (uv[:, 0] < W + 1).all() and (uv[:, 1] > -1).all() and (uv[:, 1] < H + 1).all()
    j0 = model64(betas=lab["betas"]).joints[:, 0]  # rest-pose root joint
    pose = lab["pose"].clone()
    pose[:, 0] = matrix_to_axis_angle(Rz.transpose(1, 2) @ axis_angle_to_matrix(pose[:, 0]))
    transl = ((j0 + lab["transl"])[:, None] @ Rz)[:, 0] - j0  # Rz^T (j0 + t') - j0
    out = model64(betas=lab["betas"], pose=pose, transl=transl, pose_blendshapes=False)
    assert (out.joints - X).abs().max() < 1e-4


def test_determinism_cache_and_dataset(small_set, tmp_path):
    """Same seed -> identical bytes; a second call is a cache hit; the torch Dataset items."""
    p2 = generate(tmp_path / "again", n=12, seed=3, size=64, kid_fraction=0.5, chunk=6, progress=False,
                  save_masks=True)
    for f in ("images.npy", "labels.npz", "masks.npy"):
        assert (small_set / f).read_bytes() == (p2 / f).read_bytes()
    mtime = (p2 / "images.npy").stat().st_mtime_ns
    assert generate(p2, n=12, seed=3, size=64, kid_fraction=0.5, chunk=6, progress=False, save_masks=True) == p2
    assert (p2 / "images.npy").stat().st_mtime_ns == mtime
    p3 = generate(tmp_path / "two", n=12, seed=3, size=64, kid_fraction=0.5, chunk=6, progress=False,
                  save_masks=True, workers=2)  # bytes do not depend on the number of processes
    assert (small_set / "images.npy").read_bytes() == (p3 / "images.npy").read_bytes()
    generate(p3, n=12, seed=4, size=64, kid_fraction=0.5, chunk=6, progress=False)  # other args: regenerated
    assert json.loads((p3 / "done").read_text())["seed"] == 4 and not (small_set / "images.npy").read_bytes() == \
        (p3 / "images.npy").read_bytes()
    meta = json.loads((p2 / "meta.json").read_text())
    assert meta["n"] == 12 and meta["seed"] == 3 and meta["size"] == 64 and "seconds" in meta
    ds = ImageDataset(small_set)
    item = ds[5]
    assert len(ds) == 12 and item["image"].shape == (3, 64, 64) and item["image"].dtype == torch.float32
    assert 0 <= item["image"].min() and item["image"].max() <= 1 and item["index"] == 5
    assert item["pose"].shape == (24, 3) and item["betas"].shape == (11,) and item["K"].shape == (3, 3)
    assert item["mask"].shape == (64, 64) and item["mask"].any()
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    assert batch["image"].shape == (4, 3, 64, 64) and batch["joints"].shape == (4, 24, 3)


def test_held_out_single_preset(tmp_path):
    """One preset, no jitter: no roll, scale 1.2 boxes, all labels that preset; seed changes the data."""
    a = generate(tmp_path / "a", n=4, seed=0, size=32, presets=("wide",), jitter=False, progress=False)
    b = generate(tmp_path / "b", n=4, seed=1, size=32, presets=("wide",), jitter=False, progress=False)
    la = load_labels(a)
    assert (la["rotation"] == 0).all() and (la["preset"] == 1).all()
    uv = project(torch.from_numpy(la["joints"]).double(), torch.from_numpy(la["K"]).double())
    assert (uv > 0).all() and (uv < 31).all()  # no jitter: the whole body is in the crop
    assert (np.load(a / "images.npy") != np.load(b / "images.npy")).any()
    # the stored box is 1.2 x the tight box of the projected mesh, centred on it
    assert np.abs(la["K"][:, 0, 0] * 1 - la["K_full"][:, 0, 0] * 32 / la["bbox_size"]).max() < 1e-2


def test_bad_arguments(tmp_path):
    """Bad inputs raise ValueError naming the argument."""
    for kw, name in ((dict(n=0), "n"), (dict(size=8), "size"), (dict(presets=("indoor",)), "presets"),
                     (dict(kid_fraction=1.5), "kid_fraction"), (dict(workers=0), "workers"), (dict(chunk=0), "chunk")):
        with pytest.raises(ValueError, match=name):
            generate(tmp_path / "x", **{**dict(n=2, progress=False), **kw})
    K = np.array([[10.0, 0, 5], [0, 10.0, 5], [0, 0, 1]])
    v, f, c = np.ones((3, 3)), np.array([[0, 1, 2]]), np.full((3, 3), 0.5)
    with pytest.raises(ValueError, match="verts"):
        render_mesh(np.ones((3, 2)), f, K, (8, 8), c)
    with pytest.raises(ValueError, match="faces"):
        render_mesh(v, np.array([[0, 1, 3]]), K, (8, 8), c)
    with pytest.raises(ValueError, match="K"):
        render_mesh(v, f, np.eye(3)[:2], (8, 8), c)
    with pytest.raises(ValueError, match="size"):
        render_mesh(v, f, K, (8, 0), c)
    with pytest.raises(ValueError, match="vertex_colors"):
        render_mesh(v, f, K, (8, 8), c * 3)
    with pytest.raises(ValueError, match="background"):
        render_mesh(v, f, K, (8, 8), c, background=np.zeros((8, 9, 3), np.uint8))
    with pytest.raises(ValueError, match="light_dir"):
        render_mesh(v, f, K, (8, 8), c, light_dir=[0, 0, 0])
    with pytest.raises(ValueError, match="segments"):
        clothing_colors(np.array([0, 30]), np.random.default_rng(0))
    with pytest.raises(ValueError, match="image"):
        augment_image(np.zeros((4, 4)), np.random.default_rng(0))
    with pytest.raises(FileNotFoundError):
        ImageDataset(tmp_path / "missing")
    bg = random_background(np.random.default_rng(0), (40, 30))
    assert bg.shape == (30, 40, 3) and bg.dtype == np.uint8


def test_front_back_cues():
    """With the template, hair covers the back of the head (not the face) and a print marks the shirt's front."""
    from pliks_ref import BodyModel

    m = BodyModel.load()
    seg, tmpl = m.segments.numpy(), m.v_template.numpy()
    head, torso = seg == 15, np.isin(seg, (6, 9))
    face = head & (tmpl[:, 2] > np.percentile(tmpl[head, 2], 90)) & (tmpl[:, 1] < np.percentile(tmpl[head, 1], 50))
    back = head & (tmpl[:, 2] < np.percentile(tmpl[head, 2], 10))
    front_strip = torso & (tmpl[:, 2] > np.percentile(tmpl[torso, 2], 80)) & (np.abs(tmpl[:, 0]) < 0.04)
    rear = torso & (tmpl[:, 2] < np.percentile(tmpl[torso, 2], 20))
    gap = lambda c, a, b: np.abs(c[a].mean(0) - c[b].mean(0)).max()  # noqa: E731  region colour difference
    n_hair = n_print = 0
    for s in range(20):
        plain = clothing_colors(seg, np.random.default_rng(s))
        cued = clothing_colors(seg, np.random.default_rng(s), tmpl)
        assert gap(plain, back, face) < 0.02 and gap(plain, front_strip, rear) < 0.02  # no cue without template
        n_hair += gap(cued, back, face) > 0.08
        n_print += gap(cued, front_strip, rear) > 0.08
        for k in (0, 3, 12, 18, 20):  # other segments keep their colour (up to the texture noise)
            assert np.abs(cued[seg == k].mean(0) - plain[seg == k].mean(0)).max() < 0.01
    assert n_hair >= 12 and n_print >= 5, (n_hair, n_print)  # hair p = 0.9, print p = 0.6 (some colours close)
    with pytest.raises(ValueError, match="template"):
        clothing_colors(seg, np.random.default_rng(0), tmpl[:10])


def test_flip_batch_is_the_mirrored_body(small_set, model64):
    """A flipped crop is the render of the mirrored labels; uvd of vertex i = mirrored uvd of its mirror vertex."""
    from pliks_ref.learn.data import FULL_IMAGE_KEYS, flip_batch
    from pliks_ref.learn.pipeline import targets
    from pliks_ref.skeleton import MIRROR_JOINTS

    ds = ImageDataset(small_set)
    batch = torch.utils.data.default_collate([ds[i] for i in range(6)])
    which = torch.tensor([True, False, True, True, False, True])
    fb = flip_batch(batch, which=which)
    assert not set(FULL_IMAGE_KEYS) & set(fb) and set(batch) - set(fb) == set(FULL_IMAGE_KEYS)
    assert torch.equal(fb["image"][1], batch["image"][1]) and torch.equal(fb["image"][0], batch["image"][0].flip(-1))
    d = {k: fb[k].double() for k in ("pose", "betas", "transl", "K", "joints")}
    o = {k: batch[k].double() for k in ("pose", "betas", "transl", "K", "joints")}
    out = model64(betas=d["betas"], pose=d["pose"], transl=d["transl"], pose_blendshapes=False)
    assert (out.joints - d["joints"]).abs().max() < 1e-4  # flipped joints label == the mirrored body's joints
    ids = torch.arange(model64.num_verts)
    g0 = targets(model64, o["pose"], o["betas"], o["transl"], o["K"], 64, ids)
    g1 = targets(model64, d["pose"], d["betas"], d["transl"], d["K"], 64, ids)
    mi = model64.mirror_index
    f = which
    # pixels: u' = S - 1 - u, i.e. normalised u' = -u - 2/S; v and d unchanged; vertex i <-> its mirror
    exp = g0["uvd"][:, mi].clone()
    exp[..., 0] = -2 / 64 - exp[..., 0]
    assert (g1["uvd"][f] - exp[f]).abs().max() < 1e-6  # labels are float32
    assert (g1["uvd"][~f] - g0["uvd"][~f]).abs().max() == 0
    j = g0["joints2d"][:, list(MIRROR_JOINTS)].clone()
    j[..., 0] = -2 / 64 - j[..., 0]
    assert (g1["joints2d"][f] - j[f]).abs().max() < 1e-6
    masks = np.load(small_set / "masks.npy")
    for i in np.nonzero(which.numpy())[0][:2]:  # the render of the flipped labels is the flipped silhouette
        _, m, _ = render_mesh(out.verts[i].numpy(), model64.faces.numpy(), d["K"][i].numpy(), (64, 64),
                              np.full((6890, 3), 0.5))
        assert (m & masks[i][:, ::-1]).sum() / (m | masks[i][:, ::-1]).sum() > 0.99
    with pytest.raises(ValueError, match="p must be"):
        flip_batch(batch, p=2.0)
    with pytest.raises(ValueError, match="which must be"):
        flip_batch(batch, which=torch.ones(3, dtype=torch.bool))


_GEN = ("import sys; from pliks_ref.learn.data import generate; "
        "print(generate(sys.argv[1], n=48, seed=11, size=32, chunk=4, progress=False))")


def _spawn(out):
    import subprocess
    import sys

    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", _GEN, str(out)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_tmp(out, timeout=60.0):
    import time

    t0 = time.time()
    while not any(p.name.startswith(f".{out.name}.tmp-") for p in out.parent.iterdir()):
        assert time.time() - t0 < timeout, "the generator never started rendering"
        time.sleep(0.05)


@pytest.fixture(scope="module")
def reference_48(tmp_path_factory):
    return generate(tmp_path_factory.mktemp("ref") / "set", n=48, seed=11, size=32, chunk=4, progress=False)


def test_two_generators_of_one_set_do_not_corrupt_it(tmp_path, reference_48):
    """The second generator starts mid-render; both finish with the single-process bytes."""
    out = tmp_path / "set"
    a = _spawn(out)
    _wait_for_tmp(out)
    b = _spawn(out)  # starts while A renders: waits on the lock, then finds A's finished set
    for p in (a, b):
        stdout, stderr = p.communicate(timeout=300)
        assert p.returncode == 0, stderr[-2000:]
        assert stdout.strip() == str(out)
    for f in ("images.npy", "labels.npz"):
        assert (out / f).read_bytes() == (reference_48 / f).read_bytes()
    ImageDataset(out, verify=True)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".set.tmp-")]  # no leftovers


def test_killed_generator_leaves_no_half_set(tmp_path, reference_48):
    """SIGKILL a generator at random points: the next call renders a complete, verified set."""
    import signal
    import time

    rng = np.random.default_rng(0)
    out = tmp_path / "set"
    for _ in range(3):
        p = _spawn(out)
        _wait_for_tmp(out)
        time.sleep(float(rng.uniform(0.0, 0.6)))
        p.send_signal(signal.SIGKILL)
        p.wait()
        with pytest.raises(FileNotFoundError, match="run pliks_ref.learn.data.generate"):
            ImageDataset(out)  # never published: nothing half-written is readable
    assert generate(out, n=48, seed=11, size=32, chunk=4, progress=False) == out
    ImageDataset(out, verify=True)
    assert (out / "images.npy").read_bytes() == (reference_48 / "images.npy").read_bytes()


def test_damaged_cache_is_detected_and_rebuilt(tmp_path, reference_48):
    """A deleted or truncated file is not 'cached'; same-size corruption fails the sha256."""
    import shutil

    out = tmp_path / "set"
    shutil.copytree(reference_48, out)
    (out / "labels.npz").unlink()
    with pytest.raises(FileNotFoundError, match="labels.npz is missing.*run pliks_ref.learn.data.generate"):
        ImageDataset(out)
    generate(out, n=48, seed=11, size=32, chunk=4, progress=False)  # re-rendered, not "cached"
    ImageDataset(out, verify=True)
    with open(out / "images.npy", "r+b") as f:
        f.truncate(1000)
    with pytest.raises(FileNotFoundError, match="images.npy has 1000 bytes"):
        ImageDataset(out)
    generate(out, n=48, seed=11, size=32, chunk=4, progress=False)
    with open(out / "images.npy", "r+b") as f:  # zero the last image, same size
        f.seek(-32 * 32 * 3, 2)
        f.write(bytes(32 * 32 * 3))
    ImageDataset(out)  # sizes match: the cheap check passes
    with pytest.raises(FileNotFoundError, match="sha256"):
        ImageDataset(out, verify=True)


def test_collate_is_the_dataloader_batch(small_set):
    from pliks_ref.learn.data import collate

    ds = ImageDataset(small_set)
    mine = collate(ds, range(4))
    theirs = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    assert set(mine) == {k for k, v in ds[0].items() if isinstance(v, torch.Tensor)}  # (the int 'index' is left out)
    for k, v in mine.items():
        torch.testing.assert_close(v, theirs[k])
    with pytest.raises(ValueError, match="at least one"):
        collate(ds, [])


def test_data_command_renders_the_set_generate_names(cache, capsys):
    """``python -m pliks_ref data``: the same set (folder and labels) as :func:`generate` with the same arguments."""
    from pliks_ref.__main__ import main

    assert main(["data", "--n", "4", "--size", "64", "--seed", "3", "--presets", "wide", "--no-jitter",
                 "--workers", "1", "--quiet"]) == 0
    path = capsys.readouterr().out.split()[0]
    want = generate(n=4, size=64, seed=3, presets=("wide",), jitter=False, workers=1, progress=False)
    assert path == str(want) and load_labels(want)["pose"].shape == (4, 24, 3)
