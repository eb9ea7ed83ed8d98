"""End-to-end training: schedule, a tiny run through every phase, resume, checkpoints, eval, DDP with 2 processes."""
import csv
import json
import os
import subprocess
import sys

import pytest
import torch

from pliks_ref.train import CONFIGS, parse_overrides, regularisers, train

# a few seconds per phase: 32 images at 64 px, batch 8
FAST = dict(n_train=32, n_val=8, batch_size=8, epochs_pre=1, epochs_stab=1, epochs_pliks=1)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    root = tmp_path_factory.mktemp("cache")
    old = os.environ.get("PLIKS_CACHE")
    os.environ["PLIKS_CACHE"] = str(root)
    yield root
    if old is None:
        os.environ.pop("PLIKS_CACHE")
    else:
        os.environ["PLIKS_CACHE"] = old


@pytest.fixture(scope="module")
def tiny_run(cache, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    torch.set_num_threads(1)
    res = train("tiny", out_dir=out, progress=False, **FAST)
    return out, res


def test_schedule():
    cfg = CONFIGS["small"]
    assert regularisers(cfg, 0.0) == ("pre", 0.0, 0.0)
    ph, wb, wp = regularisers(cfg, cfg.epochs_pre)
    assert ph == "stab" and wb == pytest.approx(cfg.w_beta_stab[0]) and wp == pytest.approx(cfg.w_pose_stab)
    ph, wb, wp = regularisers(cfg, cfg.epochs_pre + 0.5 * cfg.epochs_stab)
    a, b = cfg.w_beta_stab
    assert wb == pytest.approx((a * b) ** 0.5) and wp == pytest.approx(cfg.w_pose_stab / 2)  # exponential / linear
    assert regularisers(cfg, cfg.epochs_pre + cfg.epochs_stab) == ("pliks", cfg.w_beta, 0.0)


def test_parse_overrides():
    assert parse_overrides(["epochs_pre=2", "val_set=narrow", "w_beta_stab=[50, 5]"]) == \
        {"epochs_pre": 2, "val_set": "narrow", "w_beta_stab": (50, 5)}
    with pytest.raises(ValueError, match="TrainConfig field"):
        parse_overrides(["nonsense=1"])


def test_tiny_run_log_and_checkpoint(tiny_run):
    from pliks_ref.evaluate import load_checkpoint

    out, res = tiny_run
    with open(out / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["phase"] for r in rows] == ["pre", "stab", "pliks"]
    for col in ("loss", "mesh", "are_j3d", "val_are_mpjpe", "val_known_mpjpe"):
        assert all(r[col] not in ("", "nan") for r in rows), col
    assert rows[0]["pliks_j3d"] == "" and rows[2]["pliks_j3d"] != ""  # PLIKS terms only once it is in the loop
    assert float(rows[1]["w_beta"]) < CONFIGS["tiny"].w_beta_stab[0]  # logged at the end of the decaying epoch
    net, model, ck = load_checkpoint(out / "model.pt")  # weights_only=True inside
    assert ck["epoch"] == 3 and ck["config"]["n_train"] == FAST["n_train"]
    assert res["val"]["known"]["n"] == FAST["n_val"]
    assert all(torch.isfinite(p).all() for p in net.parameters())


def test_resume_continues(cache, tmp_path):
    torch.set_num_threads(1)
    train("tiny", out_dir=tmp_path, progress=False, max_epochs=1, **FAST)
    first = torch.load(tmp_path / "last.pt", weights_only=True)
    assert first["epoch"] == 1
    train("tiny", out_dir=tmp_path, progress=False, **FAST)  # resumes at epoch 2
    with open(tmp_path / "log.csv") as f:
        assert [r["epoch"] for r in csv.DictReader(f)] == ["1", "2", "3"]
    with pytest.raises(ValueError, match="another config"):
        train("tiny", out_dir=tmp_path, progress=False, **dict(FAST, n_train=16))


def test_eval_json(tiny_run, capsys):
    from pliks_ref.__main__ import main

    out, _ = tiny_run
    main(["eval", "--ckpt", str(out / "model.pt"), "--set", "wide", "--n", "8", "--seed", "5"])
    res = json.loads(capsys.readouterr().out)
    assert set(res["modes"]) == {"are", "weak", "fov", "known"}
    for m in res["modes"].values():
        assert m["n"] == 8 and all(m[k] > 0 for k in ("mpjpe", "pa_mpjpe", "pve", "mrpe"))


def test_ddp_two_processes(cache, tmp_path):
    """torchrun with 2 CPU processes (gloo) trains tiny through all phases and writes one checkpoint."""
    sets = [f"--set={k}={v}" for k, v in FAST.items()]
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", "-m", "pliks_ref",
           "train", "--config", "tiny", "--out", str(tmp_path), "--no-progress", *sets]
    env = dict(os.environ, OMP_NUM_THREADS="1", OMP_WAIT_POLICY="PASSIVE")  # no spinning while a rank waits
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    with open(tmp_path / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["phase"] for r in rows] == ["pre", "stab", "pliks"]  # one log (rank 0), not two
    ck = torch.load(tmp_path / "model.pt", weights_only=True)
    assert ck["epoch"] == 3
    # each rank saw half the data: 32 images / (2 ranks x batch 8) = 2 steps per epoch
    assert "world_size" in ck and ck["world_size"] == 2
