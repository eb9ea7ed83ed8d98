"""Benchmark PliksNet backbones on the CPU: forward / forward+backward time, training images/s, size.

Usage::

    python benchmarks/bench_network.py                  # the default table (batch 32, 2 threads)
    python benchmarks/bench_network.py --repeats 5 --batch 32 --threads 2 --only small
    python benchmarks/bench_network.py --precision both --only recommended   # float32 and bf16 side by side

Training step timed = forward + L1 loss on ``uvd`` + backward + Adam step (the network part of
a training step only: data, ARE/PLIKS and the other losses come on top).

Measured on the 2-core dev machine (batch 32, float32, n = 930 vertices), median of 5:

=====================  ====  ======  ==========  ===========  ======  =======
config                 S     fwd ms  fwd+bwd ms  train img/s  params  ckpt MB
=====================  ====  ======  ==========  ===========  ======  =======
hrnet w16 s16          128   62      163         196 (194)    1.13M   4.72
hrnet w16 s32 b2       128   81      218         147          1.26M   5.27
hrnet ... b2, k3       128   88      247         129          2.09M   8.60
resnet 16-128          128   62      175         183          1.19M   4.96
resnet 32-256          128   101     290         110          3.31M   13.44
tiny (hrnet w8 s16)    64    28      65          492 (476)    0.40M   1.82
=====================  ====  ======  ==========  ===========  ======  =======

The ``small (recommended)`` case, :data:`pliks_ref.learn.models.NETWORKS` ``["small"]`` (the shipped network: HRNet
w24 s16, 2 blocks per branch, depth range and layout input; 4.43 M parameters, 17.96 MB), is not in this table: time
it with ``--only small``.

``--precision`` picks the backbone's arithmetic: ``auto`` (default) as training runs it (bf16 autocast with
channels_last where :func:`pliks_ref.learn.models.bf16_native` finds bf16 units, float32 elsewhere), ``fp32``,
``bf16`` (forced, emulated where the CPU has no bf16 units) or ``both`` (fp32 and forced bf16 rows per case, with
their train-step ratio, in one run). On an AMD EPYC Zen 3 (AVX2 only, no bf16 units) forced bf16 made ``small``'s
network train step 6.9x slower than float32 (``--precision both --only small``; docs/results/training.md).

Two threads are only faster on a *quiet* machine: while another process keeps both cores busy,
``--threads 2`` fell to 49 img/s (small) against 106-111 img/s with ``--threads 1`` (OpenMP
threads spin-wait on a contended core). Use one thread when the machine is shared.
"""
from __future__ import annotations

import argparse
import os
import time

import torch

from pliks_ref import BodyModel
from pliks_ref.learn.models import NETWORKS, bf16_native, build_network, checkpoint_mb, num_parameters

#: name -> (build_network kwargs); "small" and "tiny" are the training recipes' networks.
CASES = {
    "small (recommended)": {k: v for k, v in NETWORKS["small"].items() if k != "per_segment"},
    "tiny (recommended)": {k: v for k, v in NETWORKS["tiny"].items() if k != "per_segment"},
    "hrnet w16 s16 near": dict(backbone="hrnet", image_size=128, width=16, blocks=1, stem_width=16,
                               head_upsample="nearest"),
    "hrnet w16 s16": dict(backbone="hrnet", image_size=128, width=16, blocks=1, stem_width=16),
    "hrnet w16 s32 b2": dict(backbone="hrnet", image_size=128, width=16, blocks=2, stem_width=32),
    "hrnet w16 s32 b2 k3": dict(backbone="hrnet", image_size=128, width=16, blocks=2, stem_width=32, kernel=3),
    "resnet 16-128": dict(backbone="resnet", image_size=128, widths=(16, 32, 64, 128), fuse_width=64),
    "resnet 32-256": dict(backbone="resnet", image_size=128, widths=(32, 64, 128, 256), fuse_width=64),
    "hrnet w8 s16 @64": dict(backbone="hrnet", image_size=64, width=8, blocks=1, stem_width=16),
    "hrnet w16 s16 @64": dict(backbone="hrnet", image_size=64, width=16, blocks=1, stem_width=16),
    "resnet 16-128 @64": dict(backbone="resnet", image_size=64, widths=(16, 32, 64, 128), fuse_width=32),
}


