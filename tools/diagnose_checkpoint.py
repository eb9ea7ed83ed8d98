"""Where a trained network's PLIKS margin goes: pixel / depth errors, ARE / PLIKS with inputs replaced by ground truth.

On a validation set (never a test seed), with the network's own outputs unless said otherwise:

* ``are``: ARE only (weak perspective), as in the ablation;
* ``are_gt_d`` / ``are_gt_uv``: ARE with the ground-truth depths d (resp. pixels u, v) of the network's vertices;
* ``known wpW itI``: PLIKS with the crop's known K, pose regulariser ``W`` (pixel units), ``I`` passes;
* ``known GT uv ...``: PLIKS from the *ground-truth* pixels, linearised at the network's ARE rotations and
  betas (what PLIKS could give if only the pixels were exact);
* ``known w=1``: the network's confidences replaced by ones;
* ``oracle w`` (ARE and PLIKS): the confidences replaced by ``exp(-(e_i / 3 px)^2)`` of each vertex's *true*
  pixel error ``e_i`` (what perfectly calibrated confidences could give);
* ``known IRLS3``: 3 rounds of robust re-weighting, ``w_i <- w_i / sqrt(1 + (r_i / c)^2)`` with ``r_i`` the
  reprojection residual of the last fit and ``c`` 1.5x its median per body;
* ``... joint``: the same with the checkpoint's regularisers including the joint-consistency rows
  (``w_joint``, :func:`pliks_ref.solver_base.joint_rows`; skipped when the checkpoint chose none).

The network runs once, without test-time augmentation (the flip / shift tests are left out here).

Usage::

    python tools/diagnose_checkpoint.py data_samples/pliks_small.pt --n 256 --seed 10000

Prints the pixel / depth error quantiles and one MPJPE line per variant (mm, and the gain over ARE).
"""
from __future__ import annotations

import argparse

import torch

from pliks_ref.learn.evaluate import heldout_loader, inference_joint, inference_params, load_checkpoint
from pliks_ref.metrics import mpjpe
from pliks_ref.learn.pipeline import are_stage, pliks_stage, targets, to_pixels


def validation_parser(doc: str) -> argparse.ArgumentParser:
    """The arguments the checkpoint diagnostics share: ``ckpt``, ``--n``, ``--seed`` (validation), ``--set``."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0])
    ap.add_argument("ckpt")
    ap.add_argument("--n", type=int, default=256)
    ap.add_argument("--seed", type=int, default=10000, help="validation seed (the training's val set by default)")
    ap.add_argument("--set", default="wide", choices=["narrow", "wide", "agora"])
    return ap


def load_validation(a: argparse.Namespace):
    """``(net, model, ckpt, size, vertex_ids, loader)`` for parsed :func:`validation_parser` arguments."""
    net, model, ck = load_checkpoint(a.ckpt)
    size = ck["config"]["image_size"]
    return net, model, ck, size, net.vertex_ids, heldout_loader(a.set, a.n, a.seed, size)


def main() -> None:
    a = validation_parser(__doc__).parse_args()
    net, model, ck, size, ids, loader = load_validation(a)
    wb, wp_ck = inference_params(ck)
    wj_ck = inference_joint(ck)
    err, stats = {}, {"uv error (px)": [], "d error (m)": []}

    def add(name, joints, gt):
        err.setdefault(name, []).append(mpjpe(joints, gt["joints"]))

    def pliks(out, uvd, w, R0, K, wp=0.0, iters=1, wj=0.0):
        return pliks_stage(model, uvd, w, out["betas"], out["cam"], size, ids, R0, K, w_beta=wb, w_pose=wp,
                           iters=iters, w_joint=wj)

    with torch.no_grad():
        for batch in loader:
            gt = targets(model, batch["pose"], batch["betas"], batch["transl"], batch["K"], size, ids)
            out = net(batch["image"])
            uvd, w, K = out["uvd"], out["w"], batch["K"]
            uv, uv_gt = to_pixels(uvd[..., :2], size), to_pixels(gt["uvd"][..., :2], size)  # [B, n, 2]
            uvd_gt_uv = torch.cat([gt["uvd"][..., :2], uvd[..., 2:]], -1)  # exact pixels, the network's depths
            stats["uv error (px)"].append((uv - uv_gt).norm(dim=-1).flatten())
            stats["d error (m)"].append((uvd[..., 2] - gt["uvd"][..., 2]).abs().flatten())
            are = are_stage(model, uvd, w, out["betas"], out["cam"], size, ids)
            add("are", are.joints, gt)
            uvd_gt_d = torch.cat([uvd[..., :2], gt["uvd"][..., 2:]], -1)  # the network's pixels, exact depths
            for name, mix in (("are_gt_d", uvd_gt_d), ("are_gt_uv", uvd_gt_uv)):
                add(name, are_stage(model, mix, w, out["betas"], out["cam"], size, ids).joints, gt)
            for wp in (0.0, 1.0):
                for it in (1, 3):
                    add(f"known wp{wp:g} it{it}", pliks(out, uvd, w, are.R_world, K, wp, it).joints, gt)
            add("known GT uv, it3", pliks(out, uvd_gt_uv, w, are.R_world, K, 0.0, 3).joints, gt)
            add("known w=1, wp1", pliks(out, uvd, torch.ones_like(w), are.R_world, K, 1.0).joints, gt)
            w_or = torch.exp(-((uv - uv_gt).norm(dim=-1) / 3.0) ** 2).clamp_min(1e-3)  # [B, n] oracle confidences
            are_or = are_stage(model, uvd, w_or, out["betas"], out["cam"], size, ids)
            add("are oracle w", are_or.joints, gt)
            for wp in (0.0, 1.0):
                add(f"known oracle w, wp{wp:g}", pliks(out, uvd, w_or, are_or.R_world, K, wp).joints, gt)
            for wp in (0.0, 1.0):
                ww = w
                for _ in range(3):
                    r = pliks(out, uvd, ww, are.R_world, K, wp)
                    p = (K[:, None] @ r.verts[:, ids, :, None])[..., 0]  # [B, n, 3]
                    res = (p[..., :2] / p[..., 2:] - uv).norm(dim=-1)  # [B, n] px
                    ww = w / (1 + (res / (1.5 * res.median(dim=1, keepdim=True).values)) ** 2).sqrt()
                add(f"known IRLS3, wp{wp:g}", r.joints, gt)
            if wj_ck > 0:  # the shipped regularisers with the joint-consistency rows
                add(f"known wp{wp_ck:g} joint{wj_ck:g}", pliks(out, uvd, w, are.R_world, K, wp_ck, 1, wj_ck).joints, gt)
                add("known GT uv, it3, joint", pliks(out, uvd_gt_uv, w, are.R_world, K, 0.0, 3, wj_ck).joints, gt)
                add("known oracle w, joint", pliks(out, uvd, w_or, are_or.R_world, K, wp_ck, 1, wj_ck).joints, gt)
    print(f"{a.ckpt}: {a.set} set, n = {a.n}, seed {a.seed}, w_beta = {wb:g}")
    for k, v in stats.items():
        v = torch.cat(v)
        print(f"{k}: median {v.median():.3f}, mean {v.mean():.3f}, p90 {v.quantile(0.9):.3f}")
    base = torch.cat(err["are"]).mean().item()
    for k, v in err.items():
        m = torch.cat(v).mean().item()
        print(f"{k:<24s} MPJPE {m:6.1f} mm  ({100 * (1 - m / base):+.1f} % vs ARE)")


if __name__ == "__main__":
    main()
