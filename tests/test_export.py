"""Exports read back by other readers: meshes by trimesh, parameters by load_params, BVH and GLB by parsers here.

The BVH parser and the glTF sampler below are written from the formats' specifications with numpy only (no
``pliks_ref`` code), so a file that passes reproduces the model's posed joints in any conforming reader.
"""
from __future__ import annotations

import json
import struct

import numpy as np
import pytest
import torch

from pliks_ref import BodyModel, DEFAULT_MODEL_PATH, JOINT_NAMES, PARENTS
from pliks_ref.export import CONVENTIONS, FORMAT, body_mesh, load_params, save_mesh, save_params, vertex_colors
from pliks_ref.export_anim import EULER_ORDERS, matrix_to_euler, save_animated_glb, save_bvh
from pliks_ref.poses import named_poses, sample_poses
from pliks_ref.temporal import TemporalResult

trimesh = pytest.importorskip("trimesh")
F = np.diag([1.0, -1.0, -1.0])  # y_up = 180 degrees about x


@pytest.fixture(scope="module")
def model():
    if not DEFAULT_MODEL_PATH.exists():
        pytest.skip("embedded open model not built")
    return BodyModel.load(dtype=torch.float64)


@pytest.fixture(scope="module")
def motion(model):
    """T = 4 frames: sampled poses (root turned to face an OpenCV camera), one random shape, random transl."""
    g = torch.Generator().manual_seed(0)
    pose = sample_poses(4, seed=1, spread=0.6, dtype=torch.float64)
    pose[:, 0] = torch.tensor([np.pi, 0.0, 0.0], dtype=torch.float64) + 0.1 * torch.randn(4, 3, generator=g,
                                                                                          dtype=torch.float64)
    betas = torch.randn(model.num_betas, generator=g, dtype=torch.float64)
    transl = torch.randn(4, 3, generator=g, dtype=torch.float64) * 0.3 + torch.tensor([0.0, 0.0, 5.0],
                                                                                      dtype=torch.float64)
    out = model(betas=betas.expand(4, -1), pose=pose, transl=transl, pose_blendshapes=False)
    return pose, betas, transl, out


# ---------------------------------------------------------------------------------------------- meshes
@pytest.mark.parametrize("suffix", [".obj", ".ply", ".glb"])
def test_mesh_round_trip_with_segment_colours(model, tmp_path, suffix):
    """trimesh reads back the vertices (float32 / 8 digits), the faces and the segment colours (OBJ: RGB only)."""
    out = model(pose=named_poses(["walk", "wave"], dtype=torch.float64))
    kw = body_mesh(model, out, 1, color_by="segment")
    path = save_mesh(tmp_path / f"body{suffix}", **kw)
    m = trimesh.load(path, process=False, force="mesh")
    np.testing.assert_allclose(m.vertices, out.verts[1].numpy(), atol=1e-6)
    np.testing.assert_array_equal(m.faces, model.faces.numpy())
    want = vertex_colors(model.num_verts, segments=model.segments)
    assert m.visual.kind == "vertex"
    got = np.asarray(m.visual.vertex_colors)
    np.testing.assert_array_equal(got[:, :3], want[:, :3])
    assert len(np.unique(want[:, :3], axis=0)) == 24


@pytest.mark.parametrize("suffix", [".ply", ".glb"])
def test_mesh_y_up_flips_and_keeps_value_colours(model, tmp_path, suffix):
    """``frame="y_up"`` writes (x, -y, -z): a camera-frame body (y down) stands upright; RGBA colours survive."""
    pose = named_poses(["t_pose"], dtype=torch.float64)
    pose[:, 0] = torch.tensor([np.pi, 0.0, 0.0])  # the body as a camera sees it: head towards -y
    out = model(pose=pose)
    v = out.verts[0].numpy()
    w = np.linspace(0.0, 1.0, model.num_verts)
    w[5] = np.nan
    rgba = np.random.default_rng(0).integers(0, 256, (model.num_verts, 4)).astype(np.uint8)
    for colours in ({"values": w}, {"colors": rgba}):
        path = save_mesh(tmp_path / f"b{suffix}", v, model.faces, frame="y_up", **colours)
        m = trimesh.load(path, process=False, force="mesh")
        np.testing.assert_allclose(m.vertices, v * [1, -1, -1], atol=1e-6)
        np.testing.assert_array_equal(m.visual.vertex_colors, vertex_colors(model.num_verts, **colours))
    head, pelvis = out.joints[0, 15].numpy(), out.joints[0, 0].numpy()
    assert head[1] < pelvis[1] and (F @ head)[1] > (F @ pelvis)[1]


