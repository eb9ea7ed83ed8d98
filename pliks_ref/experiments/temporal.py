r"""Temporal PLIKS on synthetic videos: jitter (acceleration error) and accuracy vs the smoothness weight.

Protocol. ``n`` sequences of ``T`` frames at 30 fps from :func:`pliks_ref.synth.make_sequence` (open model,
``"agora"`` cameras, key poses every second from the sampler with spread 0.3, smoothstep in between, the body
turning and walking 0.5 m), with the camera fixed, or orbiting the first pelvis position by 0.4 rad
(``moving``). The exact full-image projections of every 5th vertex get i.i.d. Gaussian pixel noise
:math:`\sigma` per coordinate and frame; ``R_init`` is the true world rotations, each turned by a random
rotation of exactly 10° drawn independently per frame (what a per-frame ARE gives: uncorrelated errors). Fits,
3 passes each, shape prior :math:`\omega_\beta` toward 0 (``w_beta``; ``check_front`` off):

* ``per-frame``: :func:`pliks_ref.pliks.solve` on every frame alone (a shape per frame, prior :math:`\omega_\beta`
  on each); its shape row reports the mean of the per-frame shapes' errors and the error of their average;
* ``temporal λ``: :func:`pliks_ref.temporal.solve` with one shared shape, :math:`\lambda_\theta = \lambda`,
  :math:`\lambda_t = 10\lambda` (``λ = 0``: the shared shape alone). Its one shape prior weighs
  :math:`T\omega_\beta`, the per-frame fits' priors added up: the shared shape sees T frames of data, and a prior of
  :math:`\omega_\beta` alone would leave it as unconstrained as a per-frame fit with :math:`\omega_\beta / T` (measured:
  then the DLT's smaller-and-nearer drift takes the shape ~0.4 m off).

Errors: MPJPE (24 joints, root-aligned, mm), acceleration error (:func:`pliks_ref.metrics.accel_error`,
root-aligned joints, mm/frame²), and the shape error as the rest-pose vertex error of the fitted shape
(mm, :math:`\|\mathbf B(\beta - \beta_{gt})\|` averaged over vertices). The ground truth's own acceleration is
printed for scale.

``python -m pliks_ref.experiments temporal --n 8 --seed 0`` writes ``docs/results/experiments/temporal.*``.
"""
from __future__ import annotations

import math

import torch

from .. import temporal as tp
from ..metrics import accel_error, mpjpe
from ..rotations import random_rotations
from ..synth import make_sequence
from .common import Timer, load_model, machine_note, markdown_table, pliks_solve

__all__ = ["run", "plot"]

LAMBDAS = (0.0, 100.0, 1000.0, 10000.0, 100000.0, 1e6, 1e7)


