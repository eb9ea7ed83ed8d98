"""Smoke and correctness tests of the paper experiments (pliks_ref.experiments) and the iterative baseline."""
import json

import pytest
import torch

from pliks_ref.experiments.iterative_fit import fit_iterative, init_translation
from pliks_ref.camera import project
from pliks_ref.experiments import NAMES, get
from pliks_ref.experiments import regulariser, table2
from pliks_ref.experiments.__main__ import main
from pliks_ref.experiments.common import gt_uvd, lift_uvd, markdown_table
from pliks_ref.metrics import mpjpe
from pliks_ref.synth import make_scenes


def test_lift_at_true_depth_is_exact(open_model64):
    s = make_scenes(open_model64, 2, seed=3, preset="wide")
    uv, d = gt_uvd(s.verts, s.joints[:, 0], s.K_crop)
    torch.testing.assert_close(lift_uvd(uv, d, s.K_crop, s.joints[:, 0, 2]), s.verts)
    X7 = lift_uvd(uv, d, s.K_crop, 7.0)  # the paper's weak-perspective lift: depths shifted, pixels kept
    torch.testing.assert_close(project(X7, s.K_crop), uv)


def test_table2_small_meets_loose_bounds(open_model64):
    r = table2.run(n=2, presets=("narrow",), variants=("paper",))
    are, p1, p2, p3 = (table2.get(r, "narrow", m) for m in ("ARE", "PLIKS 1 pass", "PLIKS 2 passes", "PLIKS 3 passes"))
    assert 5 < are < 80 and p1 < 15 and p2 < 0.5 and p3 < 0.01  # paper: 23.0 / 1.3
    assert are > p1 > p2 > p3
    assert "| narrow | paper | ARE |" in r["markdown"]


def test_table2_paper_protocol_lifts_with_the_fixed_camera(open_model64):
    """The paper's lift (Eq. 2's K_f, f = 1000 px on 224) differs from the true-K̂ variant, and the PLIKS rows'
    ARE has no GT betas: its rotations differ from the ARE row's; the K̂ variant keeps the ARE row's."""
    from pliks_ref.camera import fixed_intrinsics

    K = fixed_intrinsics(224, batch=2)
    assert K.shape == (2, 3, 3) and K[0, 0, 0] == 1000 and K[0, 0, 2] == 112 and K.dtype == torch.float64
    assert fixed_intrinsics(112)[0, 0] == 500  # the same field of view at any crop size
    for bad in (0, 22.5, True):
        with pytest.raises(ValueError, match="size"):
            fixed_intrinsics(bad)
    r = table2.run(n=2, presets=("narrow",), variants=("paper", "K̂, 7 m"), passes=1)
    rot = {(x["are_input"], x["method"]): x["are_rot_deg"] for x in r["rows"]}
    assert rot[("paper", "ARE")] != rot[("K̂, 7 m", "ARE")]  # a different lift
    assert rot[("paper", "PLIKS 1 pass")] != rot[("paper", "ARE")]  # initialised by ARE without GT betas
    assert rot[("K̂, 7 m", "PLIKS 1 pass")] == rot[("K̂, 7 m", "ARE")]


def test_regulariser_trades_shape_for_stability(open_model64):
    r = regulariser.run(n=1, weights=(0.0, 1e5), noise_mm=(20,))
    none, strong = r["rows"][0], r["rows"][1]
    assert strong["mpjpe"] < none["mpjpe"] and strong["beta_norm"] < none["beta_norm"]


def test_init_translation_is_exact_at_the_true_pose(open_model64):
    s = make_scenes(open_model64, 2, seed=4, preset="agora")
    t = init_translation(open_model64, s.uv, s.K_crop, s.pose, s.betas)
    torch.testing.assert_close(t, s.transl, atol=1e-8, rtol=0)