def test_value_colours_are_min_max_normalised_and_nan_safe():
    import matplotlib

    c = vertex_colors(4, values=np.array([2.0, np.nan, 4.0, 3.0]))
    vir = (np.asarray([matplotlib.colormaps["viridis"](x)[:3] for x in (0.0, 1.0, 0.5)]) * 255).round()
    np.testing.assert_array_equal(c[[0, 2, 3], :3], vir)
    np.testing.assert_array_equal(c[1], [128, 128, 128, 255])
    np.testing.assert_array_equal(vertex_colors(2, colors=np.array([[1.0, 0, 0], [0, 0.5, 1]])),
                                  [[255, 0, 0, 255], [0, 128, 255, 255]])
    assert vertex_colors(3) is None


# ---------------------------------------------------------------------------------------------- parameters
def _check_loaded(p, pose, betas, transl, joints):
    np.testing.assert_array_equal(p["pose"], pose)
    np.testing.assert_array_equal(p["global_orient"], pose[:, 0])
    np.testing.assert_array_equal(p["body_pose"], pose[:, 1:].reshape(-1, 69))
    np.testing.assert_array_equal(p["betas"], betas)
    np.testing.assert_array_equal(p["transl"], transl)
    np.testing.assert_array_equal(p["joints"], joints)
    assert p["joint_names"] == list(JOINT_NAMES) and p["parents"].tolist() == list(PARENTS)
    assert p["format"] == FORMAT and p["format_version"] == 1 and p["conventions"] == CONVENTIONS
    assert all(p[k].dtype == np.float64 for k in ("pose", "global_orient", "body_pose", "betas", "transl", "joints"))


@pytest.mark.parametrize("suffix", [".npz", ".json"])
def test_params_round_trip_of_a_dict(model, tmp_path, suffix, motion):
    """A hand-made dict: every array back bit for bit (json writes shortest round-trip reprs), metadata kept."""
    pose, betas, transl = (x.numpy() for x in motion[:3])
    out = motion[3]
    K = np.array([[1000.0, 0, 112.3], [0, 1000.0, 111.9], [0, 0, 1]])
    d = {"pose": pose, "betas": np.tile(betas, (4, 1)), "transl": transl, "joints": out.joints}
    path = save_params(tmp_path / f"p{suffix}", d, K=K, fps=25, kid=False,
                       extra={"w": np.arange(3) / 7, "note": "hand-made", "scale": 1.5})
    p = load_params(path)
    _check_loaded(p, pose, np.tile(betas, (4, 1)), transl, out.joints.numpy())
    np.testing.assert_array_equal(p["K"], K)
    np.testing.assert_array_equal(p["w"], np.arange(3) / 7)
    assert p["fps"] == 25.0 and p["kid"] is False and p["note"] == "hand-made" and p["scale"] == 1.5
    assert "kid" not in load_params(save_params(tmp_path / f"q{suffix}", d))


