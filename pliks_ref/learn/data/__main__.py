"""Command line: ``python -m pliks_ref.data --n 20000 --size 128 --seed 0 [--out DIR]``."""
from __future__ import annotations

import argparse
import sys
import time

from .dataset import PRESET_NAMES, generate


def main(argv: list[str] | None = None) -> int:
    """Parse the arguments, generate (or find in the cache) the dataset, print its folder.

    Args:
        argv: command-line arguments (default ``sys.argv[1:]``).

    Returns:
        The exit status (0).
    """
    ap = argparse.ArgumentParser(prog="python -m pliks_ref.data", description="Render the synthetic training set.")
    ap.add_argument("--n", type=int, default=20000, help="number of samples")
    ap.add_argument("--size", type=int, default=128, help="crop side in pixels")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="output folder (default: $PLIKS_CACHE/data/<name>)")
    ap.add_argument("--presets", default=",".join(PRESET_NAMES), help="comma-separated subset of "
                    + ",".join(PRESET_NAMES))
    ap.add_argument("--kid-fraction", type=float, default=0.2)
    ap.add_argument("--no-jitter", action="store_true", help="held-out crops: no scale/shift/roll jitter")
    ap.add_argument("--no-augment", action="store_true", help="no photometric augmentation")
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument("--chunk", type=int, default=500, help="samples per chunk")
    ap.add_argument("--save-masks", action="store_true", help="also write masks.npy (silhouettes)")
    ap.add_argument("--spread", type=float, default=0.5, help="pose sampler spread (default 0.5)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    path = generate(args.out, n=args.n, seed=args.seed, size=args.size, presets=tuple(args.presets.split(",")),
                    kid_fraction=args.kid_fraction, jitter=not args.no_jitter,
                    augment=False if args.no_augment else None, workers=args.workers, progress=not args.quiet,
                    chunk=args.chunk, save_masks=args.save_masks, spread=args.spread)
    print(f"{path}  ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