def test_iterative_fit_converges_on_an_easy_case(open_model64):
    s = make_scenes(open_model64, 1, seed=5, preset="narrow", spread=0.2)
    ids = torch.arange(0, open_model64.num_verts, 7)
    pose0 = s.pose + 0.03 * torch.randn(s.pose.shape, generator=torch.Generator().manual_seed(0), dtype=s.pose.dtype)
    start = mpjpe(open_model64(betas=s.betas, pose=pose0, pose_blendshapes=False).joints, s.joints).item()
    r = fit_iterative(open_model64, s.uv[:, ids], s.K_crop, pose0, betas_init=s.betas, method="lbfgs",
                      max_iters=150, vertex_ids=ids, gt_joints=s.joints, record_every=25)
    err = mpjpe(r.joints, s.joints).item()
    assert err < 1.0 < start and r.time_s > 0 and r.history[-1]["mpjpe"] == pytest.approx(err, rel=1e-6)
    with pytest.raises(ValueError, match="method"):
        fit_iterative(open_model64, s.uv, s.K_crop, pose0, method="sgd")


def test_cli_writes_json_and_markdown(open_model64, tmp_path):
    assert main(["table2", "--n", "1", "--out", str(tmp_path), "--no-plot"]) == 0
    data = json.loads((tmp_path / "table2.json").read_text())
    assert data["command"].startswith("python -m pliks_ref.experiments table2") and data["rows"]
    assert "Command:" in (tmp_path / "table2.md").read_text()
    assert set(NAMES) == {"table2", "regulariser", "focal", "constraints", "baselines", "temporal"}
    with pytest.raises(ValueError):
        get("nope")


def test_cli_replot_redraws_from_the_recorded_json(tmp_path):
    """--replot draws NAME.png from DIR/NAME.json (the committed record) without running the experiment."""
    from pathlib import Path

    rec = Path(__file__).resolve().parents[1] / "docs" / "results" / "experiments" / "focal.json"
    (tmp_path / "focal.json").write_text(rec.read_text())
    assert main(["focal", "--replot", "--out", str(tmp_path)]) == 0
    png = (tmp_path / "focal.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["focal.json", "focal.png"]   # nothing else written
    with pytest.raises(SystemExit, match="constraints.json not found"):
        main(["constraints", "--replot", "--out", str(tmp_path)])


def test_markdown_table_formats_numbers():
    md = markdown_table([{"a": 1.23456, "b": float("nan"), "c": 123.4}, {"a": 1e-5, "b": "x", "c": 0.0}])
    assert md.splitlines()[2] == "| 1.23 | – | 123 |" and md.splitlines()[3] == "| 1e-05 | x | 0 |"


def test_smplfitter_export_round_trips(open_model64, tmp_path):
    from pliks_ref import BodyModel
    from pliks_ref.experiments.baselines import export_for_smplfitter

    d = export_for_smplfitter(open_model64, tmp_path)
    assert (d / "kid_template.npy").exists()
    m = BodyModel.load(d / "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl", dtype=torch.float64)
    torch.testing.assert_close(m.v_template, open_model64.v_template)
    assert float(m.posedirs.abs().max()) == 0.0  # the simplified model


def test_temporal_study_smooths_without_costing_accuracy():
    """A tiny temporal study: a smoothing weight removes most of per-frame PLIKS's jitter at no MPJPE cost, and the
    one shared shape is no worse than the per-frame ones (the prior dominates both here)."""
    from pliks_ref.experiments import temporal

    r = temporal.run(n=1, T=20, noise_px=(2.0,), lambdas=(0.0, 1e5), cameras=("fixed",))
    rows = {x["method"]: x for x in r["rows"]}
    pf, smooth = rows["per-frame"], rows["temporal λ = 100000"]
    assert smooth["accel"] < 0.5 * pf["accel"] and smooth["mpjpe"] < pf["mpjpe"]
    assert rows["temporal λ = 0"]["shape_mm"] < pf["shape_mm"] + 1.0
    assert "| fixed | 2 | per-frame |" in r["markdown"] and r["headline"][0]["best"] == "temporal λ = 100000"