def test_params_of_a_solve_re_pose_the_same_joints(model, tmp_path):
    """solve on exact synthetic input -> npz and json -> load -> model(betas, pose, transl) gives its joints."""
    from pliks_ref import estimate_rotations, solve
    from pliks_ref.camera import backproject
    from pliks_ref.synth import make_scenes

    s = make_scenes(model, 2, seed=0, preset="narrow")
    d = s.verts[..., 2:] - s.joints[:, None, 0, 2:]
    R0 = estimate_rotations(model, backproject(torch.cat([s.uv, d], -1), s.K_crop, 7.0), s.betas)
    fit = solve(model, s.uv, s.K_crop, R0, iters=2)
    for suffix in (".npz", ".json"):
        p = load_params(save_params(tmp_path / f"fit{suffix}", fit, model, K=s.K_crop))
        assert p["kid"] is False and p["K"].shape == (2, 3, 3)
        t = {k: torch.from_numpy(p[k]) for k in ("betas", "pose", "transl")}
        np.testing.assert_allclose(model(**t).joints.numpy(), fit.joints.numpy(), rtol=0, atol=1e-9)
        pose = torch.cat([torch.from_numpy(p["global_orient"])[:, None],
                          torch.from_numpy(p["body_pose"]).reshape(2, 23, 3)], 1)
        np.testing.assert_allclose(model(betas=t["betas"], pose=pose, transl=t["transl"]).joints.numpy(),
                                   fit.joints.numpy(), rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------------------- BVH
def _axis_rotation(axis: str, deg: float) -> np.ndarray:
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def parse_bvh(text: str) -> tuple[list[dict], np.ndarray, float]:
    """``(joints, motion [frames, channels], frame_time)``; each joint ``{name, parent, offset, channels}``."""
    tok, i, joints = text.split(), 0, []

    def expect(word):
        nonlocal i
        assert tok[i] == word, (tok[i], word)
        i += 1

    def node(parent):
        nonlocal i
        kind, name = tok[i], tok[i + 1]
        i += 2
        expect("{")
        expect("OFFSET")
        offset = np.array([float(x) for x in tok[i:i + 3]])
        i += 3
        if kind == "End":  # End Site: an offset, no channels
            expect("}")
            return
        expect("CHANNELS")
        n = int(tok[i])
        channels = tok[i + 1:i + 1 + n]
        i += 1 + n
        joints.append({"name": name, "parent": parent, "offset": offset, "channels": channels})
        me = len(joints) - 1
        while tok[i] != "}":
            assert tok[i] in ("JOINT", "End")
            node(me)
        expect("}")

    expect("HIERARCHY")
    assert tok[i] == "ROOT"
    node(-1)
    expect("MOTION")
    expect("Frames:")
    frames = int(tok[i])
    i += 1
    expect("Frame")
    expect("Time:")
    dt = float(tok[i])
    values = np.array([float(x) for x in tok[i + 1:]])
    return joints, values.reshape(frames, -1), dt


def bvh_positions(joints: list[dict], motion: np.ndarray) -> np.ndarray:
    """``[frames, J, 3]`` world joint positions: local = [R_c1 R_c2 R_c3 | offset + position channels]."""
    out = np.zeros((motion.shape[0], len(joints), 3))
    for f, row in enumerate(motion):
        col, G = 0, []
        for j, jt in enumerate(joints):
            R, p = np.eye(3), jt["offset"].copy()
            for ch in jt["channels"]:
                if ch.endswith("position"):
                    p["XYZ".index(ch[0])] += row[col]
                else:
                    R = R @ _axis_rotation(ch[0], row[col])
                col += 1
            if jt["parent"] >= 0:
                Rp, pp = G[jt["parent"]]
                R, p = Rp @ R, pp + Rp @ p
            G.append((R, p))
            out[f, j] = p
    return out


@pytest.mark.parametrize("frame, order", [("y_up", "ZXY"), ("camera", "XZY")])
def test_bvh_forward_kinematics_gives_the_posed_joints(model, tmp_path, motion, frame, order):
    pose, betas, transl, out = motion
    path = save_bvh(tmp_path / "m.bvh", model, pose, betas, transl, fps=25.0, frame=frame, order=order)
    joints, mot, dt = parse_bvh(path.read_text())
    assert sorted(j["name"] for j in joints) == sorted(JOINT_NAMES) and mot.shape == (4, 6 + 23 * 3)
    assert dt == pytest.approx(0.04) and joints[0]["name"] == "pelvis" and len(joints[0]["channels"]) == 6
    assert all(j["channels"][-3:] == [f"{c}rotation" for c in order] for j in joints)
    got = bvh_positions(joints, mot)
    idx = [JOINT_NAMES.index(j["name"]) for j in joints]
    want = out.joints.numpy()[:, idx] @ (F if frame == "y_up" else np.eye(3)).T
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    names = {j["name"]: j for j in joints}
    assert all(JOINT_NAMES[PARENTS[k]] == joints[names[n]["parent"]]["name"] for k, n in enumerate(JOINT_NAMES)
               if k > 0)


def test_bvh_of_a_temporal_result_uses_its_shape(model, tmp_path, motion):
    pose, betas, transl, out = motion
    res = TemporalResult(pose=pose, R_world=out.T[..., :3, :3], betas=betas.expand(4, -1), transl=transl,
                         verts=out.verts, joints=out.joints, t=out.T[..., :3, 3], residuals=torch.zeros(4, 1),
                         beta=betas)
    joints, mot, _ = parse_bvh(save_bvh(tmp_path / "r.bvh", model, res).read_text())
    idx = [JOINT_NAMES.index(j["name"]) for j in joints]
    np.testing.assert_allclose(bvh_positions(joints, mot), out.joints.numpy()[:, idx] @ F.T, rtol=0, atol=1e-6)


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_matrix_to_euler_inverts_the_composition_also_at_gimbal_lock(order):
    rng = np.random.default_rng(0)
    angles = np.concatenate([rng.uniform(-170, 170, (20, 3)), [[30, 90, -40], [-60, -90, 10], [0, 0, 0]]])
    R = np.stack([_axis_rotation(order[0], a) @ _axis_rotation(order[1], b) @ _axis_rotation(order[2], c)
                  for a, b, c in angles])
    e = np.degrees(matrix_to_euler(R, order))
    back = np.stack([_axis_rotation(order[0], a) @ _axis_rotation(order[1], b) @ _axis_rotation(order[2], c)
                     for a, b, c in e])
    np.testing.assert_allclose(back, R, atol=1e-12)


# ---------------------------------------------------------------------------------------------- animated GLB
_NP = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
_WIDTH = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def read_glb(data: bytes) -> tuple[dict, bytes]:
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert (magic, version, length) == (0x46546C67, 2, len(data)) and length % 4 == 0
    n_js, t_js = struct.unpack_from("<II", data, 12)
    assert t_js == 0x4E4F534A and n_js % 4 == 0
    gltf = json.loads(data[20:20 + n_js])
    n_bin, t_bin = struct.unpack_from("<II", data, 20 + n_js)
    assert t_bin == 0x004E4942 and n_bin % 4 == 0 and 28 + n_js + n_bin == length
    return gltf, data[28 + n_js:28 + n_js + n_bin]


def accessor(gltf: dict, bin_: bytes, i: int) -> np.ndarray:
    """Accessor ``i`` as ``[count, width]``, checking its byte range fits its view and the view fits the buffer."""
    a = gltf["accessors"][i]
    v = gltf["bufferViews"][a["bufferView"]]
    dt, width = np.dtype(_NP[a["componentType"]]), _WIDTH[a["type"]]
    start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
    nbytes = a["count"] * width * dt.itemsize
    assert start % 4 == 0 and start % dt.itemsize == 0 and "byteStride" not in v
    assert a.get("byteOffset", 0) + nbytes <= v["byteLength"]
    assert v["byteOffset"] + v["byteLength"] <= gltf["buffers"][0]["byteLength"] <= len(bin_)
    return np.frombuffer(bin_, dt, a["count"] * width, start).reshape(a["count"], width)


def _quat_matrix(q):
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_animated_glb_structure_and_sampled_motion(model, tmp_path, motion):
    pose, betas, transl, out = motion
    path = save_animated_glb(tmp_path / "m.glb", model, pose, betas, transl, fps=30.0)
    gltf, bin_ = read_glb(path.read_bytes())
    assert gltf["asset"]["version"] == "2.0" and len(gltf["skins"]) == 1 and len(gltf["skins"][0]["joints"]) == 24
    prim = gltf["meshes"][0]["primitives"][0]
    pos = accessor(gltf, bin_, prim["attributes"]["POSITION"])
    a = gltf["accessors"][prim["attributes"]["POSITION"]]
    assert pos.shape == (model.num_verts, 3) and a["min"] == pos.min(0).tolist() and a["max"] == pos.max(0).tolist()
    np.testing.assert_allclose(np.linalg.norm(accessor(gltf, bin_, prim["attributes"]["NORMAL"]), axis=1), 1, atol=1e-5)
    faces = accessor(gltf, bin_, prim["indices"]).reshape(-1, 3)
    np.testing.assert_array_equal(faces, model.faces.numpy())
    jnt = accessor(gltf, bin_, prim["attributes"]["JOINTS_0"]).astype(int)
    wgt = accessor(gltf, bin_, prim["attributes"]["WEIGHTS_0"]).astype(np.float64)
    np.testing.assert_allclose(wgt.sum(1), 1, atol=1e-6)
    ibm = accessor(gltf, bin_, gltf["skins"][0]["inverseBindMatrices"]).reshape(24, 4, 4).transpose(0, 2, 1)
    anim = gltf["animations"][0]
    assert len(anim["channels"]) == 25
    nodes, joint_nodes = gltf["nodes"], gltf["skins"][0]["joints"]
    par = {c: p for p, n in enumerate(nodes) for c in n.get("children", [])}
    tracks = {}
    for ch in anim["channels"]:
        s = anim["samplers"][ch["sampler"]]
        times, vals = accessor(gltf, bin_, s["input"]), accessor(gltf, bin_, s["output"])
        assert s["interpolation"] == "LINEAR" and len(times) == len(vals) == 4
        np.testing.assert_allclose(times[:, 0], np.arange(4) / 30, atol=1e-7)
        tracks[(ch["target"]["node"], ch["target"]["path"])] = vals.astype(np.float64)
    verts = out.verts.numpy() @ F.T
    few = np.flatnonzero((model.weights.numpy() > 0).sum(1) <= 4)[::50]
    for k in range(4):
        G, todo = {}, list(gltf["scenes"][0]["nodes"])
        while todo:  # parents before children, from the scene's root nodes
            n = todo.pop(0)
            L = np.eye(4)
            L[:3, 3] = tracks[(n, "translation")][k] if (n, "translation") in tracks else nodes[n].get(
                "translation", [0, 0, 0])
            if (n, "rotation") in tracks:
                L[:3, :3] = _quat_matrix(tracks[(n, "rotation")][k])
            G[n] = G[par[n]] @ L if n in par else L
            todo = nodes[n].get("children", []) + todo
        got = np.stack([G[n][:3, 3] for n in joint_nodes])
        np.testing.assert_allclose(got, out.joints[k].numpy() @ F.T, rtol=0, atol=1e-5)
        skin = np.stack([G[n] @ ibm[j] for j, n in enumerate(joint_nodes)])  # [24, 4, 4]
        vh = np.concatenate([pos[few].astype(np.float64), np.ones((len(few), 1))], 1)
        v = np.einsum("vi,vixy,vy->vx", wgt[few], skin[jnt[few]], vh)[:, :3]
        np.testing.assert_allclose(v, verts[k, few], rtol=0, atol=1e-5)
    m = trimesh.load(path, process=False, force="mesh")
    assert m.vertices.shape == (model.num_verts, 3)


# ---------------------------------------------------------------------------------------------- bad input
def test_bad_input_names_the_argument(model, tmp_path, motion):
    pose, betas, transl, out = motion
    v, f = out.verts[0], model.faces
    cases = [
        (lambda: save_mesh(tmp_path / "a.stl", v, f), "path"),
        (lambda: save_mesh(tmp_path / "a.ply", v[:, :2], f), r"verts must have shape \[N, 3\]"),
        (lambda: save_mesh(tmp_path / "a.ply", v, f[:, :2]), r"faces .*\[F, 3\]"),
        (lambda: save_mesh(tmp_path / "a.ply", v, f, colors=np.zeros((3, 3))), r"colors must have shape \[6890, 3\]"),
        (lambda: save_mesh(tmp_path / "a.ply", v, f, values=np.zeros(3), segments=model.segments), "at most one"),
        (lambda: save_mesh(tmp_path / "a.ply", v, f, frame="z_up"), "frame"),
        (lambda: save_params(tmp_path / "a.txt", {}), "path"),
        (lambda: save_params(tmp_path / "a.npz", {"pose": pose[:, :23], "betas": betas, "transl": transl}),
         r"pose must have shape \[B, 24, 3\]"),
        (lambda: save_params(tmp_path / "a.npz", {"pose": pose, "betas": betas[None], "transl": transl}),
         r"betas must have shape \[4, nb\]"),
        (lambda: save_params(tmp_path / "a.npz", {"pose": pose, "betas": betas.expand(4, -1), "transl": transl,
                                                  "joints": out.joints}, extra={"pose": 1}), "reserved key 'pose'"),
        (lambda: save_bvh(tmp_path / "a.bvh", model, pose, betas, transl[:2]), r"transl must have shape \[4, 3\]"),
        (lambda: save_bvh(tmp_path / "a.bvh", model, pose, betas[:3], transl), r"betas must have shape \[10\]"),
        (lambda: save_bvh(tmp_path / "a.bvh", model, pose, torch.randn(4, 10), transl), "identical rows"),
        (lambda: save_bvh(tmp_path / "a.bvh", model, pose, betas, transl, order="XYX"), "order"),
        (lambda: save_animated_glb(tmp_path / "a.glb", model, pose[0], betas, transl), r"pose must have shape \[T"),
        (lambda: body_mesh(model, out, 7), "index"),
    ]
    for call, match in cases:
        with pytest.raises(ValueError, match=match):
            call()
