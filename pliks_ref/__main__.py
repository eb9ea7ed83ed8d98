"""Command line: ``python -m pliks_ref demo``."""
from __future__ import annotations

import argparse
import sys

from . import demo


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pliks_ref", description=__doc__)
    sub = parser.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="pose the embedded open body model and write outputs/demo_body_model.png")
    d.add_argument("--model", default=None, help="SMPL-format .pkl/.npz (default: the embedded open model)")
    d.add_argument("--out", default="outputs", help="output folder")
    args = parser.parse_args(argv)
    if args.cmd == "demo":
        demo.run(model_path=args.model, out_dir=args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
