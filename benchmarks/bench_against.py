"""Benchmark this tree's whole ``solve`` against another commit's, side by side: fits/s at batch 64 (or ``--batch``),
N = 6,890.

The other commit is checked out into a temporary ``git worktree`` (removed afterwards); each measurement is a fresh
Python process with ``PYTHONPATH`` set to one tree (its numba kernels compile in that tree's cache on first use,
untimed), rounds alternate between the trees so that a drift of the host shows in every column alike. The call: the
open body model in float64, the first ``--batch`` bodies of ``make_scenes(model, 64, seed=0, preset="agora")``, exact
crop pixels, ``R_init`` the true world rotations turned by 10 degrees, 1 pass; best of at least 3 s of repeats (at
most 20 calls at batch 64, 2,000 at batch 1). Options per tree: ``--ours`` (JSON,
default ``{"preset": "dlt"}``, the algebraic rows without joint rows) and ``--theirs`` (JSON, default ``{}``, the other
commit's default); this tree's default (the robust preset) is the third column.

Usage::

    python benchmarks/bench_against.py 70a2131 --rounds 3
    python benchmarks/bench_against.py ad2076a --batch 1 --theirs '{"preset": "dlt"}'
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CHILD = r"""
import json, math, sys, time, torch
from pliks_ref import BodyModel, solve
from pliks_ref.rotations import random_rotations
from pliks_ref.synth import make_scenes
torch.set_grad_enabled(False)
m = BodyModel.load(dtype=torch.float64)
s = make_scenes(m, 64, seed=0, preset="agora")
g = torch.Generator().manual_seed(1)
R = random_rotations((64, 24), math.radians(10), generator=g, dtype=torch.float64) @ s.R_world
kw, B = json.loads(sys.argv[1]), int(sys.argv[2])
uv, K, R = s.uv[:B], s.K_crop[:B], R[:B]
for _ in range(2):
    solve(m, uv, K, R, **kw)
ts, t_all = [], time.perf_counter()
while len(ts) < 1280 // B and (time.perf_counter() - t_all < 3 or len(ts) < 3):
    t0 = time.perf_counter()
    solve(m, uv, K, R, **kw)
    ts.append(time.perf_counter() - t0)
print(json.dumps({"fits_s": B / min(ts)}))
"""


def _fits(tree: Path, kw: dict, B: int) -> float:
    env = dict(os.environ, PYTHONPATH=str(tree), PLIKS_COMPILE="foreground")
    r = subprocess.run([sys.executable, "-c", CHILD, json.dumps(kw), str(B)], env=env, cwd=tempfile.gettempdir(),
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])["fits_s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rev", help="the other commit")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--ours", default='{"preset": "dlt"}', help="this tree's solve options (JSON)")
    ap.add_argument("--theirs", default="{}", help="the other commit's solve options (JSON)")
    ap.add_argument("--batch", type=int, default=64, choices=range(1, 65), metavar="1..64")
    a = ap.parse_args()
    ours, theirs = json.loads(a.ours), json.loads(a.theirs)
    with tempfile.TemporaryDirectory() as tmp:
        wt = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(wt), a.rev], check=True)
        try:
            print(f"batch {a.batch}, fits/s\n\n| round | this tree, {json.dumps(ours)} | {a.rev}, {json.dumps(theirs)} "
                  f"| this tree, default |")
            print("|---|---|---|---|")
            for k in range(a.rounds):
                row = [_fits(ROOT, ours, a.batch), _fits(wt, theirs, a.batch), _fits(ROOT, {}, a.batch)]
                print(f"| {k + 1} | " + " | ".join(f"{v:,.0f}" for v in row) + " |", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(wt)], check=False)


if __name__ == "__main__":
    main()
