"""The learning study of issue 11: train one variant for a fixed wall time, then score it against the zero-pose oracle.

Every variant starts from a training config (``--base``, default ``small``) with ``--set KEY=VALUE``
overrides (as ``python -m pliks_ref train``), trains the ARE-only objective (the pre-training phase)
for ``--minutes`` of wall time with the config's learning-rate schedule stretched over that time,
and is then evaluated on the validation set (wide, n = 256, seed 10000; never a test seed):
ARE-only and PLIKS-known MPJPE / PA-MPJPE, the zero-pose oracle on the same images, pixel error
(median, p90) and the distal-limb mirror-confusion rate. ``--overfit N`` instead trains on the first
``N`` training images and also scores those same images (can the variant memorise at all?).

    python tools/learning_study.py --label base --minutes 20
    python tools/learning_study.py --label heatmap --minutes 20 --set 'loss_weights={"pose": 1, "betas": 0.05, "j2d": 4, "j3d": 8, "mesh": 4, "heatmap": 1}'
    python tools/learning_study.py --label overfit-base --minutes 5 --overfit 512

One JSON line per run is appended to ``--log`` (default ``runs/study/study.jsonl``); the network is
saved as a training checkpoint (``runs/study/<label>.pt``) that ``python -m pliks_ref eval`` loads.

On a GPU (``--device cuda``; ``tools/gpu_check.sh`` is the prepared ≤ 10-minute script for the
``device`` machine) the same loop runs with the data on the host, the network and losses on the GPU;
images/s are timed with ``torch.cuda.synchronize``. ``--max-steps`` stops early (tests).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pliks_ref.body_model import BodyModel  # noqa: E402
from pliks_ref.learn.data import ImageDataset, flip_batch  # noqa: E402
from pliks_ref.learn.evaluate import evaluate  # noqa: E402
from pliks_ref.learn.train import (CONFIGS, _plain, build, dataset_paths, learning_rate, parse_overrides,  # noqa: E402
                                   step_losses)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--label", required=True)
    ap.add_argument("--base", default="small", choices=sorted(CONFIGS))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--overfit", type=int, default=0, help="train on the first N training images only")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--log", default=str(ROOT / "runs" / "study" / "study.jsonl"))
    ap.add_argument("--init", default=None, help="start from this checkpoint's network weights")
    ap.add_argument("--device", default="cpu", help="cpu | cuda")
    ap.add_argument("--workers", type=int, default=2, help="processes rendering the data sets (if not cached)")
    ap.add_argument("--max-steps", type=int, default=None, help="stop after this many steps (tests)")
    ap.add_argument("--n-val", type=int, default=None, help="override the config's validation-set size")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    cfg = replace(CONFIGS[args.base], **parse_overrides(args.set))
    if args.n_val:
        cfg = replace(cfg, n_val=args.n_val)
    dev = torch.device(args.device)
    torch.manual_seed(cfg.seed)
    model = BodyModel.load(num_betas=cfg.num_betas, kid=True, device=dev)
    net = build(asdict(cfg), model).to(dev)
    if args.init:
        from pliks_ref.learn.train import load_init
        load_init(net, args.init)
    net.prepare_backbone(torch.device(dev).type)
    n_params = sum(p.numel() for p in net.parameters())
    n_backbone = sum(p.numel() for p in net.backbone.parameters())
    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr_pre, fused=True)  # as pliks_ref.train
    torch.set_flush_denormal(True)
    train_path, val_path = dataset_paths(cfg, args.workers)
    train_set, val_set = ImageDataset(train_path), ImageDataset(val_path)
    if args.overfit:
        train_set = torch.utils.data.Subset(train_set, range(args.overfit))
    g = torch.Generator().manual_seed(cfg.seed)
    loader = torch.utils.data.DataLoader(train_set, batch_size=cfg.batch_size, shuffle=True, drop_last=True,
                                         generator=g, pin_memory=dev.type == "cuda")

    def sync():
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    flip_gen = torch.Generator().manual_seed(cfg.seed + 1)
    budget = args.minutes * 60.0
    sync()
    t0 = time.perf_counter()
    steps, images, done = 0, 0, False
    loss_hist = []
    while not done:
        for batch in loader:
            frac = (time.perf_counter() - t0) / budget
            if frac >= 1.0 or (args.max_steps is not None and steps >= args.max_steps):
                done = True
                break
            lr = learning_rate(cfg, frac * cfg.epochs_pre)
            for grp in opt.param_groups:
                grp["lr"] = lr
            if cfg.flip > 0:
                batch = flip_batch(batch, cfg.flip, flip_gen)
            batch = {k: (v.to(dev, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}
            terms = step_losses(net, model, batch, cfg, "pre", 0.0, 0.0)
            opt.zero_grad(set_to_none=True)
            if torch.isfinite(terms["loss"]):
                terms["loss"].backward()
                torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
                opt.step()
            steps += 1
            images += batch["image"].shape[0]
            loss_hist.append(float(terms["loss"].detach()))
            if steps % 200 == 0:
                print(f"[{args.label}] step {steps} {time.perf_counter() - t0:.0f} s lr {lr:.2e} "
                      f"loss {sum(loss_hist[-200:]) / 200:.4f}", flush=True)
    sync()
    train_s = time.perf_counter() - t0
    row = {"label": args.label, "base": args.base, "set": args.set, "minutes": args.minutes, "overfit": args.overfit,
           "device": torch.cuda.get_device_name(dev) if dev.type == "cuda" else "cpu", "threads": args.threads,
           "steps": steps, "images": images, "img_per_s": images / train_s, "params": n_params,
           "backbone_params": n_backbone, "final_loss": sum(loss_hist[-50:]) / max(1, len(loss_hist[-50:]))}
    vl = torch.utils.data.DataLoader(val_set, batch_size=32, shuffle=False)
    r = evaluate(net, model, vl, cfg.image_size, modes=("are", "known"), w_beta=cfg.w_beta, w_pose=1.0, device=dev)
    r0 = evaluate(net, model, vl, cfg.image_size, modes=("known",), w_beta=cfg.w_beta, w_pose=0.0, device=dev,
                  oracle=False)  # only PLIKS again: ARE, the oracle and the pixels do not depend on w_pose
    pick = lambda res, m: {k: res[m][k] for k in ("mpjpe", "pa_mpjpe")}  # noqa: E731
    row["val_wpose1"] = {m: pick(r, m) for m in ("are", "known", "oracle")}
    row["val_wpose0"] = {"are": pick(r, "are"), "known": pick(r0, "known"), "oracle": pick(r, "oracle")}
    row["val_pixels"] = r["pixels"]
    if args.overfit:
        tl = torch.utils.data.DataLoader(train_set, batch_size=32, shuffle=False)
        r = evaluate(net, model, tl, cfg.image_size, modes=("are",), w_beta=cfg.w_beta, device=dev)
        row["train_pixels"] = r["pixels"]
        row["train_are"] = {k: r["are"][k] for k in ("mpjpe", "pa_mpjpe")}
    v = row["val_wpose1"]
    row["pa_ratio_known"] = v["known"]["pa_mpjpe"] / v["oracle"]["pa_mpjpe"]
    row["pa_ratio_are"] = v["are"]["pa_mpjpe"] / v["oracle"]["pa_mpjpe"]
    Path(args.log).parent.mkdir(parents=True, exist_ok=True)
    with open(args.log, "a") as f:
        f.write(json.dumps(row) + "\n")
    torch.save({"network": net.state_dict(), "config": _plain(asdict(cfg)), "epoch": cfg.epochs_pre,
                "metrics": {}, "seconds": train_s}, Path(args.log).parent / f"{args.label}.pt")
    print(json.dumps(row, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
