r"""``pliks-ref fit`` on its shipped example inputs: the error of every job against the truth, and the sequence solver.

The inputs are ``data_samples/fit_examples/`` (``tools/make_fit_examples.py``: seeded synthetic bodies, 0.5-1 px
noise per coordinate, 2 cm on the depths); their ground truth is ``truth.npz``. Part 1 runs each through
:func:`pliks_ref.fit.fit_input` with the command's defaults: MPJPE, PA-MPJPE (mm), the root position error (mm),
the RMS reprojection error (px) and the wall time, beside the zero-pose oracle (the truth's root orientation,
shape and translation, every other joint at rest; ``truth.npz``). Part 2 measures what the sequence job uses on
``sequence.npz`` (60 frames): per-frame robust ``solve`` against :func:`pliks_ref.temporal.solve` with the algebraic
rows (its default) and with ``objective="reprojection"``, over the smoothness weight; acceleration error in mm/frame².
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from ..fit import SEQUENCE_OPTIONS, _are, fit_input
from ..fit.inputs import read_input
from ..metrics import accel_error, mpjpe, pa_mpjpe
from ..pliks import solve
from .common import load_model, machine_note, markdown_table

__all__ = ["run", "plot"]

EXAMPLES = Path(__file__).resolve().parents[2] / "data_samples" / "fit_examples"
NAMES = ("frame.npz", "batch.npz", "sequence.npz", "rig.npz", "coco17.json")
LAMBDAS = (1e2, 1e3, 1e4)


def _row(job, joints, gt, res, seconds):
    return dict(job=job, mpjpe=float(mpjpe(joints, gt).mean()), pa_mpjpe=float(pa_mpjpe(joints, gt).mean()),
                root_mm=float((joints[:, 0] - gt[:, 0]).norm(dim=-1).mean() * 1000),
                reproj_px=float(res.median()), seconds=seconds)


def run(n: int = 1, seed: int = 0) -> dict:
    """Both parts (module docstring); ``n`` and ``seed`` are unused (the examples are fixed files)."""
    model = load_model()
    truth = np.load(EXAMPLES / "truth.npz")
    rows = []
    for name in NAMES:
        inp = read_input(EXAMPLES / name, model.num_verts)
        t0 = time.perf_counter()
        fit, _ = fit_input(model, inp)
        gt = torch.as_tensor(truth[name.split(".")[0] + "_joints"])
        rows.append(_row(f"{name} ({inp.mode})", fit.joints, gt, fit.residuals[:, -1], time.perf_counter() - t0))
        oracle = torch.as_tensor(truth[name.split(".")[0] + "_oracle"])
        rows.append(dict(job=f"{name}: zero-pose oracle", mpjpe=float(mpjpe(oracle, gt).mean()),
                         pa_mpjpe=float(pa_mpjpe(oracle, gt).mean()), root_mm=0.0, reproj_px=float("nan"),
                         seconds=float("nan")))
    # part 2: the sequence solver
    from .. import temporal

    inp = read_input(EXAMPLES / "sequence.npz", model.num_verts)
    gt = torch.as_tensor(truth["sequence_joints"])
    R0 = _are(model, inp.uv, inp.depth, inp.K, None, inp.vertex_ids, inp.root_depth)
    seq = []

    def add(label, f, t0):
        r = _row(label, f.joints, gt, f.residuals[:, -1], time.perf_counter() - t0)
        r["accel"] = float(accel_error(f.joints, gt).mean())
        seq.append(r)

    t0 = time.perf_counter()
    add("per-frame solve (robust, 3 passes; a shape per frame)", solve(model, inp.uv, inp.K, R0,
                                                                      vertex_ids=inp.vertex_ids, iters=3), t0)
    base = {k: v for k, v in SEQUENCE_OPTIONS.items() if k not in ("objective", "lambda_pose", "lambda_transl")}
    for objective in ("algebraic", "reprojection"):
        for lam in LAMBDAS:
            t0 = time.perf_counter()
            f = temporal.solve(model, inp.uv, inp.K, R0, vertex_ids=inp.vertex_ids, objective=objective,
                               lambda_pose=lam, lambda_transl=10 * lam, check_front=False, **base)
            add(f"temporal, {objective}, λ_θ = {lam:g}, λ_t = {10 * lam:g}", f, t0)
    cols = ["job", "mpjpe", "pa_mpjpe", "root_mm", "reproj_px", "seconds"]
    md = (f"{machine_note()}. Part 1: each shipped example with `fit`'s defaults (MPJPE and PA-MPJPE over the 24 "
          f"joints, mm; root position error, mm; median RMS reprojection error, px), each with the zero-pose oracle "
          f"under it (the truth's root orientation, shape and translation, every other joint at rest).\n\n"
          + markdown_table(rows, cols) +
          f"\n\nPart 2: the sequence (60 frames, 30 fps, 1 px noise, depth with 2 cm noise, ARE start); "
          f"`accel`: acceleration error, mm/frame². The sequence job's options: {SEQUENCE_OPTIONS}.\n\n"
          + markdown_table(seq, ["job", "mpjpe", "pa_mpjpe", "accel", "reproj_px", "seconds"]))
    return {"rows": rows, "sequence": seq, "markdown": md,
            "config": dict(examples=list(NAMES), lambdas=list(LAMBDAS), sequence_options=dict(SEQUENCE_OPTIONS))}


def plot(result: dict):
    """MPJPE and acceleration error of the sequence solvers (part 2)."""
    import matplotlib.pyplot as plt

    seq = result["sequence"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.2))
    labels = [r["job"].replace("temporal, ", "").replace(", λ_t", "\nλ_t") for r in seq]
    for ax, key, title in zip(axes, ("mpjpe", "accel"), ("MPJPE (mm)", "acceleration error (mm/frame²)")):
        ax.barh(range(len(seq)), [r[key] for r in seq], color="tab:blue")
        ax.set_yticks(range(len(seq)), labels, fontsize=6)
        ax.set_xscale("log")
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig
