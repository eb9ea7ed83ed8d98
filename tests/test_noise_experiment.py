"""Tests of the noisy-input Table 2 experiment (pliks_ref.experiments.noise): rows, seeding, the exact-input limit,
the network-residual resampler and the CLI's ``table2 --noise``."""
from __future__ import annotations

import json

import pytest
import torch

from pliks_ref.camera import fixed_intrinsics
from pliks_ref.experiments import EXTRA, NAMES, get, noise, table2
from pliks_ref.experiments.__main__ import main
from pliks_ref.experiments.common import are_init, load_model
from pliks_ref.metrics import mpjpe
from pliks_ref.pliks import solve
from pliks_ref.synth import make_scenes

SMALL = dict(n=2, presets=("narrow",), sigmas=(0.0, 1.0), network=False, passes=1)


def _strip(rows):
    """Rows without the wall-clock column (the only field allowed to differ between two runs), NaN as a string."""
    return [{k: ("nan" if v != v else v) for k, v in r.items() if k != "s_per_fit"} for r in rows]


@pytest.fixture(scope="module")
def small():
    return noise.run(**SMALL)


def test_registered_but_not_in_all():
    assert "noise" in EXTRA and "noise" not in NAMES
    assert get("noise") is noise


def test_rows_and_keys(small):
    solvers = noise.available_solvers()
    rows = small["rows"]
    # the oracle row, then per sigma: ARE, ARE (template) and one row per solver preset
    assert len(rows) == 1 + len(SMALL["sigmas"]) * (2 + len(solvers))
    assert rows[0]["method"] == "zero-pose oracle"
    need = {"set", "noise", "method", "passes", "mpjpe", "pa_mpjpe", "depth_ratio", "s_per_fit", "failed"}
    assert all(need <= set(r) for r in rows)
    assert {r["noise"] for r in rows} == {"–", "0", "1"}
    assert {r["method"] for r in rows} == {"zero-pose oracle", "ARE", "ARE (template)"} | set(solvers)
    for r in rows:
        if r["method"] in solvers:
            assert r["failed"] == 0 and r["depth_ratio"] > 0
    assert "| narrow | 1 | ARE |" in small["markdown"]


def test_noise_is_seeded(small):
    assert _strip(noise.run(**SMALL)["rows"]) == _strip(small["rows"])
    a, b = noise.iid_noise(2, 5, 7), noise.iid_noise(2, 5, 7)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert not torch.equal(a[0], noise.iid_noise(2, 5, 8)[0])


def test_sigma_zero_reproduces_exact_input(small):
    """sigma = 0: ARE as Table 2's paper variant, bit for bit; PLIKS as the solver on the exact pixels from ARE."""
    ref = table2.run(n=2, presets=("narrow",), passes=1, variants=("paper",))
    assert noise.get(small, "narrow", 0.0, "ARE") == table2.get(ref, "narrow", "ARE")
    model = load_model()
    s = make_scenes(model, 2, seed=0, preset="narrow")
    R0 = are_init(model, s.verts, s.joints[:, 0], s.K_crop, None, 7.0, 2.0,
                  fixed_intrinsics(s.crop_size, batch=2, dtype=s.K_crop.dtype))
    r = solve(model, s.uv, s.K_crop, R0, check_front=False, **noise.available_solvers()["PLIKS dlt"])
    assert noise.get(small, "narrow", 0.0, "PLIKS dlt", passes=1) == mpjpe(r.joints, s.joints).mean().item()
    assert noise.get(small, "narrow", 0.0, "PLIKS dlt", "depth_ratio") == pytest.approx(1.0, abs=0.01)
    # and the noise does act: sigma = 1 moves ARE's error
    assert noise.get(small, "narrow", 1.0, "ARE") != noise.get(small, "narrow", 0.0, "ARE")


def test_resampler_keeps_shape_and_is_deterministic():
    g = torch.Generator().manual_seed(0)
    pool = dict(uv=torch.randn(5, 30, 2, generator=g, dtype=torch.float64),
                d=torch.randn(5, 30, generator=g, dtype=torch.float64), size=128)
    imap = torch.randint(30, (100,), generator=g)
    e_uv, e_d, pick = noise.resample_fields(pool, 3, 11, imap, 1.75)
    assert e_uv.shape == (3, 100, 2) and e_d.shape == (3, 100) and pick.shape == (3,)
    assert len(set(pick.tolist())) == 3  # without replacement when the pool is large enough
    torch.testing.assert_close(e_uv, pool["uv"][pick][:, imap] * 1.75, rtol=0, atol=0)
    torch.testing.assert_close(e_d, pool["d"][pick][:, imap], rtol=0, atol=0)
    again = noise.resample_fields(pool, 3, 11, imap, 1.75)
    assert torch.equal(again[0], e_uv) and torch.equal(again[2], pick)
    many = noise.resample_fields(pool, 8, 11, imap, 1.0)  # more fields than crops: with replacement
    assert many[0].shape == (8, 100, 2) and int(many[2].max()) < 5


def test_nearest_map_and_field_stats():
    model = load_model()
    ids = torch.arange(0, model.num_verts, 7)
    imap = noise.nearest_map(model, ids)
    assert imap.shape == (model.num_verts,)
    assert torch.equal(imap[ids], torch.arange(len(ids)))  # a network vertex maps to itself
    seg = model.segments
    iid = noise.field_stats(torch.randn(4, model.num_verts, 2, generator=torch.Generator().manual_seed(1),
                                        dtype=torch.float64), seg)
    assert iid["rms_px"] == pytest.approx(1.0, rel=0.05) and iid["ratio"] == pytest.approx(1.0, abs=0.25)
    s = torch.randn(4, 24, 2, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    st = noise.field_stats(s[:, seg], seg)  # one shift per segment: fully correlated
    assert st["seg_mean_rms_px"] == pytest.approx(float(s.pow(2).mean().sqrt()), rel=1e-12)
    assert st["ratio"] > 8


def test_cli_table2_noise_writes_noise_outputs(tmp_path, monkeypatch):
    real = noise.run
    monkeypatch.setattr(noise, "run", lambda **kw: real(**(SMALL | {"seed": kw.get("seed", 0)})))
    assert main(["table2", "--noise", "--seed", "0", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "noise.json").read_text())
    assert data["command"] == "python -m pliks_ref.experiments table2 --noise --seed 0 --out " + str(tmp_path)
    assert (tmp_path / "noise.png").stat().st_size > 0 and (tmp_path / "noise.md").exists()
    with pytest.raises(SystemExit):
        main(["focal", "--noise"])


def test_network_pool_residuals(tmp_path, monkeypatch):
    """Two held-out crops through the shipped network: finite, non-zero residual fields on its vertices."""
    monkeypatch.setenv("PLIKS_CACHE", str(tmp_path))
    pool = noise.network_pool("narrow", 2)
    m = pool["vertex_ids"].shape[0]
    assert pool["uv"].shape == (2, m, 2) and pool["d"].shape == (2, m) and pool["size"] == 128
    assert torch.isfinite(pool["uv"]).all() and 0.1 < float(pool["uv"].pow(2).mean().sqrt()) < 50
    assert (tmp_path / "data").is_dir()  # rendered into the given cache, not the user's
