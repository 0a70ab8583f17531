"""What the `jaxshape train`, `track`, `evaluate` and `reproduce` commands do (the parser is
`jaxshape.cli`, which imports this module only when a command runs).

Every command checks its arguments and input files before the long work, computes
everything, then writes its outputs; each file is written to a temporary name and renamed,
and if any output fails the ones already written by this run are removed, so a failed run
leaves nothing half-written behind.
"""

from __future__ import annotations

import contextlib
import csv
import io as _stdio
import json
import os
import subprocess
import sys
from pathlib import Path

from tqdm.auto import tqdm

MODEL_TYPES = ("pdm", "hpdm")


class CommandError(ValueError):
    """A bad argument or input file: the message says which and what was wrong."""


# ------------------------------------------------------------------------- helpers


def _output_file(path: str, name: str) -> Path:
    p = Path(path)
    if p.is_dir():
        raise CommandError(f"{name}: expected a file name, got the folder {path!r}")
    if not p.parent.is_dir() and str(p.parent) not in ("", "."):
        raise CommandError(f"{name}: the folder {str(p.parent)!r} does not exist")
    return p


def _output_folder(path: str, name: str) -> Path:
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CommandError(f"{name}: expected a folder, got the file {path!r}")
    return p


def _existing(path: str, name: str, kind: str) -> Path:
    p = Path(path)
    if not p.exists():
        raise CommandError(f"{name}: {path!r} does not exist")
    if kind == "file" and not p.is_file():
        raise CommandError(f"{name}: expected a file, got the folder {path!r}")
    if kind == "folder" and not p.is_dir():
        raise CommandError(f"{name}: expected a folder, got the file {path!r}")
    return p


@contextlib.contextmanager
def _all_or_nothing(paths):
    """Remove any of `paths` this block created if the block fails."""
    before = {Path(p): Path(p).exists() for p in paths}
    try:
        yield
    except BaseException:
        for p, existed in before.items():
            if not existed and p.exists() and p.is_file():
                p.unlink()
        raise


def _entry(entry: str):
    return None if entry == "none" else entry


def _load_model(path: str):
    from . import io, models

    p = _existing(path, "--model", "file")
    try:
        model = io.load(p, expected_type=models.AbstractShapeModel)
    except (ValueError, OSError) as exc:
        raise CommandError(f"--model: {exc}") from None
    if model.n_dims != 2:
        raise CommandError(f"--model: expected a 2-D shape model, {path!r} holds a "
                           f"{model.n_dims}-D one")
    return model


def _load_dynamics(path: str | None):
    if path is None:
        return None
    from . import io, track

    p = _existing(path, "--dynamics", "file")
    try:
        return io.load(p, expected_type=track.AbstractDynamics)
    except (ValueError, OSError) as exc:
        raise CommandError(f"--dynamics: {exc}") from None


def _pts_shapes(folder: str):
    import numpy as np

    from . import io

    p = _existing(folder, "--pts", "folder")
    files = sorted(p.glob("*.pts"))
    if not files:
        raise CommandError(f"--pts: no .pts files in {folder!r}")
    shapes = []
    for f in files:
        try:
            shapes.append(io.read_pts(f))
        except ValueError as exc:
            raise CommandError(f"--pts: {exc}") from None
    counts = {s.shape[0] for s in shapes}
    if len(counts) != 1:
        raise CommandError(f"--pts: the files in {folder!r} hold different numbers of "
                           f"landmarks {sorted(counts)}; expected one count")
    return np.stack(shapes), np.arange(len(shapes)), [f.name for f in files]


def _video_shapes(source: str, name: str, n_landmarks: int, entry: str, step: int,
                  max_frames: int | None):
    from .image import silhouettes_from_video

    _existing(source, name, "folder" if name == "--images" else "file")
    try:
        sil = silhouettes_from_video(source, n_landmarks, entry=_entry(entry), step=step,
                                     max_frames=max_frames, progress=True)
    except (ValueError, OSError) as exc:
        raise CommandError(f"{name}: {exc}") from None
    if sil.valid.sum() == 0:
        raise CommandError(f"{name}: no frame of {source!r} gave a silhouette ({sil.counts})")
    return sil.shapes, sil.frame_index[sil.valid], sil


def _input_shapes(args, n_landmarks: int | None = None):
    """`(shapes, frame_index, is_sequence)` from exactly one of --video, --images, --pts."""
    given = [(n, v) for n, v in (("--video", args.video), ("--images", args.images),
                                 ("--pts", args.pts)) if v is not None]
    if len(given) != 1:
        raise CommandError("input: expected exactly one of --video, --images or --pts, got "
                           + (", ".join(n for n, _ in given) or "none"))
    name, value = given[0]
    if name == "--pts":
        shapes, idx, _ = _pts_shapes(value)
        return shapes, idx, False
    shapes, idx, _ = _video_shapes(value, name, n_landmarks or args.landmarks, args.entry,
                                   args.step, args.max_frames)
    return shapes, idx, True


# --------------------------------------------------------------------------- train


def train(args) -> int:
    import jax

    from . import io, models, pipeline, track

    out = _output_file(args.out, "--out")
    if args.model_type not in MODEL_TYPES:
        raise CommandError(f"--type: expected one of {MODEL_TYPES}, got {args.model_type!r}")
    shapes, frame_index, is_sequence = _input_shapes(args)
    if len(shapes) < 3:
        raise CommandError(f"input: expected at least 3 training shapes, got {len(shapes)}")
    dyn_path = None
    if is_sequence:
        dyn_path = _output_file(args.dynamics or str(out.with_name(out.stem + "_dynamics.npz")),
                                "--dynamics")
    if args.model_type == "hpdm" and not 1 <= args.patches <= len(shapes):
        raise CommandError(f"--patches: expected 1 to the number of training shapes "
                           f"({len(shapes)}), got {args.patches}")
    with tqdm(total=2 if is_sequence else 1, desc="jaxshape train", unit="step") as steps:
        try:
            if args.model_type == "pdm":
                model = models.PDM.fit(shapes, args.variance, n_modes=args.modes)
            else:
                model = models.HPDM.fit(jax.random.key(args.seed), shapes, args.patches,
                                        args.overlap, n_modes=args.modes,
                                        variance=args.variance)
        except ValueError as exc:
            raise CommandError(str(exc)) from None
        steps.update()
        dynamics = None
        if is_sequence:
            try:
                if args.model_type == "hpdm":
                    dynamics = pipeline.fit_markov(model, shapes, frame_index)
                else:
                    dynamics = track.FokkerPlanck.fit(
                        pipeline.state_runs(model, shapes, frame_index))
            except ValueError as exc:
                raise CommandError(f"input: cannot learn dynamics from the sequence: {exc}"
                                   ) from None
            steps.update()
    with _all_or_nothing([out] + ([dyn_path] if dyn_path else [])):
        io.save(out, model)
        if dynamics is not None:
            io.save(dyn_path, dynamics)
    print(f"{type(model).__name__} from {len(shapes)} shapes of {shapes.shape[1]} landmarks: "
          f"{model.n_params} shape parameters" + (f", {model.k} patches" if args.model_type
                                                   == "hpdm" else ""))
    print(f"wrote {out}" + (f" and {dyn_path} ({type(dynamics).__name__})" if dynamics else ""))
    return 0


# --------------------------------------------------------------------------- track


def _records(states, fitness, patch):
    import numpy as np

    out = []
    for t, (s, f, p) in enumerate(zip(states, fitness, patch)):
        out.append({"frame": t, "tx": float(s[0]), "ty": float(s[1]),
                    "scale": float(np.exp(s[2])), "angle": float(s[3]),
                    "b": [float(v) for v in s[4:]], "patch": int(p), "fitness": float(f)})
    return out


def _csv_text(records) -> str:
    buf = _stdio.StringIO()
    n_b = len(records[0]["b"]) if records else 0
    w = csv.writer(buf)
    w.writerow(["frame", "tx", "ty", "scale", "angle", "patch", "fitness"]
               + [f"b{j}" for j in range(n_b)])
    for r in records:
        w.writerow([r["frame"], f"{r['tx']:.4f}", f"{r['ty']:.4f}", f"{r['scale']:.6f}",
                    f"{r['angle']:.6f}", r["patch"], f"{r['fitness']:.6f}"]
                   + [f"{v:.6f}" for v in r["b"]])
    return buf.getvalue()


