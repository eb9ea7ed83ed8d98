"""Benchmark temporal PLIKS (:func:`pliks_ref.temporal.solve`): seconds and peak memory vs the number of frames T.

Each row is one run in a fresh subprocess (its peak memory is its own): the open body model (N = 6,890) in
float64, one seeded ``make_scenes`` body whose pose and translation drift linearly over T frames (one camera),
exact uv of all vertices, ``R_init`` = the true world rotations each perturbed by 8 degrees, 1 pass,
``lambda_pose = lambda_transl = 1``, ``w_beta = 0.01``. A warm-up call (T = 2) compiles / loads the numba kernels.

* seconds: the whole ``temporal.solve`` call (validation, the T frames' structured normal equations, block Thomas +
  Schur on the shared shape, posing the full mesh of every frame, residuals), best of ``--repeat``;
* peak MB: growth of the process's peak RSS (``VmHWM``, reset via ``/proc/self/clear_refs`` before the timed
  calls where the kernel allows it) over its RSS before them.

Usage::

    python benchmarks/bench_temporal.py --frames 100          # one row
    python benchmarks/bench_temporal.py --frames 100 1000     # docs/results/solver_benchmark.md (T = 1,000: ~1-2 GB)
"""
from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time


def _status(key: str) -> float:
    """``VmHWM`` / ``VmRSS`` of this process in MB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _row(T: int, repeat: int) -> dict:
    """One timed run (in this process)."""
    import torch

    from pliks_ref import BodyModel, temporal
    from pliks_ref.rotations import random_rotations
    from pliks_ref.synth import make_scenes

    f64 = torch.float64
    model = BodyModel.load(dtype=f64)

    def sequence(n):
        s = make_scenes(model, 1, seed=0)
        g = torch.Generator().manual_seed(1)
        a = torch.linspace(0, 1, n, dtype=f64)[:, None, None]  # [n, 1, 1]
        pose = s.pose + a * 0.2 * (torch.rand(1, 24, 3, generator=g, dtype=f64) - 0.5)  # [n, 24, 3]
        transl = s.transl + a[:, 0] * torch.tensor([0.1, 0.0, 0.3], dtype=f64)  # [n, 3]
        out = model(s.betas.expand(n, -1), pose, transl, pose_blendshapes=False)
        p = out.verts @ s.K_crop[0].T  # [n, N, 3]
        R0 = random_rotations((n, 24), math.radians(8.0), generator=g) @ out.T[..., :3, :3]
        return p[..., :2] / p[..., 2:], s.K_crop[0], R0

    kw = dict(lambda_pose=1.0, lambda_transl=1.0, w_beta=0.01, iters=1)
    temporal.solve(model, *sequence(2), **kw)  # warm-up: numba kernels, plans
    uv, K, R0 = sequence(T)
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")  # reset VmHWM to the current RSS
        reset = True
    except OSError:
        reset = False
    rss0 = _status("VmRSS")
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = temporal.solve(model, uv, K, R0, **kw)
        best = min(best, time.perf_counter() - t0)
    return dict(T=T, seconds=best, peak_mb=_status("VmHWM") - rss0, hwm_reset=reset, threads=torch.get_num_threads(),
                rms_px=float(out.residuals[:, -1].mean()))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--row", type=int, help=argparse.SUPPRESS)  # internal: run one row here, print JSON
    a = ap.parse_args(argv)
    if a.row is not None:
        print(json.dumps(_row(a.row, a.repeat)))
        return
    print("| T | seconds | peak MB | MB per frame | torch threads | mean RMS px (1 pass) |")
    print("|---:|---:|---:|---:|---:|---:|")
    for T in a.frames:
        res = subprocess.run([sys.executable, __file__, "--row", str(T), "--repeat", str(a.repeat)],
                             capture_output=True, text=True, check=True)
        r = json.loads(res.stdout.strip().splitlines()[-1])
        note = "" if r["hwm_reset"] else " (peak incl. setup)"
        print(f"| {r['T']} | {r['seconds']:.3f} | {r['peak_mb']:.0f}{note} | {r['peak_mb'] / r['T']:.2f} | "
              f"{r['threads']} | {r['rms_px']:.3g} |", flush=True)


if __name__ == "__main__":
    main()
