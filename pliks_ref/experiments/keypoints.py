r"""PLIKS from COCO-17 keypoints: accuracy vs noise and passes, against the iterative fit and the zero-pose oracle.

Synthetic scenes (:func:`pliks_ref.synth.make_scenes`, narrow and wide FOV, the joint-limited pose sampler with every
heading), the 17 COCO keypoints projected into the 224 px crop (:func:`pliks_ref.keypoints.project_keypoints`) with
i.i.d. Gaussian noise of σ px per coordinate. Three methods on the same pixels:

* **PLIKS** (:func:`pliks_ref.keypoints.solve_keypoints`, :data:`~pliks_ref.keypoints.KEYPOINT_PRESET`): the
  facing start, 8 headings for one pass, the best kept, then the remaining passes; timed per batch, divided by B;
* **PLIKS, one heading**: the facing start only (what the heading search buys); **PLIKS, no pose prior**:
  ``w_prior = 0`` (what the joint-range prior buys);
* **L-BFGS** (:func:`pliks_ref.experiments.iterative_fit.fit_iterative`): the same objective (mean squared pixel
  error, shape prior, joint-range pose prior, the same weights) from PLIKS's chosen start (the heading's rest pose,
  a start the iterative fit gets for free), one body per call, timed per fit;
* the **zero-pose oracle**: the ground truth's root orientation, shape and translation with every other joint at 0.

MPJPE (24 joints, root-aligned) and PA-MPJPE in mm, means over the scenes.
"""
from __future__ import annotations

import math
import time

import torch

from ..are import world_to_relative
from ..checks import BehindCameraError
from ..keypoints import KEYPOINT_PRESET, keypoint_ids, keypoint_model, project_keypoints, solve_keypoints
from ..learn.evaluate import zero_pose_oracle
from ..metrics import mpjpe, pa_mpjpe
from ..rotations import matrix_to_axis_angle
from ..skeleton import JOINT_NAMES
from ..synth import make_scenes
from .common import load_model, machine_note, markdown_table
from .iterative_fit import fit_iterative

__all__ = ["run", "plot", "breakdown"]

SIGMAS = (0.0, 2.0, 5.0)
PASSES = (1, 2, 3, 5, 10)
PRESETS = ("narrow", "wide")
LBFGS_ITERS = 300


def _err(joints, s) -> dict:
    return {"mpjpe": float(mpjpe(joints, s.joints).mean()), "pa_mpjpe": float(pa_mpjpe(joints, s.joints).mean())}


#: the limb joints whose depth order against their parent the breakdown checks
LIMBS = {"left_knee": "left_hip", "right_knee": "right_hip", "left_ankle": "left_knee", "right_ankle": "right_knee",
         "left_elbow": "left_shoulder", "right_elbow": "right_shoulder", "left_wrist": "left_elbow",
         "right_wrist": "right_elbow"}


def breakdown(fit, s) -> list[dict]:
    r"""Why a keypoint fit misses: per body the root orientation error and the limbs flipped in depth.

    A limb is *flipped* when the fit puts the joint on the other side of its parent in depth than the truth does, by
    more than 10 cm (:math:`\Delta z_{fit} \Delta z_{true} < 0`, :math:`|\Delta z_{fit} - \Delta z_{true}| > 0.1` m): the
    monocular ambiguity a 2D keypoint cannot resolve. Rows: bodies grouped by their number of flipped limbs (a wrong
    heading, root orientation error > 45°, its own group), with the count, the mean MPJPE and the mean angle between
    the body's facing direction and the camera (0° = facing it, 180° = its back to it).
    """
    e = mpjpe(fit.joints, s.joints)
    root = matrix_to_axis_angle(fit.R_world[:, 0].transpose(-1, -2) @ s.R_world[:, 0]).norm(dim=-1) * 180 / math.pi
    flips = torch.zeros(len(e), dtype=torch.long)
    for limb, parent in LIMBS.items():
        j, p = JOINT_NAMES.index(limb), JOINT_NAMES.index(parent)
        dt, df = s.joints[:, j, 2] - s.joints[:, p, 2], fit.joints[:, j, 2] - fit.joints[:, p, 2]
        flips += ((dt * df < 0) & ((dt - df).abs() > 0.1)).long()
    facing = torch.rad2deg(torch.acos((-s.R_world[:, 0, 2, 2]).clamp(-1, 1)))
    groups = [("heading wrong (root > 45°)", root > 45)] + [
        (f"{k} limb(s) flipped in depth" if k < 3 else "3 or more limbs flipped", (root <= 45) & (
            (flips == k) if k < 3 else (flips >= 3))) for k in range(4)]
    return [dict(group=g, bodies=int(m.sum()), mpjpe=float(e[m].mean()) if m.any() else float("nan"),
                 facing_deg=float(facing[m].mean()) if m.any() else float("nan")) for g, m in groups]