def _init_state(model, frame, args):
    import numpy as np

    from . import pipeline
    from .image import extract_silhouette

    if args.init_pose is not None:
        try:
            tx, ty, scale, angle = (float(v) for v in args.init_pose.split(","))
        except ValueError:
            raise CommandError(f"--init-pose: expected tx,ty,scale,angle (four numbers), got "
                               f"{args.init_pose!r}") from None
        if not scale > 0 or not all(np.isfinite([tx, ty, scale, angle])):
            raise CommandError(f"--init-pose: expected finite values and scale > 0, got "
                               f"{args.init_pose!r}")
        return np.concatenate([[tx, ty, np.log(scale), angle], np.zeros(model.n_params)])
    sil = extract_silhouette(frame, model.n_landmarks, entry=_entry(args.entry))
    if sil.status != "ok":
        raise CommandError(f"--video: no silhouette in the first frame (status {sil.status!r}) "
                           "to start from; pass --init-pose tx,ty,scale,angle")
    return pipeline.initial_state(model, sil.landmarks)


def track(args) -> int:
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np

    from . import pipeline
    from . import track as track_
    from .image import ContourMeasure, read_frames, write_video
    from .io.internal import atomic_write

    out = _output_folder(args.out, "--out")
    model = _load_model(args.model)
    dynamics = _load_dynamics(args.dynamics)
    name = args.tracker or ("markov" if isinstance(dynamics, track_.MarkovDynamics)
                            else "fokker-planck")
    if name in ("markov", "hybrid") and not isinstance(dynamics, track_.MarkovDynamics):
        raise CommandError(f"--dynamics: the {name} tracker needs Markov dynamics (from "
                           "`jaxshape train --type hpdm` on a video); got "
                           + ("none" if dynamics is None else type(dynamics).__name__))
    if dynamics is not None and getattr(dynamics, "dim", None) not in (None,
                                                                        model.n_params + 4):
        raise CommandError(f"--dynamics: dynamics of state dimension {dynamics.dim} do not "
                           f"fit the model ({model.n_params} shape parameters + 4 pose)")
    for opt in ("particles", "budget"):
        if getattr(args, opt) < 1:
            raise CommandError(f"--{opt}: expected a positive integer, got {getattr(args, opt)}")
    if not 0.0 <= args.reseed < 1.0:
        raise CommandError(f"--reseed: expected a fraction in [0, 1), got {args.reseed}")
    if (args.reseed or args.confine) and name == "asm":
        raise CommandError("--reseed, --confine: expected a CONDENSATION tracker "
                           "(fokker-planck, markov or hybrid), got --tracker asm")
    options = dataclasses.replace(pipeline.OPTIONS, reseed=args.reseed,
                                  confine=bool(args.confine))
    src = _existing(args.video, "--video", "any")
    try:
        frames = read_frames(src, grey=True, max_frames=args.max_frames, progress=True)
    except (ValueError, OSError) as exc:
        raise CommandError(f"--video: {exc}") from None
    s0 = _init_state(model, frames[0], args)
    rec = pipeline.run_tracker(name, jax.random.key(args.seed), model,
                               jnp.asarray(frames, jnp.float32) / 255.0, s0, dynamics,
                               n_particles=args.particles, budget=args.budget,
                               # a whole outline is closed
                               measure=ContourMeasure(closed=args.entry == "none"),
                               options=options)
    records = _records(rec.states, rec.fitness, rec.patch)
    payload = {"model": str(args.model), "dynamics": args.dynamics, "tracker": name,
               "reseed": args.reseed, "confine": args.confine, "video": str(args.video),
               "n_frames": len(records), "seconds": rec.seconds, "frames": records}
    os.makedirs(out, exist_ok=True)
    paths = [out / "tracked.mp4", out / "track.csv", out / "track.json"]
    with _all_or_nothing(paths):
        shapes = np.asarray(rec.shapes)
        write_video(paths[0], frames, contours=list(shapes), landmarks=shapes,
                    closed=args.entry == "none", progress=True)
        with atomic_write(paths[1], "w") as f:
            f.write(_csv_text(records))
        with atomic_write(paths[2], "w") as f:
            json.dump(payload, f, indent=1)
    print(f"tracked {len(records)} frames with {name} in {rec.seconds:.1f} s (compile "
          f"included); mean fitness {np.nanmean(rec.fitness):.3f}")
    print(f"wrote {', '.join(str(p) for p in paths)}")
    return 0


