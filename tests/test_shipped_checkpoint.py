"""The shipped checkpoint reproduces its recorded ablation metrics (docs/results/training/ablation.json) via eval."""
import json
from pathlib import Path

import pytest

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
    assert (got["w_beta"], got["w_pose"]) == (want["w_beta"], want["w_pose"])
    for mode in ("are", "weak", "fov", "known"):
        for k in ("mpjpe", "pa_mpjpe", "pve", "mrpe"):
            # same code, same seeds: equal up to float round-off across CPUs, far inside the sampling noise
            assert abs(got["modes"][mode][k] - want["modes"][mode][k]) < 0.05 * want["modes"][mode][k + "_se"], \
                (mode, k, got["modes"][mode][k], want["modes"][mode][k])
