"""A catalogue of bad inputs to the public API, shared by `tests/test_validation.py` (every
case must be rejected clearly) and `benchmarks/robustness.py` (which counts them).

Each case calls one public entry point with one thing wrong. A case passes when the call
raises `ValueError` (or a subclass) whose message names `argument` and, for array and
number arguments, says what was expected and what came (`expected ... got ...`). File
cases name the file instead, and a missing file may raise `FileNotFoundError` naming it; a
keyword given to the wrong entry point (a measurement setting passed to the ASM search
rather than in its `ContourMeasure`) names the keyword and where it belongs.
Command-line cases run `jaxshape.cli.main` in this process: they pass when it exits with
code 1 and its message names the option (or file). The fixtures are small and built once.
"""

from __future__ import annotations

import functools
import io as _io
import json
import os
import tempfile
import zipfile
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Case(NamedTuple):
    layer: str
    entry: str
    argument: str
    what: str
    call: Callable[[], object]
    names_only: bool = False


def verdict(case: Case) -> tuple[bool, str]:
    """Run one case: `(rejected clearly, the message or what went wrong instead)`."""
    try:
        case.call()
    except (ValueError, FileNotFoundError) as exc:
        msg = str(exc)
        if isinstance(exc, FileNotFoundError) and not case.names_only:
            return False, f"FileNotFoundError for a non-file argument: {msg}"
        if case.argument not in msg:
            return False, f"message does not name {case.argument!r}: {msg}"
        if not case.names_only and not ("expected" in msg and "got" in msg):
            return False, f"message lacks 'expected ... got ...': {msg}"
        return True, msg
    except Exception as exc:  # noqa: BLE001 - anything but a ValueError is a failure here
        return False, f"{type(exc).__name__} instead of ValueError: {exc}"
    return False, "accepted without error"


class Fixtures:
    """Small valid objects the cases spoil one argument of."""

    def __init__(self, folder: str):
        self.folder = folder

    @functools.cached_property
    def lamp(self):
        from jaxshape import data

        return np.asarray(data.lamp10(jax.random.key(0), n_examples=30).shapes)

    @functools.cached_property
    def pdm(self):
        from jaxshape import models

        return models.PDM.fit(self.lamp, 0.95)

    @functools.cached_property
    def hpdm(self):
        from jaxshape import models

        return models.HPDM.fit(jax.random.key(1), self.lamp, k=3)

    @functools.cached_property
    def pose(self):
        from jaxshape import geometry

        return geometry.Similarity2D.create(scale=1.0, angle=0.0, translation=(160.0, 120.0))

    @functools.cached_property
    def image(self):
        return np.zeros((64, 80), np.float32)

    @functools.cached_property
    def tracker(self):
        from jaxshape import track

        return track.Condensation(self.pdm, track.FokkerPlanck.untrained(self.pdm), 16)

    def write(self, name: str, content: bytes) -> str:
        path = os.path.join(self.folder, name)
        with open(path, "wb") as f:
            f.write(content)
        return path

    @functools.cached_property
    def model_file(self) -> str:
        from jaxshape import io

        path = os.path.join(self.folder, "pdm.npz")
        io.save(path, self.pdm)
        return path

    @functools.cached_property
    def pts_folder(self) -> str:
        from jaxshape import io

        folder = os.path.join(self.folder, "pts")
        os.makedirs(folder, exist_ok=True)
        for i, shape in enumerate(self.lamp):
            io.write_pts(os.path.join(folder, f"lamp{i:02d}.pts"), shape)
        return folder

    @functools.cached_property
    def video(self) -> str:
        from jaxshape import image

        path = os.path.join(self.folder, "tiny.mp4")
        frames = np.zeros((3, 48, 64), np.uint8)
        frames[:, 10:40, 20:44] = 200
        image.write_video(path, list(frames), fps=10)
        return path

    def empty_folder(self, name: str) -> str:
        path = os.path.join(self.folder, name)
        os.makedirs(path, exist_ok=True)
        return path

    def model_bytes(self) -> bytes:
        with open(self.model_file, "rb") as f:
            return f.read()

    def model_variant(self, name: str, header_edit) -> str:
        """A copy of the saved PDM whose JSON header `header_edit(dict)` changed."""
        src, dst = self.model_file, os.path.join(self.folder, name)
        with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
            for item in zin.namelist():
                blob = zin.read(item)
                if item.startswith("__header__"):
                    arr = np.load(_io.BytesIO(blob))
                    header = json.loads(str(arr))
                    header_edit(header)
                    buf = _io.BytesIO()
                    np.save(buf, np.asarray(json.dumps(header)))
                    blob = buf.getvalue()
                zout.writestr(item, blob)
        return dst


