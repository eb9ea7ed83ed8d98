"""The shipped checkpoint reproduces its recorded ablation metrics (docs/results/training/ablation.json) via eval."""
import json
from pathlib import Path

import pytest
import torch

from pliks_ref.demo.network import CHECKPOINT_PATH

ROOT = Path(__file__).resolve().parent.parent
RECORD = ROOT / "docs" / "results" / "training" / "ablation.json"


@pytest.mark.skipif(not (CHECKPOINT_PATH.exists() and RECORD.exists()), reason="no shipped checkpoint / record")
def test_eval_reproduces_recorded_wide_fov_metrics(tmp_path, monkeypatch):
    from pliks_ref.learn.evaluate import run_eval

    monkeypatch.setenv("PLIKS_CACHE", str(tmp_path))  # render the held-out set afresh, as a user would
    rec = json.loads(RECORD.read_text())
    want = rec["sets"]["wide"]
    got = run_eval(str(CHECKPOINT_PATH), "wide", n=want["n"], seed=want["seed"], progress=False)
    assert (got["w_beta"], got["w_pose"], got["w_joint"], got["flip"]) == \
        (want["w_beta"], want["w_pose"], want["w_joint"], want["flip"])  # the same inference choices
    for mode in ("are", "weak", "fov", "known"):
        for k in ("mpjpe", "pa_mpjpe", "pve", "mrpe"):
            # same code, same seeds: equal up to float round-off across CPUs, far inside the sampling noise
            assert abs(got["modes"][mode][k] - want["modes"][mode][k]) < 0.05 * want["modes"][mode][k + "_se"], \
                (mode, k, got["modes"][mode][k], want["modes"][mode][k])


@pytest.mark.skipif(not CHECKPOINT_PATH.exists(), reason="no shipped checkpoint")
def test_eval_inputs_replace_what_pliks_is_fed(tmp_path, monkeypatch, capsys):
    """``eval --inputs``: from the true pixels (``gt-uv``, 3 passes) PLIKS-known lands far below the network's own
    error, with ARE (its initialisation) unchanged; confidences from the true pixel errors (``oracle-w``) change both
    ARE and PLIKS; the network's pixel error is reported unchanged in every case."""
    from pliks_ref.__main__ import main

    monkeypatch.setenv("PLIKS_CACHE", str(tmp_path))
    res = {}
    for inputs in ("network", "oracle-w", "gt-uv"):
        main(["eval", "--ckpt", str(CHECKPOINT_PATH), "--set", "wide", "--n", "16", "--seed", "10001",
              "--modes", "are,known", "--iters", "3", "--inputs", inputs])
        res[inputs] = json.loads(capsys.readouterr().out)
        assert (res[inputs]["inputs"], res[inputs]["iters"]) == (inputs, 3)
    mpjpe = {i: {m: r["modes"][m]["mpjpe"] for m in ("are", "known")} for i, r in res.items()}
    assert mpjpe["gt-uv"]["are"] == mpjpe["network"]["are"]
    assert mpjpe["gt-uv"]["known"] < 0.75 * mpjpe["network"]["known"], mpjpe  # measured: 71 against 114 mm
    assert mpjpe["oracle-w"]["are"] != mpjpe["network"]["are"]
    assert mpjpe["oracle-w"]["known"] != mpjpe["network"]["known"]
    px = [r["modes"]["pixels"]["median"] for r in res.values()]
    assert max(px) - min(px) < 1e-3 * min(px)  # the network's outputs, whatever ARE / PLIKS are fed


