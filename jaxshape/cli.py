"""The `jaxshape` command. Imports JAX only inside the commands that need it, so `--help`
answers at once."""

from __future__ import annotations

import argparse
import sys


def _demo(args) -> int:
    from .demo import run_demo

    run_demo(out=args.out, seed=args.seed, quick=args.quick)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxshape",
        description="Deformable shape models for object tracking, on JAX "
        "(after T. Heap, Leeds 1998).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo = sub.add_parser(
        "demo",
        help="the main job on built-in data: fit the models, write a report and figures",
        description="Fit the linear PDM, the quadratic and cubic polynomial regression "
        "PDMs and the hybrid PDM to the synthetic 10-landmark anglepoise lamp (thesis §3.4.1) "
        "and write "
        "report.md, report.json, figures and model files to --out.",
    )
    demo.add_argument("--out", default="jaxshape-demo", help="output folder (default %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    demo.add_argument("--quick", action="store_true", help="a smaller, faster run (for tests)")
    demo.set_defaults(func=_demo)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f"jaxshape {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
