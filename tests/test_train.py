"""End-to-end training: schedule, a tiny run through every phase, resume, checkpoints, eval, DDP with 2 processes."""
import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from pliks_ref.learn.train import CONFIGS, parse_overrides, regularisers, train

# a few seconds per phase: 32 images at 64 px, batch 8
FAST = dict(n_train=32, n_val=8, batch_size=8, epochs_pre=1, epochs_stab=1, epochs_pliks=1)


@pytest.fixture(scope="module")
def tiny_run(cache, tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    torch.set_num_threads(1)
    res = train("tiny", out_dir=out, progress=False, **FAST)
    return out, res


def test_schedule():
    cfg = CONFIGS["small_base"]
    assert regularisers(cfg, 0.0) == ("pre", 0.0, 0.0)
    ph, wb, wp = regularisers(cfg, cfg.epochs_pre)
    assert ph == "stab" and wb == pytest.approx(cfg.w_beta_stab[0]) and wp == pytest.approx(cfg.w_pose_stab)
    ph, wb, wp = regularisers(cfg, cfg.epochs_pre + 0.5 * cfg.epochs_stab)
    a, b = cfg.w_beta_stab
    assert wb == pytest.approx((a * b) ** 0.5) and wp == pytest.approx(cfg.w_pose_stab / 2)  # exponential / linear
    assert regularisers(cfg, cfg.epochs_pre + cfg.epochs_stab) == ("pliks", cfg.w_beta, 0.0)


def test_small_continues_small_base():
    """`small` is step 2 of 2: small_base's network and data recipe, started from small_base's output, on other crops
    (data_seed) and its own short schedule; nothing else differs."""
    from dataclasses import asdict

    assert list(CONFIGS) == ["tiny", "small_base", "small", "full"]
    base, step2 = asdict(CONFIGS["small_base"]), asdict(CONFIGS["small"])
    # epochs_pliks: 1 both; lr_pre: 2e-3 both (small_base ends its cosine at 2e-4, step 2 restarts it at 2e-3)
    schedule = {"name", "init_from", "data_seed", "epochs_pre", "epochs_stab", "lr_pliks"}
    assert {k for k in base if base[k] != step2[k]} == schedule
    assert step2["init_from"] == "runs/small_base/model.pt" and base["init_from"] == ""
    assert step2["data_seed"] != base["data_seed"]
    assert regularisers(CONFIGS["small"], 0.0)[0] == "pre" and regularisers(CONFIGS["small"], 2.0)[0] == "pliks"


def test_parse_overrides():
    assert parse_overrides(["epochs_pre=2", "val_set=narrow", "w_beta_stab=[50, 5]"]) == \
        {"epochs_pre": 2, "val_set": "narrow", "w_beta_stab": (50, 5)}
    with pytest.raises(ValueError, match="TrainConfig field"):
        parse_overrides(["nonsense=1"])


def test_tiny_run_log_and_checkpoint(tiny_run):
    from pliks_ref.learn.evaluate import load_checkpoint

    out, res = tiny_run
    with open(out / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["phase"] for r in rows] == ["pre", "stab", "pliks"]
    for col in ("loss", "mesh", "are_j3d", "val_are_mpjpe", "val_known_mpjpe"):
        assert all(r[col] not in ("", "nan") for r in rows), col
    assert rows[0]["pliks_j3d"] == "" and rows[2]["pliks_j3d"] != ""  # PLIKS terms only once it is in the loop
    assert float(rows[1]["w_beta"]) < CONFIGS["tiny"].w_beta_stab[0]  # logged at the end of the decaying epoch
    assert [r["data_seed"] for r in rows] == ["0"] * 3 and float(rows[0]["data_s"]) >= 0
    assert [r["data_s"] for r in rows[1:]] == ["0", "0"] and all(float(r["val_s"]) > 0 for r in rows)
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
    assert set(res["modes"]) == {"are", "weak", "fov", "known", "oracle", "pixels"}
    for name, m in res["modes"].items():
        assert m["n"] == 8
        if name in ("are", "weak", "fov", "known"):
            assert all(m[k] > 0 for k in ("mpjpe", "pa_mpjpe", "pve", "mrpe"))
    oracle, px = res["modes"]["oracle"], res["modes"]["pixels"]
    assert oracle["pa_mpjpe"] > 0 and oracle["mpjpe"] > oracle["pa_mpjpe"] and oracle["mrpe"] < 1e-2  # GT root: 0 mm
    assert 0 < px["median"] < px["p90"] and 0.0 <= px["mirror"] <= 1.0
    assert res["flip"] is False  # the tiny run's checkpoint has no "inference" entry
    main(["eval", "--ckpt", str(out / "model.pt"), "--set", "wide", "--n", "8", "--seed", "5", "--modes", "are",
          "--flip-test", "on"])
    fl = json.loads(capsys.readouterr().out)
    assert fl["flip"] is True and fl["modes"]["pixels"]["median"] != px["median"]  # really the averaged outputs
    assert (res["inputs"], res["iters"]) == ("network", 1)


def test_zero_pose_oracle():
    """The oracle keeps the root orientation, shape and root position, and zeroes every other joint."""
    from pliks_ref import BodyModel
    from pliks_ref.learn.evaluate import zero_pose_oracle
    from pliks_ref.poses import sample_poses

    model = BodyModel.load(num_betas=11, kid=True, dtype=torch.float64)
    pose = sample_poses(3, seed=2, dtype=torch.float64)
    betas = torch.randn(3, 11, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    transl = torch.tensor([[0.1, 0.2, 3.0]] * 3, dtype=torch.float64)
    o = zero_pose_oracle(model, pose, betas, transl)
    p0 = torch.zeros_like(pose)
    p0[:, 0] = pose[:, 0]
    ref = model(betas=betas, pose=p0, transl=transl, pose_blendshapes=False)
    assert torch.equal(o.joints, ref.joints)
    gt = model(betas=betas, pose=pose, transl=transl, pose_blendshapes=False)
    assert (o.joints[:, 0] - gt.joints[:, 0]).abs().max() < 1e-12  # the root joint does not depend on the pose


def test_gpu_check_script_on_cpu(cache, tmp_path):
    """tools/gpu_check.sh (the prepared GPU script: train, images/s, eval) runs end to end on the CPU with tiny."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ, DEVICE="cpu", OUT=str(tmp_path), PYTHON=sys.executable, EVAL_N="8", OMP_NUM_THREADS="1")
    sets = [f"--set={k}={v}" for k, v in dict(FAST, epochs_stab=0).items()]
    r = subprocess.run(["bash", os.path.join(root, "tools", "gpu_check.sh"), "tiny", "1", *sets],
                       env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    with open(tmp_path / "run" / "log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r_["phase"] for r_ in rows] == ["pre"] and int(rows[0]["steps"]) == FAST["n_train"] // FAST["batch_size"]
    ck = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    assert ck["epoch"] == 1 and ck["config"]["n_train"] == FAST["n_train"]
    ev = json.loads((tmp_path / "eval.json").read_text())
    assert ev["n"] == 8 and ev["seed"] == 10000 and set(ev["modes"]) == {"are", "known", "oracle", "pixels"}
    log = (tmp_path / "gpu_check.log").read_text()
    assert "images/s" in log and "| known |" in log and "cuda False" in log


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


def test_step_from_a_collapsed_prediction_has_finite_gradients():
    """Early in training every vertex can land on one point: ARE's Kabsch gets coincident sets."""
    from dataclasses import asdict

    from pliks_ref import BodyModel
    from pliks_ref.poses import sample_poses
    from pliks_ref.learn.train import build, step_losses

    torch.manual_seed(0)
    cfg = CONFIGS["tiny"]
    model = BodyModel.load(num_betas=11, kid=True)
    net = build(asdict(cfg), model)
    with torch.no_grad():  # u = v = 0 (uniform heatmaps), d = 0 for every vertex: all segments collapse to a point
        for m in (net.mesh_head.f_u, net.mesh_head.f_v, net.mesh_head.f_d, net.mesh_head.gcn[2].lin):
            m.weight.zero_()
            m.bias.zero_()
    B = 4
    K = torch.tensor([[100.0, 0, 32], [0, 100, 32], [0, 0, 1]]).expand(B, 3, 3).clone()
    batch = dict(image=torch.rand(B, 3, 64, 64), pose=sample_poses(B, seed=1), betas=torch.zeros(B, 11),
                 transl=torch.tensor([[0.0, 0.0, 5.0]] * B), K=K)
    out = net(batch["image"])
    assert float(out["uvd"].detach().std(1).max()) < 1e-6  # collapsed
    terms = step_losses(net, model, batch, cfg, "pre", 0.0, 0.0)
    terms["loss"].backward()
    grads = [p.grad for p in net.parameters() if p.grad is not None]
    assert torch.isfinite(terms["loss"]) and all(torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("argv, match", [
    (["train", "--config", "bogus"], "invalid choice: 'bogus' (choose from 'tiny', 'small_base', 'small', 'full')"),
    (["data", "--presets", "wide,bogus"], "--presets must be a comma-separated subset of narrow,wide,agora"),
    (["data", "--n", "0"], "--n must be >= 1"),
    (["eval", "--ckpt", __file__, "--inputs", "bogus"], "invalid choice"),
    (["eval", "--ckpt", __file__, "--iters", "0"], "--iters must be >= 1"),
    (["eval", "--ckpt", "/nonexistent.pt"], "no such file"),
    (["ablation", "--ckpt", __file__, "--out", "/proc/x.json"], "cannot be written"),
    (["eval", "--ckpt", __file__, "--w-beta", "-1"], "--w-beta must be >= 0"),
    (["eval", "--ckpt", __file__, "--w-beta", "inf"], "--w-beta must be >= 0 and finite"),
    (["ablation", "--ckpt", __file__, "--w-pose", "nan"], "--w-pose must be >= 0 and finite"),
    (["eval", "--ckpt", __file__, "--w-joint=-inf"], "--w-joint must be >= 0 and finite"),
    (["ablation", "--ckpt", __file__, "--out", os.path.dirname(__file__)], "is a directory"),
    (["ablation", "--ckpt", __file__, "--n", "0"], "--n must be >= 1"),
    (["train", "--max-epochs", "0"], "--max-epochs must be >= 1"),
    (["eval", "--ckpt", __file__, "--n", "0"], "--n must be >= 1"),
    (["eval", "--ckpt", __file__, "--modes", "are,bogus"], "--modes must be"),
])
def test_cli_rejects_bad_arguments_up_front(argv, match, capsys):
    """Clear errors before any rendering or training."""
    from pliks_ref.__main__ import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2 and match in capsys.readouterr().err


def test_experiments_cli_rejects_n_zero(capsys):
    from pliks_ref.experiments.__main__ import main

    with pytest.raises(SystemExit):
        main(["table2", "--n", "0"])
    assert "must be >= 1" in capsys.readouterr().err


def test_eval_counts_non_finite_network_outputs(tiny_run, cache):
    """A NaN from the network is counted per mode, not fatal."""
    from pliks_ref.learn.data import ImageDataset, generate
    from pliks_ref.learn.evaluate import evaluate, load_checkpoint

    out, _ = tiny_run
    net, model, ck = load_checkpoint(out / "model.pt")
    S = ck["config"]["image_size"]
    ds = ImageDataset(generate(n=8, seed=5, size=S, presets=("wide",), jitter=False, progress=False))
    loader = torch.utils.data.DataLoader(ds, batch_size=8)
    forward = net.forward

    def poisoned(image):
        o = forward(image)
        o["uvd"] = o["uvd"].clone()
        o["uvd"][2] = float("nan")
        return o

    net.forward = poisoned
    res = evaluate(net, model, loader, S, modes=("are", "known"))
    for m in ("are", "known"):
        assert res[m]["mpjpe_nonfinite"] == 1 and np.isfinite(res[m]["mpjpe"]) and res[m]["n"] == 8
    assert np.isfinite(res["pixels"]["median"])


def test_checkpoint_missing_config_keys(tmp_path):
    from pliks_ref.learn.evaluate import load_checkpoint

    p = tmp_path / "bad.pt"
    torch.save({"network": {}, "config": {"name": "x"}}, p)
    with pytest.raises(ValueError, match="config lacks.*backbone"):
        load_checkpoint(p)


def test_ship_checkpoint_chooses_the_inference_on_validation(tiny_run, tmp_path, monkeypatch, capsys):
    """tools/ship_checkpoint.py: every test-time augmentation x regulariser pair is scored on the run's validation
    set, the lowest PLIKS-known MPJPE is recorded as the "inference" entry, and eval uses it by default."""
    import importlib.util

    from pliks_ref.learn.evaluate import inference_flip, inference_joint, inference_params, run_eval

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = importlib.util.spec_from_file_location("ship_checkpoint", os.path.join(root, "tools", "ship_checkpoint.py"))
    ship = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ship)
    out, _ = tiny_run
    dst = tmp_path / "shipped.pt"
    monkeypatch.setattr(sys, "argv", ["ship_checkpoint.py", str(out / "model.pt"), str(dst)])
    monkeypatch.setattr(ship, "GRID", dict(w_betas=(1.0, 10.0), w_poses=(0.0, 1.0), w_joints=(0.0, 0.3)))  # small, fast
    ship.main()
    assert "chose w_beta" in capsys.readouterr().out
    from pliks_ref.learn.runfiles import verify_sha256

    assert verify_sha256(dst, required=True)  # the sidecar dst.sha256, checked by load_checkpoint
    ck = torch.load(dst, weights_only=True)
    grid = [r for r in ck["inference"]["grid"] if "w_beta" in r]
    assert {r["flip"] for r in ck["inference"]["grid"]} == set(ship.FLIPS) == {False, True}
    assert {r["w_joint"] for r in grid} == {0.0, 0.3} and len(grid) == 2 * 2 * 2 * 2
    best = min(grid, key=lambda r: r["mpjpe"])
    assert (inference_params(ck), inference_flip(ck), inference_joint(ck)) == \
        ((best["w_beta"], best["w_pose"]), best["flip"], best["w_joint"])
    res = run_eval(str(dst), "wide", 8, 5, modes=("are", "known"), progress=False)
    assert (res["flip"], res["w_joint"]) == (best["flip"], best["w_joint"])
    one = run_eval(str(dst), "wide", 8, 5, modes=("known",), progress=False, w_joint=0.0 if best["w_joint"] else 0.3)
    assert one["modes"]["known"]["mpjpe"] != res["modes"]["known"]["mpjpe"]  # the weight reaches the solver


def test_unknown_loss_weights_are_refused(tiny_step):
    """``loss_weights`` names terms of ``LOSS_WEIGHTS`` only: a misspelt or unknown term is an error, not ignored."""
    from dataclasses import replace

    from pliks_ref.learn import train as train_mod

    model, net, batch = tiny_step
    base = CONFIGS["tiny"]
    with torch.no_grad():
        assert torch.isfinite(train_mod.step_losses(net, model, batch, base, "pre", 10.0, 0.0)["loss"])
        with pytest.raises(ValueError, match=r"loss_weights: unknown terms \['depth'\]"):
            train_mod.step_losses(net, model, batch, replace(base, loss_weights=dict(base.loss_weights, depth=2.0)),
                                  "pre", 10.0, 0.0)


def test_resume_tolerates_fields_added_or_retired_at_their_defaults():
    """A checkpoint written before a config field existed resumes while the field keeps its default, not otherwise;
    one that holds a retired field (``RETIRED``) resumes while that field holds the value it is retired at."""
    from dataclasses import asdict, replace

    from pliks_ref.learn.recipes import RETIRED
    from pliks_ref.learn.train import _plain, same_config

    cfg = CONFIGS["small"]
    saved = _plain(asdict(cfg))
    assert same_config(saved, cfg)
    old = {k: v for k, v in saved.items() if k != "max_heading"}  # as written before the field existed
    assert same_config(old, cfg)
    assert not same_config(old, replace(cfg, max_heading=1.0))
    assert not same_config(saved, replace(cfg, lr_pre=2 * cfg.lr_pre))
    assert same_config(dict(saved, **RETIRED), cfg)
    for key, value in (("data_rounds", 5), ("w_joint", 0.3)):
        with pytest.raises(ValueError, match=rf"no longer has: \{{'{key}'"):
            same_config({**saved, **RETIRED, key: value}, cfg)
