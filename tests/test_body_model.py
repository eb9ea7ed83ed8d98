import os
import pickle
import sys
import types

import numpy as np
import pytest
import scipy.sparse
import torch

from pliks_ref import BodyModel
from pliks_ref.smpl_io import ModelFileError, UnsafePickleError, load_smpl_arrays


def _inputs(B, dtype=torch.float64, seed=0, nb=10):
    g = torch.Generator().manual_seed(seed)
    return (torch.randn(B, nb, generator=g, dtype=torch.float64).to(dtype),
            (0.5 * torch.randn(B, 24, 3, generator=g, dtype=torch.float64)).to(dtype),
            torch.randn(B, 3, generator=g, dtype=torch.float64).to(dtype))


# ----------------------------------------------------------------------------- file formats
def test_npz_round_trip(toy_arrays, toy64, tmp_path):
    p = tmp_path / "m.npz"
    np.savez(p, **toy_arrays)
    m = BodyModel.load(p, dtype=torch.float64)
    b, th, t = _inputs(2)
    torch.testing.assert_close(m(b, th, t).verts, toy64(b, th, t).verts, atol=1e-12, rtol=0)


def test_plain_pickle_round_trip(toy64, tmp_path):
    p = tmp_path / "m.pkl"
    toy64.save_smpl_pkl(p)
    m = BodyModel.load(p, dtype=torch.float64)
    b, th, t = _inputs(2)
    torch.testing.assert_close(m(b, th, t).verts, toy64(b, th, t).verts, atol=1e-12, rtol=0)


def _fake_chumpy_module():
    mod = types.ModuleType("chumpy.ch")

    class Ch:  # mimics a terminal chumpy array: its pickled state holds the data under 'x'
        def __init__(self, x):
            self.x = np.asarray(x)
            self._dirty_vars = set()
            self._parents = {}

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    mod.Ch = Ch
    pkg = types.ModuleType("chumpy")
    pkg.ch = mod
    return pkg, mod, Ch


@pytest.mark.parametrize("protocol", [0, 2, 4])
def test_official_style_pickle_with_chumpy_and_sparse(toy_arrays, toy64, tmp_path, protocol):
    """An SMPL v1.0/1.1-style pkl (chumpy shapedirs, scipy.sparse J_regressor) loads without chumpy."""
    pkg, mod, Ch = _fake_chumpy_module()
    sys.modules["chumpy"], sys.modules["chumpy.ch"] = pkg, mod
    try:
        d = dict(toy_arrays)
        d["shapedirs"] = Ch(toy_arrays["shapedirs"])
        d["J_regressor"] = scipy.sparse.csc_matrix(toy_arrays["J_regressor"])
        d["bs_style"], d["bs_type"] = "lbs", "lrotmin"
        p = tmp_path / "smpl_like.pkl"
        with open(p, "wb") as fh:
            pickle.dump(d, fh, protocol=protocol)
    finally:
        del sys.modules["chumpy"], sys.modules["chumpy.ch"]
    assert "chumpy" not in sys.modules
    arrays = load_smpl_arrays(p)
    np.testing.assert_array_equal(arrays["shapedirs"], toy_arrays["shapedirs"])
    np.testing.assert_allclose(arrays["J_regressor"], toy_arrays["J_regressor"], atol=0)
    m = BodyModel.load(p, dtype=torch.float64)
    b, th, t = _inputs(1)
    torch.testing.assert_close(m(b, th, t).verts, toy64(b, th, t).verts, atol=1e-12, rtol=0)


def test_csr_and_coo_sparse_are_read(toy_arrays, tmp_path):
    for fmt in ("csr", "coo"):
        d = dict(toy_arrays)
        d["J_regressor"] = getattr(scipy.sparse, f"{fmt}_matrix")(toy_arrays["J_regressor"])
        p = tmp_path / f"{fmt}.pkl"
        with open(p, "wb") as fh:
            pickle.dump(d, fh, protocol=2)
        np.testing.assert_allclose(load_smpl_arrays(p)["J_regressor"], toy_arrays["J_regressor"], atol=0)


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch " + str(_Evil.marker),))


