"""``python -m pliks_ref.experiments NAME [--n N] [--seed S] [--out DIR]`` (NAME: an experiment or ``all``).

``table2 --noise`` (the same as ``noise``) runs Table 2 with noisy input (:mod:`.noise`) and writes ``DIR/noise.*``.

Writes ``DIR/NAME.json`` (all numbers), ``DIR/NAME.md`` (the table, with the machine and load)
and ``DIR/NAME.png`` (the figure), and prints the table. ``--replot`` redraws ``DIR/NAME.png`` from the
recorded ``DIR/NAME.json`` without running anything (after a change to a ``plot`` function).
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

from . import EXTRA, NAMES, get
from .common import write_outputs


def _positive_int(text: str) -> int:
    """argparse type: an int >= 1 (``--n 0`` would fail deep inside torch)."""
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(prog="python -m pliks_ref.experiments", description=__doc__)
    p.add_argument("name", choices=NAMES + EXTRA + ("all",))
    p.add_argument("--n", type=_positive_int, default=None, help="scenes per set (default: the experiment's)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="docs/results/experiments")
    p.add_argument("--no-plot", action="store_true")
    p.add_argument("--replot", action="store_true", help="only redraw DIR/NAME.png from the recorded DIR/NAME.json")
    p.add_argument("--noise", action="store_true", help="with table2: Table 2 under input noise (writes DIR/noise.*)")
    args = p.parse_args(argv)
    if args.replot and args.no_plot:
        p.error("--replot and --no-plot exclude each other")
    if args.noise and args.name not in ("table2", "noise"):
        p.error("--noise goes with table2 (or noise) only")
    run_name = "noise" if args.noise else args.name
    for name in NAMES if run_name == "all" else (run_name,):
        mod = get(name)
        if args.replot:
            print(f"[redrawn: {_replot(mod, name, args.out)}]", flush=True)
            continue
        kw = {"seed": args.seed} | ({} if args.n is None else {"n": args.n})
        t0 = time.perf_counter()
        res = mod.run(**kw)
        wall = time.perf_counter() - t0
        shown = args.name if run_name != "all" else name
        cmd = "python -m pliks_ref.experiments " + " ".join(shlex.quote(a) for a in ([shown] + argv[1:]))
        res["command"], res["wall_s"] = cmd, wall
        res["markdown"] = f"Command: `{cmd}` ({wall:.0f} s wall)\n\n" + res["markdown"]
        fig = None
        if not args.no_plot:
            import matplotlib

            matplotlib.use("Agg")
            fig = mod.plot(res)
        out = write_outputs(name, res, args.out, fig)
        print(res["markdown"], f"\n[written to {out}/{name}.*]\n", flush=True)
    return 0


def _replot(mod, name: str, out_dir: str) -> Path:
    """Redraw ``out_dir/name.png`` from ``out_dir/name.json`` (the recorded run); returns the PNG's path."""
    import matplotlib

    matplotlib.use("Agg")
    src = Path(out_dir) / f"{name}.json"
    if not src.exists():
        raise SystemExit(f"--replot: {src} not found (run the experiment first)")
    fig = mod.plot(json.loads(src.read_text()))
    fig.savefig(Path(out_dir) / f"{name}.png", dpi=90, bbox_inches="tight")
    return Path(out_dir) / f"{name}.png"


if __name__ == "__main__":
    sys.exit(main())
