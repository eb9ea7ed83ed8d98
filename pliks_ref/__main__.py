"""Command line: ``python -m pliks_ref demo | fit | data | train | eval | ablation`` (installed: ``pliks-ref ...``).

* ``demo``: the body model and ARE + PLIKS figures, and (with the shipped checkpoint) image -> mesh
  on the sample images in ``data_samples/``;
* ``fit INPUT --out DIR``: your own 2D points (model vertices or COCO-17 / SMPL keypoints) and camera in a
  ``.npz`` / ``.json`` (:mod:`pliks_ref.fit`: one body, a batch, a sequence or a calibrated rig) -> parameters, meshes
  (GLB / OBJ / PLY), a sequence's BVH and animated GLB, an overlay PNG; ``--schema`` prints the input's fields;
* ``data --n N --size S --seed SEED [--out DIR]``: render a synthetic training set (:mod:`pliks_ref.learn.data`;
  cached under ``$PLIKS_CACHE/data/``) and print its folder;
* ``train --config tiny|small_base|small|full``: end-to-end training (:mod:`pliks_ref.learn.train`; under
  ``torchrun --nproc_per_node=K`` it runs DistributedDataParallel);
* ``eval --ckpt PATH --set narrow|wide --n N --seed S``: JSON metrics of every ablation mode
  (:mod:`pliks_ref.learn.evaluate`; ``--inputs oracle-w|gt-uv`` feeds ARE / PLIKS partly from the ground truth,
  ``--solver dlt|robust`` picks PLIKS's solver);
  ``ablation --ckpt PATH --n N --seed S --out F.json``: both sets.

An error in what the user gave (an option, a file, a folder in use) prints one line ``error: ...`` and exits 2;
``--debug`` shows its traceback instead.
"""
from __future__ import annotations

import argparse
import json
import sys

from . import demo


