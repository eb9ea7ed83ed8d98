"""Property tests of the committed open SMPL-format body model (data_samples/open_body_model.npz).

numpy only (plus scipy for connected components); the build itself (tools/build_open_body_model.py)
is not run here.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse
import scipy.sparse.csgraph

from pliks_ref import skeleton

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "data_samples" / "open_body_model.npz"
CARD = ROOT / "data_samples" / "MODEL_CARD.md"
FIGURES = ROOT / "data_samples" / "model_card_figures.json"
CARD_WRITER = ROOT / "tools" / "write_model_card.py"

N, F = 6890, 13776
JOINT_NAMES, PARENTS = list(skeleton.JOINT_NAMES), list(skeleton.PARENTS)
SWAP = list(skeleton.MIRROR_JOINTS)
J = {n: i for i, n in enumerate(JOINT_NAMES)}
FLIP = np.array([-1.0, 1.0, 1.0], np.float32)


@pytest.fixture(scope="module")
def m():
    with np.load(MODEL, allow_pickle=False) as d:
        return {k: d[k] for k in d.files}


def height(v):
    return float(v[:, 1].max() - v[:, 1].min())


def test_sha256_matches_card():
    lines = re.findall(r"^sha256: ([0-9a-f]{64})$", CARD.read_text(), flags=re.M)
    assert len(lines) == 1
    assert hashlib.sha256(MODEL.read_bytes()).hexdigest() == lines[0]


def test_card_is_rendered_by_the_build():
    """The card is tools/model_card_template.md filled with the build's figures (never edited by hand)."""
    figures = json.loads(FIGURES.read_text())
    assert figures["sha256"] == hashlib.sha256(MODEL.read_bytes()).hexdigest()
    assert figures["file_bytes"] == MODEL.stat().st_size
    spec = importlib.util.spec_from_file_location("write_model_card", CARD_WRITER)
    wmc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(wmc)
    values = wmc.card_values(figures, figures["sha256"], figures["file_bytes"], "data_samples/open_body_model.npz")
    assert wmc.render(wmc.TEMPLATE.read_text(), values) == CARD.read_text()


def test_size():
    assert MODEL.stat().st_size <= 3 * 1024 * 1024


def test_shapes_dtypes(m):
    expect = {
        "v_template": ((N, 3), np.float32), "shapedirs": ((N, 3, 10), np.float32),
        "kid_shapedir": ((N, 3), np.float32), "posedirs": ((N, 3, 207), np.float32),
        "J_regressor": ((24, N), np.float32), "weights": ((N, 24), np.float32),
        "kintree_table": ((2, 24), np.int64), "f": ((F, 3), np.int32), "mirror_index": ((N,), np.int64),
        "joint_names": ((24,), None),
    }
    for k, (shape, dt) in expect.items():
        assert m[k].shape == shape, k
        if dt is not None:
            assert m[k].dtype == dt, k
    assert m["joint_names"].dtype.kind == "U"
    for k, v in m.items():
        assert v.dtype.kind in "fiuU", k
        if v.dtype.kind == "f":
            assert np.all(np.isfinite(v)), k


def test_names_and_parents(m):
    assert list(m["joint_names"]) == JOINT_NAMES
    kt = m["kintree_table"]
    assert kt[0, 0] == 4294967295
    assert list(kt[0, 1:]) == PARENTS[1:]
    assert list(kt[1]) == list(range(24))


def test_mesh_watertight_genus0_single_component(m):
    f = m["f"].astype(np.int64)
    assert f.min() == 0 and f.max() == N - 1 and len(np.unique(f)) == N
    assert np.all((f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2]))
    # directed half-edges: each appears once and its reverse once -> closed, manifold, consistently oriented
    he = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    key = he[:, 0] * N + he[:, 1]
    rkey = he[:, 1] * N + he[:, 0]
    assert len(np.unique(key)) == len(key)
    assert np.array_equal(np.sort(key), np.sort(rkey))
    E = len(key) // 2
    assert N - E + F == 2  # Euler characteristic 2 -> genus 0 for one component
    adj = scipy.sparse.coo_matrix((np.ones(len(he)), (he[:, 0], he[:, 1])), shape=(N, N))
    n_comp, _ = scipy.sparse.csgraph.connected_components(adj, directed=False)
    assert n_comp == 1


