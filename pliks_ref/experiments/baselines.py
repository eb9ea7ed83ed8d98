r"""Experiment 5: PLIKS vs iterative 2D fits (Adam, L-BFGS) and vs smplfitter (3D input), time and error.

Same inputs for the 2D methods: each body's GT crop projections of all 6,890 vertices, the GT
crop :math:`\hat K`, and ARE's rotations from the Table 2 protocol (7 m, GT betas) as the pose
init; betas start at 0. PLIKS runs 1-3 passes; the iterative fits (:func:`pliks_ref.experiments.iterative_fit.fit_iterative`,
staged, linear depth init, ray-parametrised translation, float64) run to ``max_iters`` or the
time limit. One body per call for everyone (per-fit wall time on this machine's CPU).

**smplfitter** (Sárándi, MIT) fits SMPL to *3D* vertices; we give it the GT 3D vertices, an upper
bound on what 3D input buys. The open model is exported in its format (SMPL's keys, posedirs
set to zero so it is the same simplified model, and an all-zero ``kid_template.npy``, the
placeholder it expects when kids are off). Skipped with a message if the package is missing
(``pip install -r benchmarks/requirements-experiments.txt``).
"""
from __future__ import annotations

import math
import statistics
import tempfile
from pathlib import Path

import numpy as np
import torch

from .. import smpl_io
from ..are import world_to_relative
from .iterative_fit import fit_iterative
from ..metrics import mpjpe
from ..rotations import matrix_to_axis_angle
from ..synth import make_scenes
from .common import pliks_solve as solve, Timer, are_init, errors, load_model, machine_note, markdown_table

THRESHOLDS = (10.0, 3.0, 1.0, 0.1, 0.01)


def export_for_smplfitter(model, root: str | Path) -> Path:
    """Write ``root/smpl/basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl`` and a zero ``kid_template.npy``.

    Returns ``root/smpl``, the ``model_root`` for ``smplfitter.pt.BodyModel("smpl", "neutral", model_root=...)``.
    """
    d = Path(root) / "smpl"
    d.mkdir(parents=True, exist_ok=True)
    kt = np.stack([np.array([p if p >= 0 else 4294967295 for p in model.parents], np.int64), np.arange(24)])
    arrays = {"f": model.faces.numpy().astype(np.uint32), "kintree_table": kt,
              "v_template": model.v_template.double().numpy(),
              "shapedirs": model.shapedirs[:, :, :10].double().numpy(),
              "posedirs": np.zeros_like(model.posedirs.double().numpy()),  # the simplified model
              "J_regressor": model.J_regressor.double().numpy(), "weights": model.weights.double().numpy()}
    smpl_io.save_smpl_pkl(arrays, d / "basicmodel_neutral_lbs_10_207_0_v1.1.0.pkl")
    np.save(d / "kid_template.npy", np.zeros_like(arrays["v_template"]))
    return d


def thin(curve: list, k: int = 120) -> list:
    """At most ~``k`` points of a curve, log-spaced in the index (first and last kept): small JSON, same plot."""
    if len(curve) <= k:
        return curve
    idx = sorted({0, len(curve) - 1} | {int(round(x)) for x in np.geomspace(1, len(curve) - 1, k)})
    return [curve[i] for i in idx]


def _time_to(history, tau):
    for h in history:
        if h["mpjpe"] <= tau:
            return h["time_s"]
    return math.inf