def cli(argv: list[str]) -> None:
    """Run `jaxshape ARGV` here; an exit code of 1 becomes a `ValueError` carrying its message
    (so `verdict` judges it like any other case); another code is an `AssertionError`."""
    import contextlib

    from jaxshape.cli import main

    err = _io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
        code = main(argv)
    if code == 1:
        raise ValueError(err.getvalue())
    raise AssertionError(f"jaxshape {' '.join(argv)} exited with {code}, not 1")


def _set(d: dict, path: tuple, value):
    for p in path[:-1]:
        d = d[p]
    d[path[-1]] = value


def cases(fx: Fixtures) -> list[Case]:
    from jaxshape import eval as ev
    from jaxshape import fit, geometry, image, io, mesh, models, pipeline, track

    lamp = lambda: fx.lamp  # noqa: E731
    nan_lamp = lambda: np.where(np.arange(fx.lamp.size).reshape(fx.lamp.shape) == 5,  # noqa: E731
                                np.nan, fx.lamp)
    key = jax.random.key(0)
    c = []

    def add(layer, entry, argument, what, call, names_only=False):
        c.append(Case(layer, entry, argument, what, call, names_only))

    # geometry
    add("geometry", "procrustes", "shapes", "one shape where a set is needed",
        lambda: geometry.procrustes(lamp()[0]))
    add("geometry", "procrustes", "shapes", "a NaN coordinate",
        lambda: geometry.procrustes(nan_lamp()))
    add("geometry", "procrustes", "shapes", "one example with every landmark at one point",
        lambda: geometry.procrustes(np.where(np.arange(30)[:, None, None] == 3, 7.0, lamp())))
    add("geometry", "procrustes", "weights", "one weight too few",
        lambda: geometry.procrustes(lamp(), np.ones(lamp().shape[1] - 1)))
    add("geometry", "procrustes", "scale", "an unknown scale option",
        lambda: geometry.procrustes(lamp(), scale="bogus"))
    add("geometry", "procrustes", "shapes", "strings for coordinates",
        lambda: geometry.procrustes(np.full((3, 4, 2), "a")))
    add("geometry", "estimate_similarity", "target", "a different landmark count",
        lambda: geometry.estimate_similarity(jnp.asarray(lamp()[0]), jnp.asarray(lamp()[0, :-1])))
    add("geometry", "resample_polyline", "n_points", "zero points",
        lambda: geometry.resample_polyline(jnp.asarray(lamp()[0]), 0))
    add("geometry", "landmark_weights", "shapes", "one example",
        lambda: geometry.landmark_weights(lamp()[:1]))
    # models
    add("models", "PDM.fit", "shapes", "one example (no variation to learn)",
        lambda: models.PDM.fit(lamp()[:1]))
    add("models", "PDM.fit", "shapes", "an infinite coordinate",
        lambda: models.PDM.fit(np.where(lamp() > 1e9, 0, lamp()) * np.array([np.inf, 1])))
    add("models", "PDM.fit", "variance", "a fraction above 1",
        lambda: models.PDM.fit(lamp(), 1.5))
    add("models", "PDM.fit", "n_modes", "more modes than examples - 1",
        lambda: models.PDM.fit(lamp(), n_modes=40))
    add("models", "PDM.fit", "limit", "an unknown limit",
        lambda: models.PDM.fit(lamp(), limit="sphere"))
    add("models", "PDM.to_params", "x", "a different landmark count",
        lambda: fx.pdm.to_params(jnp.asarray(lamp()[0, :-1])))
    add("models", "PDM.from_params", "b", "a parameter vector of the wrong length",
        lambda: fx.pdm.from_params(jnp.zeros(fx.pdm.n_params + 3)))
    add("models", "HPDM.fit", "k", "more patches than shapes",
        lambda: models.HPDM.fit(key, lamp(), k=31))
    add("models", "HPDM.fit", "key", "an int where a key is needed",
        lambda: models.HPDM.fit(0, lamp(), k=3))
    add("models", "HPDM.fit", "overlap", "a negative overlap",
        lambda: models.HPDM.fit(key, lamp(), k=3, overlap=-1.0))
    add("models", "kmeans", "k", "k = 0",
        lambda: models.kmeans(key, lamp().reshape(30, -1), 0))
    add("models", "kmeans", "k", "more clusters than points",
        lambda: models.kmeans(key, lamp().reshape(30, -1), 31))
    add("models", "kmeans", "data", "a NaN value",
        lambda: models.kmeans(key, nan_lamp().reshape(30, -1), 3))
    add("models", "fit_gmm", "k", "more components than points",
        lambda: models.fit_gmm(key, lamp().reshape(30, -1), 31))
    add("models", "PolynomialPDM.fit", "degree", "degree 0",
        lambda: models.PolynomialPDM.fit(lamp(), degree=0))
    add("models", "ConstraintSurface.fit", "k", "more patches than shapes",
        lambda: models.ConstraintSurface.fit(key, lamp(), k=40))
    add("models", "NearestExample.fit", "shapes", "a rank-2 array",
        lambda: models.NearestExample.fit(lamp()[0]))
    add("models", "HybridPDM.fit", "mapping", "a mapping for another landmark count",
        lambda: models.HybridPDM.fit(
            lamp()[:, :-1], models.HybridMapping.create(lamp().shape[1], polar={2: (1, 0)})))
    add("models", "pca", "data", "a rank-3 array",
        lambda: models.pca(lamp()))
    # image
    add("image", "fitness", "edges", "a colour (rank-3) image",
        lambda: image.fitness(np.zeros((64, 80, 3), np.float32), lamp()[0]))
    add("image", "fitness", "shapes", "3-D points",
        lambda: image.fitness(fx.image, np.zeros((10, 3), np.float32)))
    add("image", "fitness", "n_samples", "zero samples",
        lambda: image.fitness(fx.image, lamp()[0], n_samples=0))
    add("image", "fitness", "spacing", "a negative spacing",
        lambda: image.fitness(fx.image, lamp()[0], spacing=-1.0))
    add("image", "edge_image", "image", "strings for pixels",
        lambda: image.edge_image(np.full((8, 8), "x")))
    add("image", "fitness", "edges", "a complex image",
        lambda: image.fitness(np.zeros((64, 80), np.complex64), lamp()[0]))
    add("image", "edge_image", "image", "a rank-1 array",
        lambda: image.edge_image(np.zeros(64, np.float32)))
    add("image", "edge_image", "image", "an infinite pixel",
        lambda: image.edge_image(np.where(np.eye(64, 80) > 0, np.inf, fx.image)))
    add("fit", "asm_track", "frames", "a NaN pixel in one frame",
        lambda: fit.asm_track(fx.pdm, np.stack([fx.image, np.full_like(fx.image, np.nan)]),
                              fx.pose))
    add("image", "edge_image", "sigma", "a negative blur",
        lambda: image.edge_image(fx.image, sigma=-1.0))
    add("image", "render_shape", "size", "a negative size",
        lambda: image.render_shape(key, lamp()[0], (-5, 10)))
    add("image", "render_shape", "key", "a float where a key is needed",
        lambda: image.render_shape(1.5, lamp()[0]))
    add("image", "pyramid", "levels", "zero levels",
        lambda: image.pyramid(fx.image, 0))
    add("image", "extract_silhouette", "frame", "a rank-1 array",
        lambda: image.extract_silhouette(np.zeros(100, np.uint8)))
    add("image", "extract_silhouette", "n_landmarks", "two landmarks",
        lambda: image.extract_silhouette(np.zeros((64, 80), np.uint8), 2))
    add("image", "read_frames", "missing.mp4", "a missing video",
        lambda: image.read_frames(os.path.join(fx.folder, "missing.mp4")), True)
    add("image", "ContourMeasure", "n_samples", "an even number of samples",
        lambda: image.ContourMeasure(n_samples=4))
    add("image", "ContourMeasure", "smooth", "a negative smoothing",
        lambda: image.ContourMeasure(smooth=-1))
    add("image", "ContourMeasure", "spacing", "zero spacing",
        lambda: image.ContourMeasure(spacing=0.0))
    add("image", "ContourMeasure", "polarity", "a polarity of 2",
        lambda: image.ContourMeasure(polarity=2))
    add("image", "ContourMeasure.prepare", "image", "a NaN pixel",
        lambda: image.ContourMeasure().prepare(np.where(np.eye(64, 80) > 0, np.nan, fx.image)))
    # fit
    add("fit", "asm", "model", "an array where a model is needed",
        lambda: fit.asm(lamp()[0], fx.image, fx.pose))
    add("fit", "asm", "image", "a rank-1 image",
        lambda: fit.asm(fx.pdm, np.zeros(100, np.float32), fx.pose))
    add("fit", "asm", "pose", "a tuple where a Similarity2D is needed",
        lambda: fit.asm(fx.pdm, fx.image, (1.0, 0.0, 0.0, 0.0)))
    add("fit", "asm", "b", "the wrong number of shape parameters",
        lambda: fit.asm(fx.pdm, fx.image, fx.pose, jnp.zeros(fx.pdm.n_params + 1)))
    add("fit", "asm", "n_iter", "zero iterations",
        lambda: fit.asm(fx.pdm, fx.image, fx.pose, n_iter=0))
    add("fit", "asm", "weighting", "an unknown weighting",
        lambda: fit.asm(fx.pdm, fx.image, fx.pose, weighting="heavy"))
    add("fit", "asm_track", "frames", "one frame without the time axis",
        lambda: fit.asm_track(fx.pdm, fx.image, fx.pose))
    add("fit", "refine", "energy", "an unknown energy",
        lambda: fit.refine(fx.pdm, fx.image, fx.pose, energy="entropy"))
    add("fit", "refine", "solver", "an unknown solver",
        lambda: fit.refine(fx.pdm, fx.image, fx.pose, solver="newton"))
    add("fit", "asm", "n_samples", "a measurement setting given to the search",
        lambda: fit.asm(fx.pdm, fx.image, fx.pose, n_samples=21), True)
    add("fit", "asm", "measure", "a string where a ContourMeasure is needed",
        lambda: fit.asm(fx.pdm, fx.image, fx.pose, measure="x"))
    # track
    add("track", "Condensation", "n_particles", "zero particles",
        lambda: track.Condensation(fx.pdm, track.FokkerPlanck.untrained(fx.pdm), 0))
    add("track", "CondensationOptions", "resampling", "an unknown resampler",
        lambda: track.CondensationOptions(resampling="roulette"))
    add("track", "CondensationOptions", "likelihood", "an unknown likelihood",
        lambda: track.CondensationOptions(likelihood="x"))
    add("track", "CondensationOptions", "reseed", "a reseeded fraction of 1",
        lambda: track.CondensationOptions(reseed=1.0))
    add("track", "Condensation", "measure", "a string where a ContourMeasure is needed",
        lambda: track.Condensation(fx.pdm, track.FokkerPlanck.untrained(fx.pdm), 8,
                                   measure="x"))
    add("track", "Condensation", "options", "a dict where CondensationOptions are needed",
        lambda: track.Condensation(fx.pdm, track.FokkerPlanck.untrained(fx.pdm), 8,
                                   options={"likelihood": "exponential"}))
    add("track", "Condensation.run", "key", "an int where a key is needed",
        lambda: fx.tracker.run(0, np.zeros((2, 64, 80), np.float32)))
    add("track", "Condensation.run", "frames", "a rank-2 frame array",
        lambda: fx.tracker.run(key, fx.image))
    add("track", "Condensation.run", "init", "a population of the wrong size",
        lambda: fx.tracker.run(key, np.zeros((2, 64, 80), np.float32),
                               track.particles(jnp.zeros((5, 4 + fx.pdm.n_params)))))
    add("track", "particles", "s", "a NaN state",
        lambda: track.particles(jnp.full((4, 6), jnp.nan)))
    add("track", "multinomial", "n", "zero draws",
        lambda: track.multinomial(key, jnp.zeros(4), 0))
    add("track", "systematic", "log_weights", "a rank-2 weight array",
        lambda: track.systematic(key, jnp.zeros((2, 4)), 4))
    add("track", "FokkerPlanck.fit", "sequences", "a rank-1 sequence",
        lambda: track.FokkerPlanck.fit(np.zeros(10, np.float32)))
    add("track", "MarkovDynamics.fit", "hpdm", "a PDM where an HPDM is needed",
        lambda: track.MarkovDynamics.fit(fx.pdm, [lamp()]))
    add("track", "hybrid_tracker", "budget", "a negative ASM budget",
        lambda: track.hybrid_tracker(fx.pdm, track.FokkerPlanck.untrained(fx.pdm), 8,
                                     budget=-1))
    add("track", "run_sequences", "frames", "two sequences for one key",
        lambda: track.run_sequences(fx.tracker, jax.random.split(key, 1),
                                    np.zeros((2, 2, 64, 80), np.float32),
                                    track.particles(jnp.zeros((16, 4 + fx.pdm.n_params)))))
    # io
    add("io", "read_pts", "missing.pts", "a missing file",
        lambda: io.read_pts(os.path.join(fx.folder, "missing.pts")), True)
    add("io", "read_pts", "bad.pts", "a point line with one number",
        lambda: io.read_pts(fx.write("bad.pts", b"version: 1\nn_points: 1\n{\n1.0\n}\n")), True)
    add("io", "write_pts", "points", "3-D points",
        lambda: io.write_pts(os.path.join(fx.folder, "out.pts"), np.zeros((4, 3))))
    add("io", "read_asf", "bad.asf", "a count line that is not a number",
        lambda: io.read_asf(fx.write("bad.asf", b"# c\nmany\n")), True)
    add("io", "save", "model", "an array where a model is needed",
        lambda: io.save(os.path.join(fx.folder, "m.npz"), lamp()))
    add("io", "save", "no/such", "a folder that does not exist",
        lambda: io.save(os.path.join(fx.folder, "no", "such", "m.npz"), fx.pdm), True)
    add("io", "load", "random.npz", "random bytes",
        lambda: io.load(fx.write("random.npz", np.random.default_rng(0).bytes(512))), True)
    add("io", "load", "truncated.npz", "a model file cut in half",
        lambda: io.load(fx.write("truncated.npz", fx.model_bytes()[:600])),
        True)
    add("io", "load", "expected_type", "a PDM file loaded as an HPDM",
        lambda: io.load(fx.model_file, models.HPDM))
    add("io", "load", "version.npz", "a future format version",
        lambda: io.load(fx.model_variant(
            "version.npz", lambda h: _set(h, ("format_version",), 99))), True)
    add("io", "load", "type.npz", "an unknown model type",
        lambda: io.load(fx.model_variant(
            "type.npz", lambda h: _set(h, ("model_type",), "Nonesuch"))), True)
    add("io", "load", "shape.npz", "an array of the wrong shape",
        lambda: io.load(fx.model_variant(
            "shape.npz", lambda h: _set(h, ("fields", "mean", "shape"), [3, 3]))), True)
    # eval
    add("eval", "accuracy", "test_shapes", "a different landmark count",
        lambda: ev.accuracy(fx.pdm, lamp()[:, :-1]))
    add("eval", "specificity", "n_samples", "zero samples",
        lambda: ev.specificity(key, fx.pdm, lamp(), n_samples=0))
    add("eval", "contour_distance", "outline", "a rank-3 outline",
        lambda: ev.contour_distance(lamp()[0], lamp()))
    add("eval", "tracked_fraction", "threshold", "a negative threshold",
        lambda: ev.tracked_fraction(np.ones(5), -1.0))
    # mesh
    add("mesh", "simplex_sphere", "frequency", "frequency 0",
        lambda: mesh.simplex_sphere(0))
    add("mesh", "fit_simplex_mesh", "volume", "a 2-D volume",
        lambda: mesh.fit_simplex_mesh(np.zeros((8, 8), np.float32), *mesh.simplex_sphere(2)))
    # pipeline
    add("pipeline", "make_tracker", "name", "an unknown tracker",
        lambda: pipeline.make_tracker("kalman", fx.pdm))
    add("pipeline", "make_tracker", "dynamics", "the Markov tracker without dynamics",
        lambda: pipeline.make_tracker("markov", fx.hpdm))
    # command line (names_only: the message names the option or file)
    out = lambda name: os.path.join(fx.folder, name)  # noqa: E731
    add("cli", "train", "--video", "a missing video",
        lambda: cli(["train", "--video", out("none.mp4"), "--out", out("m1.npz")]), True)
    add("cli", "train", "exactly one of", "two inputs at once",
        lambda: cli(["train", "--video", fx.video, "--pts", fx.pts_folder, "--out",
                     out("m2.npz")]), True)
    add("cli", "train", "no .pts files", "an empty folder",
        lambda: cli(["train", "--pts", fx.empty_folder("empty"), "--out", out("m3.npz")]),
        True)
    add("cli", "train", "--out", "an output folder that does not exist",
        lambda: cli(["train", "--pts", fx.pts_folder, "--out", out("no/such/m.npz")]), True)
    add("cli", "train", "--patches", "more patches than shapes",
        lambda: cli(["train", "--pts", fx.pts_folder, "--type", "hpdm", "--patches", "99",
                     "--out", out("m4.npz")]), True)
    add("cli", "track", "--model", "random bytes as the model",
        lambda: cli(["track", "--model", fx.write("junk.npz", os.urandom(300)), "--video",
                     fx.video, "--out", out("t1")]), True)
    add("cli", "track", "--particles", "zero particles",
        lambda: cli(["track", "--model", fx.model_file, "--video", fx.video, "--out",
                     out("t2"), "--particles", "0"]), True)
    add("cli", "track", "--init-pose", "a pose with a word in it",
        lambda: cli(["track", "--model", fx.model_file, "--video", fx.video, "--out",
                     out("t3"), "--init-pose", "1,2,zero,0"]), True)
    add("cli", "track", "--reseed", "a reseeded fraction above 1",
        lambda: cli(["track", "--model", fx.model_file, "--video", fx.video, "--out",
                     out("t4"), "--reseed", "1.5"]), True)
    add("cli", "evaluate", "landmarks", "shapes with another landmark count",
        lambda: cli(["evaluate", "--model", fx.model_file, "--pts",
                     _other_landmarks(fx)]), True)
    add("cli", "reproduce", "unknown experiment", "an unknown experiment id",
        lambda: cli(["reproduce", "fig9_9", "--out", out("r")]), True)
    return c


def _other_landmarks(fx) -> str:
    from jaxshape import io

    folder = fx.empty_folder("pts9")
    for i, shape in enumerate(fx.lamp[:5]):
        io.write_pts(os.path.join(folder, f"s{i}.pts"), shape[:9])
    return folder


def run_all(folder: str | None = None) -> list[tuple[Case, bool, str]]:
    """Every case with its verdict, in a fresh temporary folder unless one is given."""
    if folder is None:
        with tempfile.TemporaryDirectory() as tmp:
            return run_all(tmp)
    fx = Fixtures(folder)
    return [(case, *verdict(case)) for case in cases(fx)]