def run(n: int = 32, seed: int = 0, presets=PRESETS, sigmas=SIGMAS, passes=PASSES, lbfgs: bool = True,
        lbfgs_iters: int = LBFGS_ITERS) -> dict:
    """The study (module docstring); ``rows`` of dicts ``set, sigma_px, method, passes, mpjpe, pa_mpjpe, ms_per_fit``."""
    model = load_model()
    km = keypoint_model(model)
    ids = keypoint_ids(model, "coco17")
    rows, why = [], []
    warm = make_scenes(model, 2, seed=seed + 1, preset=presets[0])  # compile and cache before any timing
    solve_keypoints(model, project_keypoints(model, warm.verts, warm.joints, warm.K_crop, ids), warm.K_crop, iters=2)
    for preset in presets:
        s = make_scenes(model, n, seed=seed, preset=preset)
        uv0 = project_keypoints(model, s.verts, s.joints, s.K_crop, ids)
        rows.append(dict(set=preset, sigma_px="–", method="zero-pose oracle", passes=0,
                         **_err(zero_pose_oracle(model, s.pose, s.betas, s.transl).joints, s),
                         ms_per_fit=float("nan")))
        for sigma in sigmas:
            g = torch.Generator().manual_seed(seed * 1000 + int(10 * sigma))
            uv = uv0 + sigma * torch.randn(uv0.shape, generator=g, dtype=uv0.dtype)
            for k in passes:
                t0 = time.perf_counter()
                fit, start = solve_keypoints(model, uv, s.K_crop, iters=k, return_start=True)
                ms = (time.perf_counter() - t0) * 1000 / n
                rows.append(dict(set=preset, sigma_px=sigma, method="PLIKS", passes=k, **_err(fit.joints, s),
                                 ms_per_fit=ms))
                if k == KEYPOINT_PRESET["iters"] and sigma == 0:
                    why += [dict(set=preset, **r) for r in breakdown(fit, s)]
            k = KEYPOINT_PRESET["iters"]
            for label, kw in (("PLIKS, one heading", dict(headings=1)), ("PLIKS, no pose prior", dict(w_prior=0.0))):
                t0 = time.perf_counter()
                try:
                    other = solve_keypoints(model, uv, s.K_crop, iters=k, **kw)
                    err = _err(other.joints, s)
                except BehindCameraError as e:  # scored as failed: the bodies it loses
                    err = dict(mpjpe=float("nan"), pa_mpjpe=float("nan"), failed=len(e.batch))
                rows.append(dict(set=preset, sigma_px=sigma, method=label, passes=k, **err,
                                 ms_per_fit=(time.perf_counter() - t0) * 1000 / n))
            if lbfgs:
                pose0 = matrix_to_axis_angle(world_to_relative(start, model.parents))  # [B, 24, 3]
                joints, t_fit = [], 0.0
                for b in range(n):
                    r = fit_iterative(km, uv[b:b + 1], s.K_crop[b:b + 1], pose0[b:b + 1], method="lbfgs",
                                      max_iters=lbfgs_iters, vertex_ids=ids, w_beta=KEYPOINT_PRESET["w_beta"],
                                      w_prior=KEYPOINT_PRESET["w_prior"], record_every=20)
                    joints.append(r.joints)
                    t_fit += r.time_s
                rows.append(dict(set=preset, sigma_px=sigma, method="L-BFGS", passes=lbfgs_iters,
                                 **_err(torch.cat(joints), s), ms_per_fit=t_fit * 1000 / n))
    cols = ["set", "sigma_px", "method", "passes", "mpjpe", "pa_mpjpe", "ms_per_fit"] + (
        ["failed"] if any("failed" in r for r in rows) else [])
    md = (f"COCO-17 keypoints, {n} scenes per set, seed {seed}; {machine_note()}. `passes`: PLIKS passes "
          f"(L-BFGS: its iteration cap). Options: {KEYPOINT_PRESET}.\n\n" + markdown_table(rows, cols)
          + f"\n\nWhere PLIKS misses (exact pixels, {KEYPOINT_PRESET['iters']} passes; `breakdown`): bodies by the "
            f"limbs it flips in depth, with their MPJPE (mm) and how far they face away from the camera (deg).\n\n"
          + markdown_table(why, ["set", "group", "bodies", "mpjpe", "facing_deg"]))
    return {"rows": rows, "breakdown": why, "markdown": md,
            "config": dict(n=n, seed=seed, presets=list(presets), sigmas=list(sigmas), passes=list(passes),
                           options=dict(KEYPOINT_PRESET), lbfgs_iters=lbfgs_iters)}


def plot(result: dict):
    """MPJPE vs passes per noise level (PLIKS), with L-BFGS and the oracle as lines, one panel per set."""
    import matplotlib.pyplot as plt

    rows = result["rows"]
    presets = result["config"]["presets"]
    fig, axes = plt.subplots(1, len(presets), figsize=(5 * len(presets), 3.6), squeeze=False)
    for ax, preset in zip(axes[0], presets):
        mine = [r for r in rows if r["set"] == preset]
        for sigma in result["config"]["sigmas"]:
            pl = [r for r in mine if r["method"] == "PLIKS" and r["sigma_px"] == sigma]
            line, = ax.plot([r["passes"] for r in pl], [r["mpjpe"] for r in pl], "o-", label=f"PLIKS σ={sigma:g} px")
            lb = [r for r in mine if r["method"] == "L-BFGS" and r["sigma_px"] == sigma]
            if lb:
                ax.axhline(lb[0]["mpjpe"], color=line.get_color(), ls="--", lw=1, label=f"L-BFGS σ={sigma:g} px")
        oracle = next(r for r in mine if r["method"] == "zero-pose oracle")
        ax.axhline(oracle["mpjpe"], color="k", ls=":", label="zero-pose oracle")
        ax.set(title=f"{preset} FOV", xlabel="PLIKS passes", ylabel="MPJPE (mm)", xscale="log")
        ax.set_ylim(0, oracle["mpjpe"] * 1.1)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