def time_case(model: BodyModel, kw: dict, batch: int, repeats: int, per_segment: int,
              precision: str = "auto") -> dict:
    """Median forward / train-step times of one configuration.

    Args:
        model: the body model (subset + adjacency).
        kw: :func:`build_network` kwargs.
        batch: batch size ``B``.
        repeats: timed iterations (after 2 warm-up ones).
        per_segment: subset size per segment.
        precision: ``auto`` (as training runs it), ``fp32`` or ``bf16`` (autocast + channels_last, forced).

    Returns:
        dict with fwd_ms, train_ms, img_s, params, mb, n, bf16 (whether the backbone ran in bf16).
    """
    torch.manual_seed(0)
    if precision not in ("auto", "fp32", "bf16"):
        raise ValueError(f"precision must be auto, fp32 or bf16, got {precision!r}")
    net = build_network(model, per_segment=per_segment, **kw)
    saved = os.environ.get("PLIKS_REF_BF16")
    if precision != "auto":
        net.bf16 = precision == "bf16"
        os.environ["PLIKS_REF_BF16"] = "1" if precision == "bf16" else "0"
    try:
        return _time_net(net, kw["image_size"], batch, repeats)
    finally:
        if saved is None:
            os.environ.pop("PLIKS_REF_BF16", None)
        else:
            os.environ["PLIKS_REF_BF16"] = saved


def _time_net(net, S: int, batch: int, repeats: int) -> dict:
    """Median forward / train-step times of one built network (see :func:`time_case`)."""
    bf16 = net.prepare_backbone("cpu")  # as pliks_ref.learn.train does
    x = torch.rand(batch, 3, S, S)
    target = torch.zeros(batch, net.num_verts, 3)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    fwd, train = [], []
    net.train()
    for i in range(repeats + 2):
        t0 = time.perf_counter()
        with torch.no_grad():
            net(x)
        t1 = time.perf_counter()
        out = net(x)
        loss = (out["uvd"] - target).abs().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        t2 = time.perf_counter()
        if i >= 2:
            fwd.append(t1 - t0)
            train.append(t2 - t1)
    fwd.sort()
    train.sort()
    fm, tm = fwd[len(fwd) // 2], train[len(train) // 2]
    return dict(fwd_ms=1e3 * fm, train_ms=1e3 * tm, img_s=batch / tm, params=num_parameters(net),
                mb=checkpoint_mb(net), n=net.num_verts, bf16=bf16)


def main() -> None:
    """Parse arguments and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--per-segment", type=int, default=40)
    ap.add_argument("--only", default="", help="substring filter on the case names")
    ap.add_argument("--precision", default="auto", choices=("auto", "fp32", "bf16", "both"),
                    help="backbone arithmetic; both = fp32 and forced-bf16 rows with their train-step ratio")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = BodyModel.load(num_betas=11, kid=True)
    precisions = ("fp32", "bf16") if args.precision == "both" else (args.precision,)
    units = bf16_native("cpu") if os.environ.get("PLIKS_REF_BF16") is None else "forced by PLIKS_REF_BF16"
    print(f"batch {args.batch}, {args.threads} threads, median of {args.repeats}; "
          f"CPU bf16 units: {units}; precision {args.precision}")
    print(f"{'config':22s} {'prec':>4s} {'S':>4s} {'n':>4s} {'fwd ms':>8s} {'fwd+bwd ms':>11s} {'train img/s':>12s} "
          f"{'params':>9s} {'ckpt MB':>8s} {'step / fp32':>11s}")
    for name, kw in CASES.items():
        if args.only and args.only not in name:
            continue
        base = None
        for prec in precisions:
            r = time_case(model, kw, args.batch, args.repeats, args.per_segment, prec)
            base = r["train_ms"] if base is None else base
            ratio = f"{r['train_ms'] / base:11.2f}" if len(precisions) == 2 else f"{'':>11s}"
            print(f"{name:22s} {'bf16' if r['bf16'] else 'fp32':>4s} {kw['image_size']:4d} {r['n']:4d} "
                  f"{r['fwd_ms']:8.1f} {r['train_ms']:11.1f} {r['img_s']:12.1f} {r['params'] / 1e6:8.2f}M "
                  f"{r['mb']:8.2f} {ratio}", flush=True)


if __name__ == "__main__":
    main()