def _smplfitter_rows(model, s, iters=(1, 3)):
    try:
        import smplfitter.pt as sfp
    except ImportError:
        return [], "smplfitter is not installed: `pip install -r benchmarks/requirements-experiments.txt` (skipped)"
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        d = export_for_smplfitter(model, tmp)
        bm = sfp.BodyModel("smpl", "neutral", model_root=str(d), num_betas=10)
        fitter = sfp.BodyFitter(bm)
        target = s.verts.float()
        for it in iters:
            fitter.fit(target[:1], num_iter=it, beta_regularizer=0.0, requested_keys=["shape_betas"])  # warm-up
            times, outs = [], []
            for b in range(len(s)):
                with Timer() as t:
                    o = fitter.fit(target[b:b + 1], num_iter=it, beta_regularizer=0.0,
                                   requested_keys=["pose_rotvecs", "shape_betas", "trans"])
                times.append(t.s)
                outs.append(o)
            pose = torch.cat([o["pose_rotvecs"] for o in outs]).double().reshape(-1, 24, 3)
            betas = torch.cat([o["shape_betas"] for o in outs]).double()
            trans = torch.cat([o["trans"] for o in outs]).double()
            out = model(betas=betas, pose=pose, transl=trans, pose_blendshapes=False)
            e = errors(model, out.verts, out.joints, s.verts, s.joints)
            per = mpjpe(out.joints, s.joints)
            rows.append(dict(method=f"smplfitter (GT 3D verts), {it} iter", input="3D",
                             s_per_fit=statistics.median(times),
                             mpjpe=e["mpjpe"], mpjpe_median=per.median().item(), pve=e["pve"], mrpe=e["mrpe"],
                             **{f"reach_{t:g}mm": float((per <= t).float().mean()) for t in THRESHOLDS}))
    return rows, ""


def run(n: int = 6, seed: int = 0, preset: str = "agora", lbfgs_iters: int = 8000, adam_iters: int = 10000,
        time_limit_s: float = 60.0, passes: int = 3, threads: int = 1) -> dict:
    """All baselines on ``n`` bodies; returns ``{"rows", "curves", "ratios", "config", "markdown"}``.

    ``threads``: torch intra-op threads for every method during the run (1 by default: on a shared
    2-core machine more threads only oversubscribe; restored afterwards).
    """
    old_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _run(n, seed, preset, lbfgs_iters, adam_iters, time_limit_s, passes, threads)
    finally:
        torch.set_num_threads(old_threads)


