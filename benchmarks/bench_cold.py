"""Benchmark the cold start: the first ``solve`` of a fresh process with an empty numba cache, and with a warm one.

Each row is a fresh Python process with its own ``NUMBA_CACHE_DIR`` (a temporary folder, emptied first unless the
row reuses the previous row's cache). It loads the open body model, then times ``solve``'s default (batch 1,
N = 6,890, float64, 10 degree-perturbed ``R_init``): the first call, the second, and, in background mode
(``pliks_ref.fast.warmup``), how long until the fused kernels take over (the child's compile) while the process keeps
solving on the pure-torch path.

Usage::

    python benchmarks/bench_cold.py          # three rows, ~3-4 min on 2 cores (two cold compiles)
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import json, sys, time, torch
t0 = time.perf_counter()
from pliks_ref import BodyModel, solve
from pliks_ref.fast import warmup
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes
torch.set_grad_enabled(False)
m = BodyModel.load(dtype=torch.float64)
s = make_scenes(m, 1, seed=0)
R = random_rotations((1, 24), 0.17, generator=torch.Generator().manual_seed(1), dtype=torch.float64) @ s.R_world
t1 = time.perf_counter()
solve(m, s.uv, s.K_crop, R)
t2 = time.perf_counter()
solve(m, s.uv, s.K_crop, R)
t3 = time.perf_counter()
out = dict(setup=t1 - t0, first=t2 - t1, second=t3 - t2, fused_after=None, calls=2)
if warmup._STATE.get("state") == "compiling":
    while warmup._STATE.get("state") != "ready":
        solve(m, s.uv, s.K_crop, R)
        out["calls"] += 1
        time.sleep(0.2)
    out["fused_after"] = time.perf_counter() - t1
    t4 = time.perf_counter()
    solve(m, s.uv, s.K_crop, R)
    out["first_fused"] = time.perf_counter() - t4
print(json.dumps(out))
"""


def _row(mode: str, cache: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, PLIKS_COMPILE=mode)
    p = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    tmp = tempfile.mkdtemp(prefix="pliks-cold-")
    try:
        rows = []
        for name, mode, fresh in (("cold cache, background (default)", "background", True),
                                  ("warm cache (the row above's)", "background", False),
                                  ("cold cache, foreground (compile in the call)", "foreground", True)):
            cache = os.path.join(tmp, "cache")
            if fresh:
                shutil.rmtree(cache, ignore_errors=True)
            while mode == "background" and os.path.exists(os.path.join(cache, "pliks_warmup.lock")):
                time.sleep(1)  # (a previous row's child still writing)
            rows.append((name, _row(mode, cache)))
        print("| start | first solve s | second solve ms | fused kernels from s | solves until then |")
        print("|---|---|---|---|---|")
        for name, r in rows:
            fa = "–" if r["fused_after"] is None else f"{r['fused_after']:.1f}"
            print(f"| {name} | {r['first']:.2f} | {1e3 * r['second']:.1f} | {fa} | {r['calls']} |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