def _shape_mm(model, betas: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Rest-pose vertex error of shapes ``betas [..., nb]`` against ``gt [nb]`` (mm), ``[...]``."""
    d = torch.einsum("nkl,...l->...nk", model.shapedirs, betas - gt)  # [..., N, 3]
    return d.norm(dim=-1).mean(-1) * 1000


def run(n: int = 3, seed: int = 0, T: int = 60, noise_px=(1.0, 2.0, 4.0), lambdas=LAMBDAS, w_beta: float = 1e4,
        cameras=("fixed", "moving")) -> dict:
    """The noise study on ``n`` sequences per camera; returns ``{"rows", "config", "markdown"}``.

    Each row: camera, noise (px), method, MPJPE, accel error (mean over the sequences), shape error (mm; for
    ``per-frame``: the mean per-frame shape's and, in ``shape_avg_mm``, the averaged shape's), seconds per
    frame (a rough figure: the study is not a benchmark, see ``benchmarks/bench_temporal.py``). The headline per
    camera and noise is the λ with the lowest MPJPE, with its acceleration error beside per-frame PLIKS's.
    """
    model = load_model()
    ids = torch.arange(0, model.num_verts, 5)
    rows = []
    for cam in cameras:
        seqs = [make_sequence(model, T=T, seed=seed + 17 * i, moving_camera=cam == "moving") for i in range(n)]
        gt_acc = sum(accel_error(q.joints, torch.zeros_like(q.joints)).mean().item() for q in seqs) / n
        for sigma in noise_px:
            acc: dict = {}
            for i, q in enumerate(seqs):
                g = torch.Generator().manual_seed(seed * 1000 + i * 10 + int(10 * sigma))
                uv = q.uv[:, ids] + sigma * torch.randn(T, len(ids), 2, generator=g, dtype=q.uv.dtype)
                R0 = random_rotations((T, 24), math.radians(10), generator=g, dtype=q.uv.dtype) @ q.R_world
                with Timer() as t:
                    r = pliks_solve(model, uv, q.K, R0, vertex_ids=ids, w_beta=w_beta, iters=3, check_front=False)
                per = (mpjpe(r.joints, q.joints).mean().item(), accel_error(r.joints, q.joints).mean().item(),
                       _shape_mm(model, r.betas, q.betas).mean().item(), t.s / T,
                       _shape_mm(model, r.betas.mean(0), q.betas).item())
                acc.setdefault("per-frame", []).append(per)
                for lam in lambdas:
                    with Timer() as t:
                        r = tp.solve(model, uv, q.K, R0, vertex_ids=ids, lambda_pose=lam, lambda_transl=10 * lam,
                                     w_beta=w_beta * T, iters=3, check_front=False)
                    acc.setdefault(f"temporal λ = {lam:g}", []).append(
                        (mpjpe(r.joints, q.joints).mean().item(), accel_error(r.joints, q.joints).mean().item(),
                         _shape_mm(model, r.beta, q.betas).item(), t.s / T, float("nan")))
            for method, vals in acc.items():
                m = [sum(v[k] for v in vals) / len(vals) for k in range(5)]
                rows.append(dict(camera=cam, noise_px=sigma, method=method, mpjpe=m[0], accel=m[1], shape_mm=m[2],
                                 shape_avg_mm=m[4], s_per_frame=m[3], gt_accel=gt_acc))
    head = []
    for cam in cameras:
        for sigma in noise_px:
            sel = [r for r in rows if r["camera"] == cam and r["noise_px"] == sigma]
            pf = sel[0]
            best = min(sel[1:], key=lambda r: r["mpjpe"])  # the most accurate smoothing weight
            head.append(dict(camera=cam, noise_px=sigma, best=best["method"], accel_per_frame=pf["accel"],
                             accel_best=best["accel"], mpjpe_per_frame=pf["mpjpe"], mpjpe_best=best["mpjpe"],
                             shape_per_frame_mm=pf["shape_mm"], shape_shared_mm=best["shape_mm"]))
    cols = ["camera", "noise_px", "method", "mpjpe", "accel", "shape_mm", "shape_avg_mm", "s_per_frame", "gt_accel"]
    md = (f"Temporal noise study, n = {n} sequences of T = {T} frames (30 fps) per camera, seed {seed}; every 5th "
          f"vertex; R_init = truth turned 10° per frame and joint; w_beta = {w_beta:g} per frame (the shared shape's prior: "
          f"T w_beta); λ_t = 10 λ; 3 passes. "
          f"MPJPE (root-aligned) in mm, accel error in mm/frame², shape error = rest-pose vertex error of the shape "
          f"(mm; shape_avg_mm: of the per-frame shapes' average); gt_accel: the motion's own acceleration. "
          f"Machine: {machine_note()}.\n\n" + markdown_table(rows, cols)
          + "\n\nHeadline (the λ with the lowest MPJPE, against per-frame PLIKS):\n\n" + markdown_table(head))
    return {"rows": rows, "headline": head, "config": dict(n=n, seed=seed, T=T, noise_px=list(noise_px),
                                                          lambdas=list(lambdas), w_beta=w_beta, cameras=list(cameras)),
            "markdown": md}


def plot(result: dict):
    """Accel error and MPJPE vs λ, one line per noise level and camera, per-frame PLIKS dashed."""
    import matplotlib.pyplot as plt

    cfg = result["config"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    lams = cfg["lambdas"]
    xs = [max(l_, 1.0) for l_ in lams]
    for cam in cfg["cameras"]:
        for sigma in cfg["noise_px"]:
            sel = [r for r in result["rows"] if r["camera"] == cam and r["noise_px"] == sigma]
            pf, tl = sel[0], sel[1:]
            for ax, key in zip(axes, ("accel", "mpjpe")):
                line, = ax.semilogx(xs, [r[key] for r in tl], "o-" if cam == "fixed" else "s--",
                                    label=f"{cam} camera, σ = {sigma:g} px")
                ax.axhline(pf[key], color=line.get_color(), lw=0.8, ls=":")
    for ax, lab in zip(axes, ("acceleration error (mm/frame²)", "MPJPE (mm)")):
        ax.set_xlabel(r"$\lambda_\theta$ ($\lambda_t = 10\lambda_\theta$; 0 plotted at 1)")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=7)
    axes[1].set_title("dotted: per-frame PLIKS", fontsize=9)
    fig.tight_layout()
    return fig
