"""``tools/compare_official.py``: the skip paths, its pure helpers, the source loader, and (opt-in) the comparison.

The comparison against the authors' code runs only when ``PLIKS_OFFICIAL`` names a checkout of
github.com/karShetty/PLIKS (a reduced one: 1 scene, 1 pass; the full table is docs/results/official_agreement.md).
"""
import importlib.util
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import pliks_ref
from pliks_ref.camera import project

ROOT = Path(__file__).resolve().parent.parent
TOOL = ROOT / "tools" / "compare_official.py"
_spec = importlib.util.spec_from_file_location("compare_official", TOOL)
co = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(co)


def _run(*args):
    return subprocess.run([sys.executable, str(TOOL), *args], capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_no_path_is_skipped():
    r = _run()
    assert r.returncode == 0, r.stderr
    assert "skipped" in r.stdout and "no PATH" in r.stdout


def test_missing_checkout_is_skipped(tmp_path, capsys):
    assert co.main([str(tmp_path / "does_not_exist")]) == 0
    out = capsys.readouterr().out
    assert "skipped" in out and "not found" in out and "does_not_exist" in out


def test_checkout_problem(tmp_path):
    assert co.checkout_problem(None) is not None
    (tmp_path / "pliks" / "model").mkdir(parents=True)
    (tmp_path / co.OFFICIAL_SOLVER).write_text("")
    assert "utils.py" in co.checkout_problem(tmp_path)  # solver alone is not enough
    (tmp_path / co.OFFICIAL_UTILS).write_text("")
    assert co.checkout_problem(tmp_path) is None


def test_units_mapping():
    """Official rows lambda (beta - prior), lambda = 3**-lambda_factor; ours sqrt(w_beta) (...): w_beta = 9**-lf."""
    assert co.official_lambda(1.0) == pytest.approx(1 / 3, rel=1e-15)
    assert co.w_beta_from_lambda_factor(1.0) == pytest.approx(1 / 9, rel=1e-14)
    assert co.w_beta_from_lambda_factor(2.0) == pytest.approx(1 / 81, rel=1e-14)
    assert co.w_beta_from_lambda_factor(0.0) == 1.0
    assert co.w_beta_from_lambda_factor(-6.0) == pytest.approx(729.0 ** 2, rel=1e-12)
    assert co.official_lambda(co.LAMBDA_OFF) == 0.0  # "no prior" is exactly zero rows
    # the official expression in float64 torch, as their code evaluates it
    k0 = torch.ones(1, dtype=torch.float64)
    lam = k0 * torch.exp(torch.log(k0 / 3) * 1.0)
    assert float(lam) ** 2 == pytest.approx(co.w_beta_from_lambda_factor(1.0), rel=1e-14)


def test_embed_K():
    K = torch.tensor([[[500.0, 3.0, 110.0], [-2.0, 510.0, 120.0], [0.0, 0.0, 1.0]]], dtype=torch.float64)
    E = co.embed_K(K)
    assert E.shape == (1, 4, 4)
    assert torch.equal(E[:, [0, 1, 3]][..., [0, 1, 2]], K)  # the official ARE's K1
    P = E[:, [0, 1, 3]]  # the official PLIKS's 3x4 m00 .. m23
    assert torch.equal(P[:, :, :3], K) and torch.equal(P[:, :, 3], torch.zeros(1, 3, dtype=torch.float64))


def test_rotation_diff_deg_small_angles():
    from pliks_ref.rotations import axis_angle_to_matrix
    for a in (1e-11, 1e-6, 0.3):
        R = axis_angle_to_matrix(torch.tensor([[0.0, a, 0.0]], dtype=torch.float64))
        d = co.rotation_diff_deg(R, torch.eye(3, dtype=torch.float64)[None])
        assert float(d) == pytest.approx(math.degrees(a), rel=1e-6)


@pytest.fixture(scope="module")
def model():
    return pliks_ref.BodyModel.load(dtype=torch.float64)


def test_build_scenes(model):
    sc = co.build_scenes(model, 1, seed=0)
    K = sc["K"]
    zero = torch.zeros(1, dtype=K.dtype)
    assert torch.equal(K[:, 0, 1], zero) and torch.equal(K[:, 1, 0], zero)  # the rows the official code reads
    torch.testing.assert_close(project(sc["verts"], K), sc["uv"], atol=1e-9, rtol=0)
    torch.testing.assert_close(sc["X"][..., 2], sc["d"] + co.ROOT_DEPTH, atol=1e-12, rtol=0)  # Eq. 2 at 7 m
    torch.testing.assert_close(project(sc["X"], sc["K_lift"]), sc["uv"], atol=1e-9, rtol=0)
    assert float(sc["K_lift"][0, 0, 0]) == pytest.approx(1000.0)  # the fixed camera, 224 px crops
    rot = co.build_scenes(model, 1, seed=0, rotation_deg=30.0)
    assert (rot["K"][:, 0, 1].abs() > 10).all() and (rot["K"][:, 1, 0].abs() > 10).all()
    torch.testing.assert_close(project(rot["verts"], rot["K"]), rot["uv"], atol=1e-9, rtol=0)
    torch.testing.assert_close(rot["verts"], sc["verts"])  # same bodies, only the crop turns


FAKE_UTILS = """import torch
import vtk, os
from vtk.util import numpy_support
def rodrigues_smpl(r):
    eps = r.clone().normal_(std=1e-8)
    return eps + torch.zeros(1, dtype=torch.float32)
"""
FAKE_SOLVER = """import torch
from pliks.utils import rodrigues_smpl
def probe(r):
    return rodrigues_smpl(r), torch.ones(1, dtype=torch.float32).dtype
"""


def test_loader_on_a_fake_checkout(tmp_path):
    (tmp_path / "pliks" / "model").mkdir(parents=True)
    (tmp_path / co.OFFICIAL_UTILS).write_text(FAKE_UTILS)
    (tmp_path / co.OFFICIAL_SOLVER).write_text(FAKE_SOLVER)
    before = {k: sys.modules.get(k) for k in ("vtk", "pliks", "pliks.utils")}
    off = co.load_official(tmp_path)
    assert off.n_float32 == 2
    r = torch.full((1, 1, 3), 0.5, dtype=torch.float64)
    out, dt = off.solver.probe(r)
    assert dt == torch.float64 and out.dtype == torch.float64
    assert torch.equal(out, torch.zeros_like(r))  # jitter removed
    jit = co.load_official(tmp_path, jitter=True)
    assert not torch.equal(jit.solver.probe(r)[0], torch.zeros_like(r))  # kept on request
    assert {k: sys.modules.get(k) for k in before} == before  # stubs removed again
    (tmp_path / co.OFFICIAL_UTILS).write_text(FAKE_UTILS.replace("normal_(std=1e-8)", "normal_(std=1e-9)"))
    with pytest.raises(RuntimeError, match="official code changed"):
        co.load_official(tmp_path)


def test_float64_source():
    src, k = co.float64_source("a = torch.float32; b = torch.float32; c = torch.float64")
    assert k == 2 and "float32" not in src


OFFICIAL = os.environ.get("PLIKS_OFFICIAL")


@pytest.mark.skipif(not OFFICIAL, reason="PLIKS_OFFICIAL (a checkout of the official PLIKS code) not set")
def test_agreement_with_official():
    res = co.compare(OFFICIAL, n=1, seed=0, rotation_deg=0.0, keep_jitter_row=False, passes=(1,))
    assert res["ok"], co.markdown(res)
    rows = {r["comparison"]: r for r in res["rows"]}
    assert rows["ARE (GT betas)"]["max_diff"] <= co.TARGET_ARE_DEG
    agree = [r for r in res["rows"] if r["comparison"].startswith("PLIKS")]
    assert len(agree) == 2 and all(r["max_diff"] <= co.TARGET_PLIKS_MM for r in agree)
    control = [r for r in res["rows"] if r["comparison"].startswith("control")]
    assert len(control) == 1 and control[0]["max_diff"] > co.TARGET_PLIKS_MM