# ------------------------------------------------------------------------ evaluate


def evaluate(args) -> int:
    import jax

    from . import eval
    from .io.internal import atomic_write

    model = _load_model(args.model)
    if args.json is not None:
        _output_file(args.json, "--json")
    if args.samples < 1:
        raise CommandError(f"--samples: expected a positive integer, got {args.samples}")
    shapes, _, _ = _input_shapes(args, n_landmarks=model.n_landmarks)
    if shapes.shape[1] != model.n_landmarks:
        raise CommandError(f"input: the shapes have {shapes.shape[1]} landmarks, the model "
                           f"{model.n_landmarks}")
    acc = eval.accuracy(model, shapes)
    spec = eval.specificity(jax.random.key(args.seed), model, shapes, n_samples=args.samples)
    result = {"model": str(args.model), "type": type(model).__name__,
              "n_shapes": int(len(shapes)), "accuracy_percent": float(acc.percent),
              "specificity_error": float(spec.error), "specificity_samples": args.samples,
              "seed": args.seed}
    print(f"{result['type']} on {result['n_shapes']} held-out shapes: accuracy error D̂ "
          f"{result['accuracy_percent']:.3f}% of the model's size (eq 4.8-4.9); specificity "
          f"error {result['specificity_error']:.3f} (eq 4.10, 90th percentile, "
          f"{args.samples} samples)")
    if args.json is not None:
        with atomic_write(args.json, "w") as f:
            json.dump(result, f, indent=2)
        print(f"wrote {args.json}")
    return 0


# ----------------------------------------------------------------------- reproduce


def benchmarks_dir() -> Path:
    """The checkout's `benchmarks/` folder (beside the `jaxshape` package), or the folder
    named by the `JAXSHAPE_BENCHMARKS` environment variable."""
    env = os.environ.get("JAXSHAPE_BENCHMARKS")
    return Path(env) if env else Path(__file__).resolve().parent.parent / "benchmarks"


def experiment_ids() -> list[str]:
    """The ids `jaxshape reproduce` accepts: the benchmark scripts' names (REPRODUCTION.md's
    ids, and the speed benchmarks)."""
    d = benchmarks_dir()
    if not d.is_dir():
        return []
    return sorted(p.stem for p in d.glob("*.py") if not p.name.startswith("_"))


def reproduce(args) -> int:
    ids = experiment_ids()
    if not ids:
        raise CommandError(f"ID: no benchmarks/ folder at {benchmarks_dir()} (run from a "
                           "checkout of jaxshape, or set JAXSHAPE_BENCHMARKS)")
    if args.id not in ids:
        raise CommandError(f"ID: unknown experiment {args.id!r}; expected one of "
                           f"{', '.join(ids)}")
    out = _output_folder(args.out, "--out")
    os.makedirs(out, exist_ok=True)
    j, p = out / f"{args.id}.json", out / f"{args.id}.png"
    cmd = [sys.executable, str(benchmarks_dir() / f"{args.id}.py"), "--json", str(j),
           "--plot", str(p), "--seed", str(args.seed)] + (["--quick"] if args.quick else [])
    print("running " + " ".join(cmd), flush=True)
    with _all_or_nothing([j, p]):
        code = subprocess.call(cmd, cwd=str(benchmarks_dir().parent))
        if code != 0:
            raise CommandError(f"ID: benchmarks/{args.id}.py exited with code {code}")
    made = [str(f) for f in (j, p) if f.exists()]
    print("wrote " + (" and ".join(made) if made else "nothing (the script writes no file)"))
    return 0