def test_faces_oriented_outward_and_not_degenerate(m):
    v = m["v_template"].astype(np.float64)
    t = v[m["f"]]
    cr = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    volume = np.einsum("ij,ij->i", t[:, 0], cr).sum() / 6.0
    assert 0.04 < volume < 0.15  # m^3, positive = outward normals
    assert (np.linalg.norm(cr, axis=1) / 2).min() > 1e-8  # no zero-area triangle (m^2)
    # no sliver: every angle above 1 degree
    ang = []
    for i in range(3):
        a, b = t[:, (i + 1) % 3] - t[:, i], t[:, (i + 2) % 3] - t[:, i]
        ang.append(np.arccos(np.clip(np.einsum("ij,ij->i", a, b) /
                                     (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)), -1, 1)))
    assert np.degrees(np.min(ang)) > 1.0


def test_mirror_symmetry(m):
    mi = m["mirror_index"]
    assert np.array_equal(mi[mi], np.arange(N))
    v = m["v_template"]
    assert np.abs(v[mi] * FLIP - v).max() <= 1e-6
    assert np.abs(m["shapedirs"][mi] * FLIP[None, :, None] - m["shapedirs"]).max() <= 1e-6
    assert np.abs(m["kid_shapedir"][mi] * FLIP - m["kid_shapedir"]).max() <= 1e-6
    assert np.abs(m["weights"][mi][:, SWAP] - m["weights"]).max() <= 1e-6
    assert np.abs(m["J_regressor"][SWAP][:, mi] - m["J_regressor"]).max() <= 1e-6
    seam = mi == np.arange(N)
    assert 50 < seam.sum() < 400 and np.all(v[seam, 0] == 0)
    assert np.all(v[~seam, 0] != 0)
    # mirror of a face is a face (reversed)
    fs = {tuple(sorted(t)) for t in m["f"].tolist()}
    assert all(tuple(sorted(mi[t])) in fs for t in m["f"][::97].tolist())


def test_weights(m):
    w = m["weights"]
    assert w.min() >= 0
    assert np.allclose(w.sum(1), 1.0, atol=1e-5)
    seg = np.bincount(w.argmax(1), minlength=24)
    assert np.all(seg > 0), dict(zip(JOINT_NAMES, seg))
    # segments lie around their joints: the head segment is the top of the body, the feet at the bottom
    v = m["v_template"]
    lab = w.argmax(1)
    assert v[lab == J["head"], 1].mean() > v[lab == J["neck"], 1].mean() > v[lab == J["pelvis"], 1].mean()
    assert v[lab == J["left_foot"], 1].mean() < v[lab == J["left_knee"], 1].mean()
    assert v[lab == J["left_hand"], 0].mean() > 0.5 and v[lab == J["right_hand"], 0].mean() < -0.5


def test_regressor(m):
    R = m["J_regressor"]
    assert R.min() >= 0
    assert np.allclose(R.sum(1), 1.0, atol=1e-5)
    nnz = (R > 0).sum(1)
    assert nnz.min() >= 1 and nnz.max() <= 200  # sparse content
    Jt = R @ m["v_template"]
    # each joint is inside the body's bounding box and near its own segment
    lab = m["weights"].argmax(1)
    for j in range(24):
        d = np.linalg.norm(m["v_template"][lab == j] - Jt[j], axis=1).min()
        assert d < 0.12, (JOINT_NAMES[j], d)


def test_joints_axes_and_tpose(m):
    Jt = m["J_regressor"] @ m["v_template"]
    p = J
    assert abs(Jt[p["pelvis"]]).max() < 0.05  # pelvis near the origin
    # Y up: head above neck above pelvis; legs down
    assert Jt[p["head"], 1] > Jt[p["neck"], 1] > Jt[p["spine3"], 1] > Jt[p["pelvis"], 1] + 0.2
    for s in ("left", "right"):
        assert Jt[p[f"{s}_ankle"], 1] < Jt[p[f"{s}_knee"], 1] - 0.3 < Jt[p[f"{s}_hip"], 1] - 0.6
        # straight legs: ankle under the hip (within 6 cm laterally)
        assert abs(Jt[p[f"{s}_ankle"], 0] - Jt[p[f"{s}_hip"], 0]) < 0.06
        # T-pose: wrist and elbow at shoulder height, arm outstretched along X
        for k in ("elbow", "wrist", "hand"):
            assert abs(Jt[p[f"{s}_{k}"], 1] - Jt[p[f"{s}_shoulder"], 1]) < 0.05, (s, k)
        arm = Jt[p[f"{s}_wrist"]] - Jt[p[f"{s}_shoulder"]]
        assert abs(arm[0]) > 0.4 and np.hypot(arm[1], arm[2]) < 0.15 * abs(arm[0])
    # +X is the model's left
    assert Jt[p["left_hip"], 0] > 0 > Jt[p["right_hip"], 0]
    assert Jt[p["left_wrist"], 0] > 0.5 and Jt[p["right_wrist"], 0] < -0.5
    # +Z forward: toes ahead of ankles, nose ahead of the head joint
    assert Jt[p["left_foot"], 2] > Jt[p["left_ankle"], 2] + 0.05
    v = m["v_template"]
    face = v[(v[:, 1] > Jt[p["head"], 1]) & (np.abs(v[:, 0]) < 0.02)]
    assert face[:, 2].max() > Jt[p["head"], 2] + 0.07
    assert face[:, 2].max() > -face[:, 2].min()  # nose further forward than the back of the head
    # T-pose arm span (finger tip to finger tip) is about the body height
    span = v[:, 0].max() - v[:, 0].min()
    assert 0.85 < span / height(v) < 1.15