@pytest.mark.parametrize("protocol", [0, 2, 4])
def test_malicious_pickle_is_refused_without_running(tmp_path, protocol):
    marker = tmp_path / "pwned"
    _Evil.marker = marker
    p = tmp_path / "evil.pkl"
    with open(p, "wb") as fh:
        pickle.dump({"v_template": _Evil()}, fh, protocol=protocol)
    with pytest.raises(UnsafePickleError, match="system"):
        BodyModel.load(p)
    assert not marker.exists()


def test_other_dangerous_globals_refused(tmp_path):
    p = tmp_path / "evil2.pkl"
    # GLOBAL builtins.eval, then call it: a hand-written protocol-0 payload
    p.write_bytes(b"cbuiltins\neval\n(S'1+1'\ntR.")
    with pytest.raises(UnsafePickleError, match="builtins.eval"):
        load_smpl_arrays(p)


def test_missing_and_corrupt_files(toy_arrays, tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        BodyModel.load(tmp_path / "nope.pkl")
    bad = tmp_path / "corrupt.pkl"
    bad.write_bytes(b"\x80\x04garbage")
    with pytest.raises(ModelFileError, match="not a readable"):
        BodyModel.load(bad)
    badz = tmp_path / "corrupt.npz"
    badz.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(ModelFileError, match="not a readable"):
        BodyModel.load(badz)
    with pytest.raises(ModelFileError, match="unknown model file type"):
        (tmp_path / "m.obj").write_text("v 0 0 0")
        BodyModel.load(tmp_path / "m.obj")
    d = dict(toy_arrays)
    del d["J_regressor"]
    np.savez(tmp_path / "nokey.npz", **d)
    with pytest.raises(ModelFileError, match="J_regressor"):
        BodyModel.load(tmp_path / "nokey.npz")


@pytest.mark.parametrize("key,value,match", [
    ("v_template", np.zeros((10, 2)), r"'v_template' must be \[N, 3\]"),
    ("shapedirs", np.zeros((576, 3)), r"'shapedirs' must be \[576, 3, L\]"),
    ("posedirs", np.zeros((576, 3, 10)), r"'posedirs' must be \[576, 3, 207\]"),
    ("J_regressor", np.zeros((24, 5)), r"'J_regressor' must be \[24, 576\]"),
    ("weights", np.zeros((576, 23)), r"'weights' must be \[576, 24\]"),
    ("kintree_table", np.zeros((2, 23)), r"'kintree_table' must be \[2, 24\]"),
    ("f", np.full((4, 3), 10_000), r"'f' must be"),
])
def test_malformed_arrays_name_the_key(toy_arrays, key, value, match):
    with pytest.raises(ModelFileError, match=match):
        BodyModel({**toy_arrays, key: value})


def test_nan_in_file_and_wrong_tree(toy_arrays):
    w = toy_arrays["weights"].copy()
    w[3, 2] = np.nan
    with pytest.raises(ModelFileError, match="'weights' contains NaN"):
        BodyModel({**toy_arrays, "weights": w})
    kt = toy_arrays["kintree_table"].copy()
    kt[0, 5] = 3
    with pytest.raises(ModelFileError, match="parents"):
        BodyModel({**toy_arrays, "kintree_table": kt})


# ----------------------------------------------------------------------------- forward inputs
def test_forward_input_errors(toy64):
    b, th, t = _inputs(2)
    with pytest.raises(ValueError, match=r"betas must have shape \[B, 10\]"):
        toy64(betas=torch.zeros(2, 9, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"pose must have shape \[B, 24, 3\]"):
        toy64(pose=torch.zeros(2, 23, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"pose must have shape \[B, 24, 3, 3\]"):
        toy64(pose=torch.zeros(2, 24, 3, 4, dtype=torch.float64))
    with pytest.raises(ValueError, match=r"transl must have shape \[B, 3\]"):
        toy64(transl=torch.zeros(3, dtype=torch.float64))
    with pytest.raises(ValueError, match="batch size 3"):
        toy64(betas=b, pose=torch.zeros(3, 24, 3, dtype=torch.float64))
    with pytest.raises(TypeError, match="dtype torch.float64"):
        toy64(betas=b.float())
    with pytest.raises(ValueError, match="NaN"):
        toy64(pose=torch.full((1, 24, 3), float("nan"), dtype=torch.float64))
    with pytest.raises(TypeError, match="torch.Tensor"):
        toy64(betas=np.zeros((1, 10)))


def test_load_options(toy_arrays):
    with pytest.raises(TypeError, match="dtype"):
        BodyModel(toy_arrays, dtype=torch.float16)
    with pytest.raises(ValueError, match="num_betas"):
        BodyModel(toy_arrays, num_betas=11)
    with pytest.raises(ValueError, match="kid_shapedir"):
        BodyModel(toy_arrays, kid=True)
    m = BodyModel(toy_arrays, num_betas=4)
    assert m.shapedirs.shape == (576, 3, 4) and m(betas=torch.zeros(1, 4)).verts.shape == (1, 576, 3)


def test_kid_direction_is_last_beta(toy_arrays):
    kid = np.random.default_rng(0).normal(0, 0.01, (576, 3))
    m = BodyModel({**toy_arrays, "kid_shapedir": kid}, num_betas=11, dtype=torch.float64)
    assert m.kid and m.shapedirs.shape[-1] == 11
    betas = torch.zeros(1, 11, dtype=torch.float64)
    betas[0, 10] = 1.0
    torch.testing.assert_close(m(betas).verts[0] - m.v_template, torch.as_tensor(kid), atol=1e-12, rtol=0)


def test_attributes(toy64):
    assert toy64.parents[0] == -1 and len(toy64.joint_names) == 24 and toy64.joint_names[0] == "pelvis"
    torch.testing.assert_close(toy64.segments, toy64.weights.argmax(1))
    assert toy64.faces.dtype == torch.long and toy64.segments.dtype == torch.long


# ----------------------------------------------------------------------------- independent implementation
def _smplx_compare(model, tmp_path, B=4, vertex_ids=None):
    smplx = pytest.importorskip("smplx")
    from smplx.vertex_ids import vertex_ids as VID
    p = tmp_path / "exported.pkl"
    model.save_smpl_pkl(p)
    ids = vertex_ids if vertex_ids is not None else VID["smplh"]
    ref = smplx.SMPL(str(p), dtype=torch.float64, num_betas=model.num_betas, vertex_ids=ids)
    b, th, t = _inputs(B, seed=11, nb=model.num_betas)
    ours = model(b, th, t)
    theirs = ref(betas=b, global_orient=th[:, 0], body_pose=th[:, 1:].reshape(B, -1), transl=t)
    err_mm = (ours.verts - theirs.vertices).abs().max().item() * 1000
    assert err_mm < 1e-4, f"vertices differ from smplx by {err_mm:.2e} mm"
    torch.testing.assert_close(ours.joints, theirs.joints[:, :24], atol=1e-7, rtol=0)


def test_smplx_agrees_on_toy_model(toy64, tmp_path):
    VID = pytest.importorskip("smplx.vertex_ids").vertex_ids
    _smplx_compare(toy64, tmp_path, vertex_ids={k: 0 for k in VID["smplh"]})


def test_smplx_agrees_on_open_model(open_model64, tmp_path):
    _smplx_compare(open_model64, tmp_path)


def test_kid_direction_and_negative_weights_are_checked(toy_arrays):
    """A NaN or mis-shaped kid direction and negative skinning weights name the key."""
    with pytest.raises(ModelFileError, match=r"'kid_shapedir' must be \[576, 3\]"):
        BodyModel({**toy_arrays, "kid_shapedir": np.zeros((576, 2))}, num_betas=11)
    kid = np.zeros((576, 3))
    kid[7, 1] = np.nan
    with pytest.raises(ModelFileError, match="'kid_shapedir' contains NaN"):
        BodyModel({**toy_arrays, "kid_shapedir": kid}, num_betas=11)
    w = toy_arrays["weights"].copy()
    w[5, 3] = -0.25
    with pytest.raises(ModelFileError, match=r"non-negative skinning weights, got -0.25 at vertex 5, joint 3"):
        BodyModel({**toy_arrays, "weights": w})