def _run(n, seed, preset, lbfgs_iters, adam_iters, time_limit_s, passes, threads):
    model = load_model()
    s = make_scenes(model, n, seed=seed, preset=preset)
    R0 = are_init(model, s.verts, s.joints[:, 0], s.K_crop, s.betas, 7.0)
    p0 = matrix_to_axis_angle(world_to_relative(R0, model.parents))
    solve(model, s.uv[:1], s.K_crop[:1], R0[:1])  # warm-up
    pl = {k: {"t": [], "e": [], "pve": []} for k in range(1, passes + 1)}
    for b in range(n):
        R, betas, total = R0[b:b + 1], None, 0.0
        for k in range(1, passes + 1):
            with Timer() as t:
                r = solve(model, s.uv[b:b + 1], s.K_crop[b:b + 1], R, betas_init=betas)
            R, betas, total = r.R_world, r.betas, total + t.s
            e = errors(model, r.verts, r.joints, s.verts[b:b + 1], s.joints[b:b + 1])
            pl[k]["t"].append(total)
            pl[k]["e"].append(e["mpjpe"])
            pl[k]["pve"].append(e["pve"])
    rows = []
    for k, v in pl.items():
        rows.append(dict(method=f"PLIKS, {k} pass" + ("es" if k > 1 else ""), input="2D",
                         s_per_fit=statistics.median(v["t"]),
                         mpjpe=statistics.mean(v["e"]), mpjpe_median=statistics.median(v["e"]),
                         pve=statistics.mean(v["pve"]), **{f"reach_{t:g}mm": sum(x <= t for x in v["e"]) / n
                                                           for t in THRESHOLDS}))
    curves = {}
    for method, iters in (("lbfgs", lbfgs_iters), ("adam", adam_iters)):
        fits = [fit_iterative(model, s.uv[b:b + 1], s.K_crop[b:b + 1], p0[b:b + 1], method=method, max_iters=iters,
                              gt_joints=s.joints[b:b + 1], record_every=10, time_limit_s=time_limit_s)
                for b in range(n)]
        per = [f.history[-1]["mpjpe"] for f in fits]
        pves = [errors(model, f.verts, f.joints, s.verts[b:b + 1], s.joints[b:b + 1])["pve"]
                for b, f in enumerate(fits)]
        curves[method] = [[(h["time_s"], h["mpjpe"]) for h in f.history] for f in fits]
        label = "L-BFGS" if method == "lbfgs" else "Adam"
        rows.append(dict(method=f"{label} (≤ {iters} it, ≤ {time_limit_s:g} s), "
                                f"median {statistics.median([f.iters for f in fits]):.0f} it", input="2D",
                         s_per_fit=statistics.median([f.time_s for f in fits]), mpjpe=statistics.mean(per),
                         mpjpe_median=statistics.median(per), pve=statistics.mean(pves),
                         **{f"reach_{t:g}mm": sum(x <= t for x in per) / n for t in THRESHOLDS},
                         **{f"t_to_{t:g}mm": statistics.median([_time_to(f.history, t) for f in fits])
                            for t in THRESHOLDS}))
    ratios = []
    for t in THRESHOLDS:
        k = next((k for k in pl if statistics.median(pl[k]["e"]) <= t), None)
        t_pl = statistics.median(pl[k]["t"]) if k else math.inf
        for method in ("lbfgs", "adam"):
            fits_t = [_time_to([{"time_s": a, "mpjpe": e} for a, e in c], t) for c in curves[method]]
            t_it = statistics.median(fits_t)
            if t_pl == math.inf:
                ratio = "–"
            elif t_it == math.inf:  # the median body never got there: a lower bound
                ratio = f"> {time_limit_s / t_pl:.0f} (not reached in {time_limit_s:g} s)"
            else:
                ratio = f"{t_it / t_pl:.0f}"
            ratios.append(dict(threshold_mm=t, pliks_passes=k or "–", pliks_s=t_pl, iterative=method,
                               iterative_median_s=t_it, iterative_reached=sum(x < math.inf for x in fits_t) / n,
                               speed_ratio=ratio))
    sf_rows, sf_msg = _smplfitter_rows(model, s)
    rows += sf_rows
    cols = ["method", "input", "s_per_fit", "mpjpe", "mpjpe_median", "pve"] + [f"reach_{t:g}mm" for t in THRESHOLDS]
    md = (f"Baselines: preset {preset}, n = {n} bodies, seed {seed}, one body per call, all 6,890 vertices, "
          f"float64 (smplfitter: float32), {threads} torch thread(s). s_per_fit = median wall time per fit; "
          f"reach_τ = fraction of bodies with MPJPE ≤ τ. Machine: {machine_note()}.\n\n"
          + markdown_table(rows, cols) +
          "\n\nSpeed ratio at equal error (median time of the iterative fit to reach MPJPE ≤ τ over the median "
          "time of PLIKS's first pass whose median error ≤ τ; inf = not reached within the budget):\n\n"
          + markdown_table(ratios) + (f"\n\n{sf_msg}" if sf_msg else ""))
    curves = {m: [thin(c) for c in cs] for m, cs in curves.items()}
    return {"rows": rows, "curves": curves, "ratios": ratios, "pliks": {k: v for k, v in pl.items()},
            "config": dict(n=n, seed=seed, preset=preset, lbfgs_iters=lbfgs_iters, adam_iters=adam_iters,
                           time_limit_s=time_limit_s, passes=passes, threads=threads),
            "smplfitter": sf_msg or "ok", "markdown": md}


def plot(result: dict, ax=None):
    """MPJPE vs wall time per fit: iterative curves, PLIKS passes, smplfitter points."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 4))
    for method, color in (("lbfgs", "C0"), ("adam", "C1")):
        for i, c in enumerate(result["curves"][method]):
            ax.loglog([max(a, 1e-3) for a, _ in c], [max(e, 1e-6) for _, e in c], color=color, alpha=0.6, lw=1,
                      label=("L-BFGS" if method == "lbfgs" else "Adam") if i == 0 else None)
    pl = result["pliks"]
    for k, v in pl.items():
        ax.loglog(v["t"], [max(e, 1e-6) for e in v["e"]], "o", color=f"C{k + 1}", label=f"PLIKS {k} pass(es)")
    for r in result["rows"]:
        if r["method"].startswith("smplfitter"):
            ax.loglog(r["s_per_fit"], max(r["mpjpe"], 1e-6), "k^", ms=9, mfc="none", label=r["method"])
    ax.set_xlabel("wall time per fit (s)")
    ax.set_ylabel("MPJPE (mm)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    return ax.figure