def test_metres_height(m):
    h = height(m["v_template"])
    assert 1.60 < h < 1.80  # the mean adult of a realistic (mixed-sex) population
    assert m["v_template"][:, 1].min() < -0.7  # feet about 0.8-1 m below the pelvis


def test_betas_unit_scale(m):
    sd = m["shapedirs"].astype(np.float64).reshape(-1, 10)
    norms = np.linalg.norm(sd, axis=0)
    assert np.all(np.diff(norms) <= 1e-6)  # ordered by variance
    G = sd.T @ sd
    assert np.allclose(G - np.diag(np.diag(G)), 0, atol=1e-4 * norms[0] ** 2)  # orthogonal
    # a realistic adult population (SMPL-like): the stature component (the beta that changes the height
    # most) moves it by 4-15 cm per unit (one SD; real adults: ~7 cm within a sex, ~9.5 cm pooled)
    v = m["v_template"].astype(np.float64)
    h0 = height(v)
    dh = np.array([(height(v + m["shapedirs"][:, :, k]) - height(v - m["shapedirs"][:, :, k])) / 2
                   for k in range(10)])
    k = int(np.argmax(np.abs(dh)))
    assert 0.04 < abs(height(v + m["shapedirs"][:, :, k]) - h0) < 0.15, dh
    assert 0.04 < abs(height(v - m["shapedirs"][:, :, k]) - h0) < 0.15, dh
    assert dh[k] > 0  # sign convention: +beta grows the body
    assert np.abs(dh[9]) < 0.5 * abs(dh[k])
    # no single beta at +-2 leaves the range of adult statures
    for j in range(10):
        for t in (-2.0, 2.0):
            assert 1.35 < height(v + t * m["shapedirs"][:, :, j]) < 2.05, (j, t)
    # beta ~ N(0, I) gives a plausible adult population
    rng = np.random.default_rng(0)
    sd = m["shapedirs"].astype(np.float64)
    hs = np.array([height(v + sd @ rng.normal(size=10)) for _ in range(200)])
    assert 1.60 < hs.mean() < 1.80 and 0.05 < hs.std() < 0.15, (hs.mean(), hs.std())
    assert np.all((hs > 1.30) & (hs < 2.10)), (hs.min(), hs.max())


def test_kid_direction(m):
    v = m["v_template"].astype(np.float64)
    kid = v + m["kid_shapedir"]
    half = v + 0.5 * m["kid_shapedir"]
    assert 0.9 < height(kid) < 1.4  # a ~7 year old
    assert height(kid) < height(half) < height(v)
    R = m["J_regressor"].astype(np.float64)
    Jk = R @ kid
    assert abs(Jk[J["pelvis"]]).max() < 0.05  # same pelvis convention
    assert abs(Jk[J["left_wrist"], 1] - Jk[J["left_shoulder"], 1]) < 0.05  # same T-pose


def test_posedirs_zero(m):
    assert not np.any(m["posedirs"])


def test_repr_names_the_file_not_its_directory(tmp_path):
    """``repr(model)`` shows the model file's name; the absolute path (the machine's layout) stays out of it."""
    import shutil

    from pliks_ref.body_model import DEFAULT_MODEL_PATH, BodyModel

    copy = tmp_path / "deep" / "dir" / "my_model.npz"
    copy.parent.mkdir(parents=True)
    shutil.copy(DEFAULT_MODEL_PATH, copy)
    m = BodyModel.load(copy)
    text = repr(m)
    assert "source='my_model.npz'" in text
    assert str(tmp_path) not in text and str(copy.parent) not in text
    assert m.source == str(copy)  # the full path is kept for error messages
    assert "source='open_body_model.npz'" in repr(BodyModel.load())