def _check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Reject bad arguments before any work (rendering, training) starts: ``parser.error`` names the option."""
    import math
    import os
    from pathlib import Path

    if args.cmd == "data":
        from .learn.data import PRESET_NAMES
        bad = set(args.presets.split(",")) - set(PRESET_NAMES)
        if bad:
            parser.error(f"--presets must be a comma-separated subset of {','.join(PRESET_NAMES)}; got {sorted(bad)}")
        if args.n < 1:
            parser.error(f"--n must be >= 1, got {args.n}")
        if not 16 <= args.size <= 4096:
            parser.error(f"--size must be in [16, 4096], got {args.size}")
        for opt, v in (("--workers", args.workers), ("--chunk", args.chunk)):
            if v < 1:
                parser.error(f"{opt} must be >= 1, got {v}")
        if not 0 <= args.kid_fraction <= 1:
            parser.error(f"--kid-fraction must be in [0, 1], got {args.kid_fraction}")
        if not 0 <= args.spread <= 2:
            parser.error(f"--spread must be in [0, 2], got {args.spread}")
    if args.cmd == "fit":
        if args.input is None and not args.schema:
            parser.error("fit needs an INPUT file (.npz or .json); --schema prints its fields")
        if args.iters is not None and args.iters < 1:
            parser.error(f"--iters must be >= 1, got {args.iters}")
        if args.headings < 1:
            parser.error(f"--headings must be >= 1, got {args.headings}")
    if args.cmd in ("data", "eval", "ablation") and args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    if args.cmd in ("eval", "ablation"):
        if not Path(args.ckpt).is_file():
            parser.error(f"--ckpt {args.ckpt}: no such file")
        if args.n < 1:
            parser.error(f"--n must be >= 1, got {args.n}")
        for name in ("w_beta", "w_pose", "w_joint"):
            v = getattr(args, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                parser.error(f"--{name.replace('_', '-')} must be >= 0 and finite (pixel units, learn.pipeline), "
                             f"got {v}")
    if args.cmd == "eval":
        if args.iters < 1:
            parser.error(f"--iters must be >= 1, got {args.iters}")
        bad = set(args.modes.split(",")) - {"are", "weak", "fov", "known"}
        if bad:
            parser.error(f"--modes must be a comma-separated subset of are,weak,fov,known; got {sorted(bad)}")
    if args.cmd == "ablation" and args.out is not None:
        out = Path(args.out)
        if out.is_dir():
            parser.error(f"--out {args.out} is a directory; give the JSON file's name (e.g. {out / 'ablation.json'})")
        parent = out.parent if str(out.parent) else Path(".")
        try:  # check that --out can be written now, not after the whole evaluation
            parent.mkdir(parents=True, exist_ok=True)
            probe = parent / f".{out.name}.probe-{os.getpid()}"
            probe.write_text("")
            probe.unlink()
        except OSError as e:
            parser.error(f"--out {args.out} cannot be written ({e.strerror or e})")


def main(argv: list[str] | None = None) -> int:
    from .learn.evaluate import INPUTS, SOLVERS
    from .learn.recipes import CONFIGS

    parser = argparse.ArgumentParser(prog="python -m pliks_ref", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error, not one line")
    sub = parser.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="figures of the body model, ARE + PLIKS, and image -> mesh")
    d.add_argument("--model", default=None, help="SMPL-format .pkl/.npz (default: the embedded open model)")
    d.add_argument("--out", default="outputs", help="output folder")
    d.add_argument("--figures", default=None, metavar="DIR",
                   help="also copy the figures here (make demo: docs/figures, shown by the README)")
    f = sub.add_parser("fit", help="fit a body to your own 2D points and camera (.npz / .json); see --schema",
                       description="Fit a body to your own 2D points and camera. The input's fields (--schema): "
                                   "uv, and vertex_ids or keypoints; optional w, depth, R_init, K or image_size "
                                   "(+ fov_deg), R_cam + t_cam (a rig), sequence + fps (a video), image.")
    f.add_argument("input", nargs="?", help="the input file (.npz or .json)")
    f.add_argument("--out", default="outputs/fit", help="output folder (default outputs/fit)")
    f.add_argument("--model", default=None, help="SMPL-format .pkl/.npz (default: the embedded open model)")
    f.add_argument("--iters", type=int, default=None, help="PLIKS passes (default 5 for keypoints, else 3)")
    f.add_argument("--headings", type=int, default=8, help="starts tried when no depth / R_init is given")
    f.add_argument("--formats", default="glb,obj", help="mesh formats, a subset of glb,obj,ply")
    f.add_argument("--frames", action="store_true", help="a sequence: also one mesh per frame")
    f.add_argument("--no-overlay", action="store_true", help="do not write overlay.png")
    f.add_argument("--quiet", action="store_true", help="print nothing but errors")
    f.add_argument("--schema", action="store_true", help="print the input file's fields and exit")
    g = sub.add_parser("data", help="render the synthetic training set (cached) and print its folder")
    g.add_argument("--n", type=int, default=20000, help="number of samples")
    g.add_argument("--size", type=int, default=128, help="crop side in pixels")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", default=None, help="output folder (default: $PLIKS_CACHE/data/<name>)")
    g.add_argument("--presets", default="narrow,wide,agora", help="comma-separated subset of narrow,wide,agora")
    g.add_argument("--kid-fraction", type=float, default=0.2)
    g.add_argument("--no-jitter", action="store_true", help="held-out crops: no scale/shift/roll jitter")
    g.add_argument("--no-augment", action="store_true", help="no photometric augmentation")
    g.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    g.add_argument("--chunk", type=int, default=500, help="samples per chunk")
    g.add_argument("--save-masks", action="store_true", help="also write masks.npy (silhouettes)")
    g.add_argument("--spread", type=float, default=0.5, help="pose sampler spread (default 0.5)")
    g.add_argument("--quiet", action="store_true", help="no progress bar")
    t = sub.add_parser("train", help="train a config end to end (ARE + PLIKS in the loop)")
    t.add_argument("--config", default="tiny", choices=list(CONFIGS),
                   help="training recipe (pliks_ref.learn.recipes.CONFIGS)")
    t.add_argument("--out", default=None, help="output folder (default runs/<config>)")
    t.add_argument("--device", default="cpu", help="cpu | cuda")
    t.add_argument("--no-resume", action="store_true",
                   help="start afresh even if OUT/last.pt exists (a finished run is left alone unless --force)")
    t.add_argument("--max-epochs", type=int, default=None, help="stop after this many epochs (schedule unchanged)")
    t.add_argument("--force", action="store_true",
                   help="train again from scratch even if OUT holds the finished run (left alone otherwise)")
    t.add_argument("--n-train", type=int, default=None, help="override the config's training-set size")
    t.add_argument("--seed", type=int, default=None, help="override the config's seed")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any TrainConfig field, e.g. --set epochs_pre=2 (JSON values; repeatable)")
    t.add_argument("--no-progress", action="store_true", help="no progress bars")
    e = sub.add_parser("eval", help="evaluate a checkpoint on a freshly rendered held-out set (JSON)")
    e.add_argument("--ckpt", required=True, help="model.pt or last.pt written by train")
    e.add_argument("--set", default="wide", choices=["narrow", "wide", "agora"], help="held-out preset")
    e.add_argument("--n", type=int, default=256, help="number of held-out images")
    e.add_argument("--seed", type=int, default=1000, help="held-out set seed")
    e.add_argument("--modes", default="are,weak,fov,known", help="comma-separated subset of are,weak,fov,known")
    e.add_argument("--table", action="store_true", help="also print a Markdown table")
    e.add_argument("--inputs", default="network", choices=INPUTS,
                   help="what ARE / PLIKS are fed: the network's outputs; oracle-w: confidences from the true pixel "
                        "errors; gt-uv: PLIKS from the true pixels (at the network's ARE rotations)")
    e.add_argument("--iters", type=int, default=1, help="PLIKS passes, each linearised at the last (1 = the paper)")
    e.add_argument("--solver", default=None, choices=SOLVERS,
                   help="PLIKS's solver: dlt, the algebraic rows; robust, solve's preset='robust' (a Gauss-Newton step "
                        "on the pixel error per pass); default: the checkpoint's pinned choice (dlt without one)")
    a = sub.add_parser("ablation", help="eval on the wide and narrow held-out sets, every mode (paper Table 7 pattern)")
    a.add_argument("--ckpt", required=True)
    a.add_argument("--n", type=int, default=500)
    a.add_argument("--seed", type=int, default=1000)
    a.add_argument("--out", default=None, help="write the JSON here (e.g. docs/results/training/ablation.json)")
    for p in (e, a):  # the inference choices
        p.add_argument("--w-beta", type=float, default=None, help="PLIKS shape regulariser (default: the checkpoint's)")
        p.add_argument("--w-pose", type=float, default=None, help="PLIKS pose regulariser (default: the checkpoint's)")
        p.add_argument("--w-joint", type=float, default=None,
                       help="PLIKS joint-consistency weight, 0 = the paper's solver (default: the checkpoint's)")
        p.add_argument("--flip-test", default=None, choices=["on", "off"],
                       help="average the network over the crop and its mirror (default: the checkpoint's choice)")
    for p in (t, e, a, f):
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show the traceback of an error, not one line")
    args = parser.parse_args(argv)
    _check_args(parser, args)
    if getattr(args, "max_epochs", None) is not None and args.max_epochs < 1:
        parser.error(f"--max-epochs must be >= 1, got {args.max_epochs}")
    from .learn.runfiles import RunLockedError
    try:
        return _run(parser, args, argv)
    except (ValueError, TypeError, OSError, RunLockedError) as err:  # a user error: bad input, file or folder
        if args.debug:
            raise
        print(f"error: {err}", file=sys.stderr)
        return 2


def _run(parser: argparse.ArgumentParser, args: argparse.Namespace, argv: list[str] | None) -> int:
    """Carry out the parsed command; returns the exit status (errors propagate to :func:`main`)."""
    if args.cmd == "demo":
        demo.run(model_path=args.model, out_dir=args.out, figures_dir=args.figures)
    elif args.cmd == "fit":
        from . import fit
        if args.schema:
            width = max(map(len, fit.SCHEMA))
            print("\n".join(f"{k:<{width}}  {v}" for k, v in fit.SCHEMA.items()))
            return 0
        fit.run(args.input, args.out, model_path=args.model, iters=args.iters, headings=args.headings,
                mesh_formats=tuple(x for x in args.formats.split(",") if x), frames=args.frames,
                overlay=not args.no_overlay, quiet=args.quiet)
    elif args.cmd == "data":
        import time

        from .learn.data import OutDirError, generate
        t0 = time.perf_counter()
        try:
            path = generate(args.out, n=args.n, seed=args.seed, size=args.size, presets=tuple(args.presets.split(",")),
                            kid_fraction=args.kid_fraction, jitter=not args.no_jitter,
                            augment=False if args.no_augment else None, workers=args.workers, progress=not args.quiet,
                            chunk=args.chunk, save_masks=args.save_masks, spread=args.spread)
        except OutDirError as e:  # --out holds something else: refused before rendering
            parser.error(f"--out: {e}")
        print(f"{path}  ({time.perf_counter() - t0:.1f} s)")
    elif args.cmd == "train":
        from .learn.train import parse_overrides, train
        over = {k: v for k, v in (("n_train", args.n_train), ("seed", args.seed)) if v is not None}
        over.update(parse_overrides(args.set))
        res = train(args.config, out_dir=args.out, device=args.device, resume=not args.no_resume,
                    progress=not args.no_progress, max_epochs=args.max_epochs, force=args.force, **over)
        # rank 0 (the other ranks of a torchrun job do not evaluate); a finished run printed its one line
        if res["val"] is not None and not res.get("finished"):
            print(json.dumps({"epoch": res["epoch"], "seconds": round(res["seconds"], 1), "val": res["val"]}, indent=2))
    elif args.cmd == "eval":
        from .learn.evaluate import format_table, run_eval
        res = run_eval(args.ckpt, args.set, args.n, args.seed, modes=tuple(args.modes.split(",")), w_beta=args.w_beta,
                       w_pose=args.w_pose, flip=_flip(args.flip_test), w_joint=args.w_joint, inputs=args.inputs,
                       iters=args.iters, solver=args.solver)
        print(json.dumps(res, indent=2))
        if args.table:
            print(format_table(res))
    elif args.cmd == "ablation":
        from .learn.evaluate import format_table, run_ablation
        cmd = "python -m pliks_ref " + " ".join(sys.argv[1:] if argv is None else argv)
        res = run_ablation(args.ckpt, args.n, args.seed, out=args.out, command=cmd, w_beta=args.w_beta,
                           w_pose=args.w_pose, flip=_flip(args.flip_test), w_joint=args.w_joint)
        for s, r in res["sets"].items():
            print(f"## {s} (n = {r['n']}, seed {r['seed']}): PLIKS known K vs ARE only: "
                  f"{100 * res['margin'][s]:.1f} % lower MPJPE")
            print(format_table(r))
    return 0


def _flip(value: str | None) -> bool | None:
    """``--flip-test on|off`` -> True / False; not given -> None (the checkpoint's choice)."""
    return None if value is None else value == "on"


if __name__ == "__main__":
    sys.exit(main())