def ship_tool():
    """tools/ship_checkpoint.py as a module (its config check is the one the tests use)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("ship_checkpoint", ROOT / "tools" / "ship_checkpoint.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(not CHECKPOINT_PATH.exists(), reason="no shipped checkpoint")
def test_shipped_checkpoint_is_trained_by_the_small_config():
    """`make train-small` (``train --config small``, started from ``small_base``) is the recipe of the shipped file:
    every config field agrees, and its network is the one :data:`pliks_ref.learn.models.NETWORKS` ``["small"]``
    describes, loaded strictly."""
    from dataclasses import asdict

    from pliks_ref.learn.evaluate import load_checkpoint
    from pliks_ref.learn.models import NETWORKS
    from pliks_ref.learn.train import CONFIGS

    ck = torch.load(CHECKPOINT_PATH, map_location="cpu", weights_only=True)
    assert ck["config"]["name"] == "small" and ck["config"]["init_from"] == "runs/small_base/model.pt"
    got = json.loads(json.dumps(ship_tool().renamed_config(ck["config"], "small")))  # raises on any other field
    assert got == json.loads(json.dumps(asdict(CONFIGS["small"])))
    net = json.loads(json.dumps(NETWORKS["small"]))
    assert {k: got[k] for k in ("backbone", "image_size", "per_segment")} == \
        {k: net.pop(k) for k in ("backbone", "image_size", "per_segment")}
    assert got["backbone_kw"] == net
    load_checkpoint(CHECKPOINT_PATH)  # load_state_dict(strict=True) inside


def test_ship_checkpoint_renames_only_an_equal_config():
    """tools/ship_checkpoint.py --config-name: a run launched as another config plus overrides may be recorded under
    the CONFIGS name it equals, and under no other."""
    from dataclasses import asdict, replace

    from pliks_ref.learn.train import CONFIGS

    ship = ship_tool()
    run = asdict(replace(CONFIGS["small"], name="my_run"))  # what `train --config small_base --set ...` could record
    assert ship.renamed_config(run, "small") == dict(run, name="small")
    with pytest.raises(ValueError, match=r"differs from CONFIGS\['small'\] in \['epochs_pre'\]"):
        ship.renamed_config(dict(run, epochs_pre=3), "small")
    with pytest.raises(ValueError, match="--config-name must be one of"):
        ship.renamed_config(run, "nonsense")


def test_renamed_config_fills_fields_added_after_the_run():
    """A run written before a config field existed is still ``small`` while ``small`` keeps that field's default; a
    retired field counts only at the value it is retired at."""
    from dataclasses import asdict, replace

    from pliks_ref.learn.train import CONFIGS

    ship = ship_tool()
    run = asdict(replace(CONFIGS["small"], name="my_run"))
    old = {k: v for k, v in run.items() if k != "max_heading"}
    assert ship.renamed_config(old, "small") == dict(run, name="small")
    with pytest.raises(ValueError, match="max_heading"):
        ship.renamed_config(dict(old, max_heading=1.0), "small")
    assert ship.renamed_config(dict(run, data_rounds=1, w_joint=0.0), "small") == dict(run, name="small")  # retired
    with pytest.raises(ValueError, match="no longer has.*w_joint"):
        ship.renamed_config(dict(run, w_joint=0.3), "small")


@pytest.mark.skipif(not CHECKPOINT_PATH.exists(), reason="no shipped checkpoint")
def test_shipped_checkpoint_matches_its_recorded_sha256():
    from pliks_ref.demo.network import CHECKPOINT_SHA256_PATH
    from pliks_ref.learn.runfiles import sha256_path, verify_sha256

    assert sha256_path(CHECKPOINT_PATH) == CHECKPOINT_SHA256_PATH
    assert verify_sha256(CHECKPOINT_PATH, required=True)


@pytest.mark.skipif(not CHECKPOINT_PATH.exists(), reason="no shipped checkpoint")
def test_corrupted_shipped_checkpoint_is_refused(tmp_path):
    """64 random bytes overwritten mid-file: refused by its sha256, by load_checkpoint and by the demo."""
    import os
    import shutil

    from pliks_ref.demo import network as demo_network
    from pliks_ref.learn.evaluate import load_checkpoint
    from pliks_ref.learn.runfiles import sha256_path

    bad = tmp_path / CHECKPOINT_PATH.name
    shutil.copyfile(CHECKPOINT_PATH, bad)
    shutil.copyfile(sha256_path(CHECKPOINT_PATH), sha256_path(bad))
    with open(bad, "r+b") as f:
        f.seek(bad.stat().st_size // 2)
        f.write(os.urandom(64))
    with pytest.raises(ValueError, match=rf"{bad} is corrupted: its sha256 is [0-9a-f]{{64}}"):
        load_checkpoint(bad)
    with pytest.raises(ValueError, match="is corrupted"):
        demo_network.run(out_dir=tmp_path, ckpt=bad)
