"""The fused kernels' background first compile (pliks_ref.fast.warmup): torch path until the child is done."""
import os
import subprocess
import sys
import time

import pytest
import torch

from pliks_ref.fast import solver as st
from pliks_ref.fast import warmup
from pliks_ref.pliks import solve

from test_structured import _inputs, toy  # noqa: F401,F811  (the fixture)

pytestmark = pytest.mark.skipif(st._kernels() is None, reason="numba not installed")


@pytest.fixture
def cold(monkeypatch, tmp_path):
    """A cold cache in background mode, whose child is a short sleep (no compile)."""
    monkeypatch.setattr(warmup, "MODE", "background")
    monkeypatch.setattr(warmup, "_STATE", {})
    monkeypatch.setattr(warmup, "cache_is_warm", lambda: False)
    monkeypatch.setattr(warmup, "_lock_path", lambda: tmp_path / "pliks_warmup.lock")
    started = []

    def start():
        started.append(1)
        return subprocess.Popen([sys.executable, "-c", "import time; time.sleep(1.0)"])

    monkeypatch.setattr(warmup, "_start", start)
    return started


def test_cold_cache_runs_torch_until_the_child_is_done(toy, cold, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(st, "_moments_torch", lambda *a, _f=st._moments_torch: calls.append(1) or _f(*a))
    s, uv, R, betas, w = _inputs(toy, 2)
    with torch.no_grad():
        first = solve(toy, uv, s.K_crop, R, w=w)
        assert calls and cold == [1]  # the pure-torch path; one child started
        assert "compiling the fast PLIKS kernels" in capsys.readouterr().err
        calls.clear()
        solve(toy, uv, s.K_crop, R, w=w)
        assert calls and cold == [1]  # still compiling: torch again, no second child
        warmup._STATE["proc"].wait()
        calls.clear()
        fused = solve(toy, uv, s.K_crop, R, w=w)
        assert not calls  # the child is done: fused
    for name in ("pose", "betas", "verts", "residuals"):
        torch.testing.assert_close(getattr(first, name), getattr(fused, name), atol=1e-7, rtol=1e-7)  # rounding


def test_foreground_mode_and_warm_cache_use_the_kernels_at_once(monkeypatch):
    assert isinstance(warmup.cache_is_warm(), bool)  # numba's (private) cache API answers
    started = []
    monkeypatch.setattr(warmup, "_start", lambda: started.append(1))
    for mode, warm in (("foreground", False), ("background", True)):
        monkeypatch.setattr(warmup, "_STATE", {})
        monkeypatch.setattr(warmup, "MODE", mode)
        monkeypatch.setattr(warmup, "cache_is_warm", lambda w=warm: w)
        assert warmup.ready()
    assert not started  # no child


def test_one_child_per_cache_and_stale_locks(monkeypatch, tmp_path):
    lock = tmp_path / "pliks_warmup.lock"
    monkeypatch.setattr(warmup, "_lock_path", lambda: lock)
    monkeypatch.setattr(warmup.subprocess, "Popen", lambda *a, **k: "child")
    assert warmup._start() == "child" and lock.exists()
    assert warmup._start() is None  # another process holds the lock
    old = time.time() - warmup.STALE_S - 10
    os.utime(lock, (old, old))
    assert warmup._start() == "child"  # a stale lock is taken over


def test_compile_kernels_compiles_every_kernel_the_warm_check_reads():
    """``python -m pliks_ref.compile_kernels`` runs every kernel :func:`warmup.cache_is_warm` checks: otherwise a
    cache it filled never reads as warm, and every new process would start another child."""
    if not st.FUSED:
        pytest.skip("PLIKS_FUSED=0: no kernels")
    code = ("from pliks_ref import compile_kernels; from pliks_ref.fast import warmup; compile_kernels.main(); "
            "print([d.py_func.__name__ for d in warmup._dispatchers() if not d.signatures])")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PLIKS_COMPILE="foreground"),
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() and out.stdout.strip().splitlines()[-1] == "[]", out.stdout[-2000:]
