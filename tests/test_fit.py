"""``python -m pliks_ref fit``: the shipped example inputs of every job, their outputs, and bad input named."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from pliks_ref.__main__ import main
from pliks_ref.export import load_params
from pliks_ref.fit import FitInputError, run
from pliks_ref.fit.inputs import read_input
from pliks_ref.metrics import mpjpe

EXAMPLES = Path(__file__).resolve().parent.parent / "data_samples" / "fit_examples"
TRUTH = np.load(EXAMPLES / "truth.npz")

#: (example, mode, bodies, MPJPE bound in mm: about 1.5x what the shipped examples give, the zero-pose oracle ~200)
CASES = [("frame.npz", "frame", 1, 65.0), ("batch.npz", "batch", 8, 60.0), ("sequence.npz", "sequence", 60, 25.0),
         ("rig.npz", "rig", 1, 6.0), ("coco17.json", "frame", 1, 75.0)]


@pytest.mark.parametrize("name, mode, B, bound", CASES)
def test_fit_runs_on_each_shipped_example(tmp_path, capsys, name, mode, B, bound):
    assert main(["fit", str(EXAMPLES / name), "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(mode) and "reprojection error (RMS over the points, px): median" in printed
    p = load_params(tmp_path / "params.npz")
    assert p["pose"].shape == (B, 24, 3) and p["mode"] == mode
    e = mpjpe(torch.as_tensor(p["joints"]), torch.as_tensor(TRUTH[name.split(".")[0] + "_joints"])).mean()
    assert float(e) < bound, (name, float(e))
    assert float(np.median(p["reprojection_rms_px"])) < 3.0  # px: inputs carry 0.5-1 px noise per coordinate
    assert (tmp_path / "overlay.png").stat().st_size > 10_000
    if mode == "sequence":
        assert (tmp_path / "motion.bvh").read_text().startswith("HIERARCHY") and (tmp_path / "motion.glb").exists()
    else:
        stem = "body_000" if B > 1 else "body"
        assert (tmp_path / f"{stem}.glb").exists() and (tmp_path / f"{stem}.obj").exists()


def test_fit_glb_opens_in_trimesh_upright(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    run(EXAMPLES / "frame.npz", tmp_path, quiet=True, mesh_formats=("glb",))
    mesh = trimesh.load(tmp_path / "body.glb", force="mesh", process=False)
    assert len(mesh.vertices) == 6890
    lo, hi = mesh.bounds
    assert 1.2 < hi[1] - lo[1] < 2.2  # a standing adult's height in metres, y up
    p = load_params(tmp_path / "params.npz")
    torch.testing.assert_close(torch.as_tensor(mesh.vertices).mean(0)[0], torch.as_tensor(p["joints"][0, :, 0]).mean(),
                               rtol=0, atol=0.2)


def test_schema_and_help(capsys):
    assert main(["fit", "--schema"]) == 0
    out = capsys.readouterr().out
    for field in ("uv", "vertex_ids", "keypoints", "K", "image_size", "fov_deg", "R_cam", "sequence"):
        assert field in out


def _write(tmp_path: Path, **fields) -> Path:
    path = tmp_path / "in.json"
    path.write_text(json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in fields.items()}))
    return path


def _kp(n=17):
    g = np.random.default_rng(0)
    return g.uniform(40, 90, (n, 2))


K = [[500.0, 0, 64], [0, 500.0, 64], [0, 0, 1]]

BAD = [
    (dict(keypoints="coco17", K=K), "missing field 'uv'"),
    (dict(uv=_kp(), K=K), "give exactly one of 'vertex_ids'"),
    (dict(uv=_kp(12), keypoints="coco17", K=K), "uv has 12 points but keypoints coco17 17"),
    (dict(uv=_kp()[:, :1], keypoints="coco17", K=K), "uv must be"),
    (dict(uv=[[float("nan"), 1.0]] * 17, keypoints="coco17", K=K), "uv contains NaN or inf"),
    (dict(uv=_kp(), keypoints="coco17"), "the camera: give K, or image_size"),
    (dict(uv=_kp(), keypoints="coco17", K=[[500.0, 0, 64], [0, 500.0, 64], [0, 1, 1]]), "K must be intrinsics"),
    (dict(uv=_kp(), keypoints="coco17", K=K, image_size=[40, 40]), "principal point (64.0, 64.0) lies outside"),
    (dict(uv=_kp() * 20, keypoints="coco17", K=K, image_size=[128, 128]), "far outside the 128x128 image"),
    (dict(uv=_kp(), keypoints="coco17", K=K, w=[1.0] * 16), "w must have shape [17]"),
    (dict(uv=_kp(), keypoints="coco17", K=K, w=[-1.0] * 17), "w must be >= 0"),
    (dict(uv=_kp(), keypoints="coco17", K=K, wrong=1), "unknown field(s) ['wrong']"),
    (dict(uv=_kp(5), vertex_ids=[0, 1, 2, 3, 7000], K=K), "vertex_ids must be distinct vertex indices in [0, 6890)"),
    (dict(uv=_kp(5), vertex_ids=[0, 1, 2, 3, 4], depth=[0.0, 0.1, -8.0, 0.0, 0.0], K=K),
     "points behind the camera: root_depth + depth <= 0 for bodies [0]"),
    (dict(uv=_kp(), keypoints="coco17", K=K, sequence=True), "keypoints are fitted one image at a time"),
    (dict(uv=_kp(5), vertex_ids=[0, 1, 2, 3, 4], K=K, sequence=True), "a sequence needs depth"),
    (dict(uv=[_kp(5).tolist()] * 2, vertex_ids=[0, 1, 2, 3, 4], K=K, R_cam=[np.eye(3).tolist()] * 2), "a rig needs both"),
    (dict(uv=_kp(), keypoints="coco17", K=K, R_init=np.eye(3)[None].repeat(24, 0) * 2), "rotation matrices"),
    (dict(uv=_kp(), keypoints="coco17", K=K, fps=-3), "fps must be in (0, 100000)"),
]


@pytest.mark.parametrize("fields, message", BAD)
def test_bad_input_is_named_before_solving(tmp_path, fields, message):
    with pytest.raises(FitInputError) as e:
        read_input(_write(tmp_path, **fields), 6890)
    assert message in str(e.value)


def test_cli_prints_one_error_line(tmp_path, capsys):
    path = _write(tmp_path, uv=_kp(), keypoints="coco17")
    assert main(["fit", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: the camera: give K") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()  # nothing written


def test_missing_file_and_default_camera(tmp_path, capsys):
    with pytest.raises(FitInputError, match="no such file"):
        read_input(tmp_path / "none.npz", 6890)
    inp = read_input(_write(tmp_path, uv=_kp(), keypoints="coco17", image_size=[128, 96]), 6890)
    assert inp.K[0, 0, 0].item() == pytest.approx(160.0) and "sqrt(W^2 + H^2)" in inp.camera_note
    inp = read_input(_write(tmp_path, uv=_kp(), keypoints="coco17", image_size=[128, 96], fov_deg=90.0), 6890)
    assert inp.K[0, 0, 0].item() == pytest.approx(64.0) and inp.K[0, 1, 2].item() == 48.0
