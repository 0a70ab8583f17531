"""The `jaxshape` command: `demo`, `train`, `track`, `evaluate`, `reproduce`.

Building the parser imports nothing but `argparse`, so `jaxshape --help` answers at once;
JAX and the rest load inside the command that runs (`jaxshape.demo`, `jaxshape.commands`).
"""

from __future__ import annotations

import argparse
import sys

from ._names import ENTRIES, TRACKERS

DESCRIPTION = ("Deformable shape models for object tracking, on JAX (after T. Heap, "
               "Learning Deformable Shape Models for Object Tracking, Leeds 1998).")


def _demo(args) -> int:
    from .demo import run_demo

    run_demo(out=args.out, seed=args.seed, quick=args.quick)
    return 0


def _command(name):
    def run(args) -> int:
        from . import commands

        return getattr(commands, name)(args)

    return run


def _inputs(p, what: str) -> None:
    g = p.add_argument_group(f"{what} (exactly one)")
    g.add_argument("--video", metavar="PATH", help="a video file: each frame's silhouette "
                   "gives one shape (100 equally spaced landmarks by default)")
    g.add_argument("--images", metavar="DIR", help="a folder of images, in natural order, "
                   "treated as the frames of a video")
    g.add_argument("--pts", metavar="DIR", help="a folder of .pts landmark files (not a "
                   "sequence: no dynamics)")
    s = p.add_argument_group("silhouettes (--video, --images)")
    s.add_argument("--landmarks", type=int, default=100, help="landmarks per shape "
                   "(default %(default)s)")
    s.add_argument("--entry", choices=ENTRIES, default="bottom", help="the image edge the "
                   "object enters from, or none for a closed outline (default %(default)s)")
    s.add_argument("--step", type=int, default=1, help="use every STEP-th frame")
    s.add_argument("--max-frames", type=int, default=None, help="read at most this many")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxshape", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = sub.add_parser(
        "demo", help="the main job on built-in data: train on a rendered hand video, track an "
        "unseen one with four trackers, write a report, figures and videos",
        description="Render a hand training video, extract its shapes automatically, fit an "
        "HPDM and the Markov dynamics, track an unseen test video with ASM, Fokker-Planck "
        "CONDENSATION, Markov CONDENSATION and the hybrid tracker, and write report.md, "
        "report.json, tracked.mp4, test.mp4, figures and model files to --out.")
    demo.add_argument("--out", default="jaxshape-demo", help="output folder (default "
                      "%(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    demo.add_argument("--quick", action="store_true", help="a smaller, faster run (for tests)")
    demo.set_defaults(func=_demo)

    train = sub.add_parser(
        "train", help="fit a PDM or HPDM (and dynamics, from a sequence) and save it",
        description="Fit a shape model to training shapes and write it as a model file. From "
        "a video or image sequence also learn dynamics from consecutive frames: the Markov "
        "patch-to-patch dynamics for an HPDM, a second-order Fokker-Planck process for a PDM.")
    _inputs(train, "training shapes")
    train.add_argument("--out", required=True, metavar="MODEL.npz", help="the model file")
    train.add_argument("--dynamics", metavar="PATH", help="the dynamics file (default: "
                       "MODEL_dynamics.npz beside the model; sequences only)")
    train.add_argument("--type", dest="model_type", choices=("pdm", "hpdm"), default="hpdm",
                       help="model type (default %(default)s)")
    train.add_argument("--variance", type=float, default=0.95, help="variance the (global) "
                       "PCA keeps (default %(default)s)")
    train.add_argument("--modes", type=int, default=None, help="number of (global) modes, "
                       "instead of --variance")
    train.add_argument("--patches", type=int, default=20, help="HPDM patches k (default "
                       "%(default)s)")
    train.add_argument("--overlap", type=float, default=1.5, help="HPDM patch overlap "
                       "(default %(default)s)")
    train.add_argument("--seed", type=int, default=0, help="k-means seed (default %(default)s)")
    train.set_defaults(func=_command("train"))

    track = sub.add_parser(
        "track", help="track a video with a saved model (and dynamics)",
        description="Track a video with a saved model: writes tracked.mp4 (annotated), "
        "track.csv and track.json (per frame: pose, shape parameters, patch, fitness) to "
        "--out. Starts from the model fitted to the first frame's silhouette, or --init-pose.")
    track.add_argument("--model", required=True, help="a model file (jaxshape train)")
    track.add_argument("--dynamics", help="a dynamics file (jaxshape train on a sequence)")
    track.add_argument("--video", required=True, help="a video file or a folder of images")
    track.add_argument("--out", required=True, help="output folder")
    track.add_argument("--tracker", choices=TRACKERS, default=None, help="default: markov "
                       "with Markov dynamics, else fokker-planck (untrained without dynamics)")
    track.add_argument("--particles", type=int, default=200, help="CONDENSATION particles "
                       "(default %(default)s)")
    track.add_argument("--budget", type=int, default=50, help="hybrid: ASM iterations per "
                       "frame (default %(default)s)")
    track.add_argument("--entry", choices=ENTRIES, default="bottom", help="as in train "
                       "(default %(default)s)")
    track.add_argument("--reseed", type=float, default=0.0, metavar="FRACTION",
                       help="CONDENSATION trackers: draw this fraction of the particles afresh "
                       "over the frame every frame, to find an object that left and came back "
                       "(default %(default)s; 0.05 is a good start)")
    track.add_argument("--confine", action="store_true", help="CONDENSATION trackers: keep "
                       "every particle inside the frame")
    track.add_argument("--init-pose", metavar="TX,TY,SCALE,ANGLE", help="start from this "
                       "pose with the mean shape instead of the first frame's silhouette")
    track.add_argument("--max-frames", type=int, default=None, help="track at most this many")
    track.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    track.set_defaults(func=_command("track"))

    ev = sub.add_parser(
        "evaluate", help="accuracy and specificity of a saved model on held-out shapes",
        description="Accuracy (eqs 4.8-4.9) and specificity (eq 4.10) of a saved model on "
        "held-out shapes.")
    ev.add_argument("--model", required=True, help="a model file")
    _inputs(ev, "held-out shapes")
    ev.add_argument("--samples", type=int, default=2000, help="specificity samples "
                    "(default %(default)s)")
    ev.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    ev.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    ev.set_defaults(func=_command("evaluate"))

    rep = sub.add_parser(
        "reproduce", help="run one reproduced experiment (an id of REPRODUCTION.md)",
        description="Run benchmarks/ID.py (ID: fig3_6, table3_1, ..., fig6_12, or a perf_ "
        "benchmark), writing ID.json and ID.png to --out.")
    rep.add_argument("id", metavar="ID", help="the experiment id, e.g. fig5_5")
    rep.add_argument("--out", default="jaxshape-reproduce", help="output folder (default "
                     "%(default)s)")
    rep.add_argument("--quick", action="store_true", help="the script's small sizes")
    rep.add_argument("--seed", type=int, default=0, help="random seed (default %(default)s)")
    rep.set_defaults(func=_command("reproduce"))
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
    except KeyboardInterrupt:
        print(f"jaxshape {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
