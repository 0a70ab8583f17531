"""CONDENSATION speed: time per frame, compile time and memory, JAX beside NumPy (the
CONDENSATION issue's measurements).

Workload: P particles (P = 150, 1,000, 10,000, 100,000; 50 and 150 with --quick) of a
PDM with N = 100 landmarks and t = 16 modes (random harmonic blobs, as in perf_fitness's ASM
timing), K = 21 fitness samples per landmark, 320x240 frames (the model rendered with blur
1 px and noise 0.02). One frame of `jaxshape.track.Condensation` (systematic resampling,
a Gaussian random-walk propagation defined here, the PDM's box constraint, the fitness,
the log weights, the modal and eq 2.14 mean estimates with the mean shape's fitness and the
ESS, and the frame's smoothing and edge image), compiled once per P; rows:

- JAX: the warm time of one compiled step (median), its compile time (measured separately,
  from `lower().compile()`), and its memory: XLA's temporary buffers
  (`compiled.memory_analysis()`), and the population's bytes (`s`, `s_prev`, `patch`, log
  weights).
- NumPy: the same step written as a careful NumPy user would: systematic resampling by a
  float64 `cumsum` + `searchsorted`, the same random walk, `np.clip` for the box constraint,
  OpenCV smoothing for the edge image, and `perf_fitness.numpy_fitness` (vectorised in
  cache-sized chunks of 32 shapes) for the fitness; and the ratio NumPy / JAX.

The fitness of the same population from both agrees to float32 rounding (printed). The run
also times the three resamplers on 10^6 weights (10^4 with --quick) beside NumPy's float64
cumsum + searchsorted.
Usage: python benchmarks/perf_condensation.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import functools
import os
import time

import _common
import cv2
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float
from perf_fitness import numpy_fitness

from jaxshape import image, models, track
from jaxshape.geometry import Similarity2D

SIZE = (240, 320)
N_LANDMARKS = 100
N_MODES = 16
N_SAMPLES = 21
POSE_SD = (2.0, 2.0, 0.02, 0.02)  # px, px, log-scale, radians per frame
SHAPE_SD = 0.1  # of each mode's s.d. per frame


class RandomWalk(track.AbstractDynamics):
    """A zero-velocity Gaussian random walk, `s' = s + sd * ω` (eq 2.13 with A = I, B
    diagonal): the thesis's "untrained" Fokker-Planck propagation (§5.4)."""

    sd: Float[Array, " d"]

    @property
    def dim(self) -> int:
        return self.sd.shape[0]

    def propagate(self, key, particle):
        s = particle.s + self.sd * jax.random.normal(key, particle.s.shape, particle.s.dtype)
        return track.Particles(s, particle.s, particle.patch)


def blob_pdm(seed: int):
    """A PDM of 400 random harmonic blobs, N = 100 landmarks, t = 16 modes, in pixels. The
    blobs are centred and unrotated by construction, so the PCA is taken as they are (in
    NumPy; `models.PDM.fit` would align them first)."""
    theta = np.linspace(0, 2 * np.pi, N_LANDMARKS, endpoint=False)
    coef = 0.04 * np.random.default_rng(seed).normal(size=(400, 2 * N_MODES))
    harm = np.arange(2, N_MODES + 2)
    radius = 1 + coef[:, :N_MODES] @ np.cos(harm[:, None] * theta) + coef[:, N_MODES:] @ (
        np.sin(harm[:, None] * theta))
    shapes = 70 * np.stack([radius * np.cos(theta), -radius * np.sin(theta)], -1)
    x = shapes.reshape(len(shapes), -1)
    mean = x.mean(0)
    _, sv, vt = np.linalg.svd(x - mean, full_matrices=False)
    var = sv**2 / (len(x) - 1)
    f32 = functools.partial(jnp.asarray, dtype=jnp.float32)
    return models.PDM(mean=f32(mean.reshape(-1, 2)), modes=f32(vt[:N_MODES].T),
                      variances=f32(var[:N_MODES]), eigenvalues=f32(var))


def scene(key, pdm):
    """A frame with the model instance `b = 0.5 sd` at the image centre, and its state."""
    pose = Similarity2D.create((160.0, 120.0), 1.0, 0.0)
    b = 0.5 * pdm.sd
    frame = image.render_shape(key, pose.apply(pdm.from_params(b)), SIZE, blur=1.0, noise=0.02)
    return frame, track.state_vector(pose, b)


# ---------------------------------------------------------------------------------------
# The NumPy step.


def numpy_edges(frame, smooth=1.0, full_strength=0.25):
    """`jaxshape.image.edge_image` of the smoothed frame, with OpenCV and NumPy."""
    g = cv2.GaussianBlur(frame.astype(np.float32), (0, 0), smooth, borderType=cv2.BORDER_REPLICATE)
    p = np.pad(g, 1, mode="edge")
    gx = 0.5 * (p[1:-1, 2:] - p[1:-1, :-2])
    gy = 0.5 * (p[2:, 1:-1] - p[:-2, 1:-1])
    return np.minimum(np.sqrt(gx * gx + gy * gy) / full_strength, 1.0).astype(np.float32)


def numpy_shapes(mean, modes, s):
    """`jaxshape.track.shapes_of` in NumPy: `(P, d)` states to `(P, N, 2)` image shapes."""
    x = mean[None] + (s[:, 4:] @ modes.T).reshape(s.shape[0], -1, 2)
    scale, angle = np.exp(s[:, 2]), s[:, 3]
    c, sn = np.cos(angle) * scale, np.sin(angle) * scale
    xs = c[:, None] * x[..., 0] - sn[:, None] * x[..., 1] + s[:, 0:1]
    ys = sn[:, None] * x[..., 0] + c[:, None] * x[..., 1] + s[:, 1:2]
    return np.stack([xs, ys], -1).astype(np.float32)


def numpy_step(rng, s, log_w, frame, mean, modes, sd, limit):
    """One CONDENSATION frame in NumPy; returns the new states, log weights, fitness and
    the estimates."""
    p = s.shape[0]
    w = np.exp(log_w.astype(np.float64) - log_w.max())
    c = np.cumsum(w)
    c /= c[-1]
    index = np.minimum(np.searchsorted(c, (rng.random() + np.arange(p)) / p, side="right"),
                       p - 1)
    s = s[index] + sd * rng.standard_normal(s.shape).astype(np.float32)
    s[:, 4:] = np.clip(s[:, 4:], -limit, limit)
    edges = numpy_edges(frame)
    f = numpy_fitness(edges, numpy_shapes(mean, modes, s))
    log_w = np.log(np.maximum(f, np.finfo(np.float32).tiny))
    wn = np.exp(log_w - log_w.max())
    wn /= wn.sum()
    best = int(np.argmax(log_w))
    mean_state = wn @ s
    mean_fitness = numpy_fitness(edges, numpy_shapes(mean, modes, mean_state[None]))[0]
    return s, log_w, f, {"modal": s[best], "mean": mean_state, "mean_fitness": mean_fitness,
                         "ess": 1.0 / np.sum(wn * wn)}


def time_numpy(fn, repeats: int) -> dict:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    samples.sort()
    return {"median_s": samples[len(samples) // 2], "min_s": samples[0], "repeats": repeats}


# ---------------------------------------------------------------------------------------


def measure(p: int, pdm, frame, truth, key, quick: bool) -> dict:
    sd = jnp.concatenate([jnp.asarray(POSE_SD, jnp.float32), SHAPE_SD * pdm.sd])
    tracker = track.Condensation(pdm, RandomWalk(sd), n_particles=p)
    k_init, k_step = jax.random.split(key)
    population = tracker.init(k_init, truth[:2], 6.0, scale=(0.95, 1.05), angle=(-0.05, 0.05))
    log_w = jnp.zeros((p,), jnp.float32)
    frame_j = jnp.asarray(frame)

    def step(key, population, log_w, frame):  # the tracker (model, dynamics) closed over
        return tracker._step(key, population, log_w, tracker._prepare(frame))

    t0 = time.perf_counter()
    compiled = jax.jit(step).lower(k_step, population, log_w, frame_j).compile()
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    args = (k_step, population, log_w, frame_j)
    reps = 3 if (quick or p >= 100_000) else 9
    t = _common.time_call(compiled, *args, repeats=reps)
    moved, _, f_moved, _ = compiled(*args)

    # NumPy, on the same population
    rng = np.random.default_rng(0)
    s_np = np.asarray(population.s)
    lw_np = np.zeros(p, np.float32)
    mean_np, modes_np = np.asarray(pdm.mean), np.asarray(pdm.modes)
    sd_np, limit = np.asarray(sd), np.asarray(pdm.n_sd * pdm.sd)
    frame_np = np.asarray(frame, np.float32)
    t_np = time_numpy(lambda: numpy_step(rng, s_np, lw_np, frame_np, mean_np, modes_np, sd_np,
                                         limit), repeats=1 if p >= 100_000 else reps)
    # agreement of the two fitness functions on one population (the JAX step's own)
    edges = numpy_edges(frame_np)
    f_ref = numpy_fitness(edges, numpy_shapes(mean_np, modes_np, np.asarray(moved.s)))
    d = tracker.dim
    population_bytes = p * (2 * d * 4 + 4 + 4)
    return {
        "particles": p,
        "jax_median_s": t["median_s"], "jax_min_s": t["min_s"], "compile_s": compile_s,
        "numpy_median_s": t_np["median_s"], "numpy_min_s": t_np["min_s"],
        "ratio_numpy_over_jax": t_np["median_s"] / t["median_s"],
        "temp_bytes": int(getattr(mem, "temp_size_in_bytes", 0) or 0),
        "argument_bytes": int(getattr(mem, "argument_size_in_bytes", 0) or 0),
        "output_bytes": int(getattr(mem, "output_size_in_bytes", 0) or 0),
        "population_bytes": population_bytes,
        "fitness_max_abs_diff": float(np.max(np.abs(np.asarray(f_moved) - f_ref))),
        "mean_fitness": float(np.mean(np.asarray(f_moved))),
    }


def measure_resampling(n: int, key) -> dict:
    """The three resamplers on `n` log-normal weights (warm, jitted with `n` static), beside
    NumPy's float64 `cumsum` + `searchsorted` for systematic pointers."""
    lw = jnp.asarray((2.0 * np.random.default_rng(0).normal(size=n)).astype(np.float32))
    out = {}
    for name, fn in track.RESAMPLERS.items():
        t = _common.time_call(jax.jit(fn, static_argnums=2), key, lw, n, repeats=5)
        out[name] = {"median_s": t["median_s"], "compile_s": t["first_call_s"] - t["median_s"]}
    lw_np = np.asarray(lw)
    rng = np.random.default_rng(0)

    def numpy_systematic():
        c = np.cumsum(np.exp(lw_np.astype(np.float64) - lw_np.max()))
        return np.searchsorted(c / c[-1], (rng.random() + np.arange(n)) / n, side="right")

    out["numpy_systematic"] = time_numpy(numpy_systematic, repeats=5)
    return out


def mib(b: float) -> str:
    return f"{b / 2**20:.2f}"


def main():
    args = _common.parser(__doc__.splitlines()[0]).parse_args()
    sizes = [50, 150] if args.quick else [150, 1_000, 10_000, 100_000]
    weights_exp = 4 if args.quick else 6   # resampling 10^weights_exp weights
    key = jax.random.key(args.seed)
    k_frame, k_run = jax.random.split(key)
    pdm = blob_pdm(args.seed)
    frame, truth = scene(k_frame, pdm)
    rows, results = [], []
    for p in sizes:
        r = measure(p, pdm, frame, truth, k_run, args.quick)
        results.append(r)
        rows.append([f"{p:,}", f"{1e3 * r['jax_median_s']:.2f}", f"{r['compile_s']:.2f}",
                     f"{1e3 * r['numpy_median_s']:.2f}", f"{r['ratio_numpy_over_jax']:.1f}",
                     mib(r["temp_bytes"]), mib(r["population_bytes"]),
                     f"{p / r['jax_median_s']:,.0f}"])
    print(f"CONDENSATION, one frame: P particles, PDM N = {N_LANDMARKS}, t = {N_MODES}, "
          f"K = {N_SAMPLES} samples, {SIZE[1]}x{SIZE[0]} frames, systematic resampling; "
          f"medians of warm calls; jax {jax.__version__}, {os.cpu_count()} CPUs, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}")
    print(_common.table(rows, ["particles", "JAX ms/frame", "compile s", "NumPy ms/frame",
                               "NumPy / JAX", "XLA temp MiB", "population MiB",
                               "particles/s"]))
    diff = max(r["fitness_max_abs_diff"] for r in results)
    print(f"fitness, JAX vs NumPy on the same population: max |difference| {diff:.1e}")
    resampling = measure_resampling(10**weights_exp, k_run)
    print(f"resampling 10^{weights_exp} log-normal weights (double-float accumulation), ms: "
          + ", ".join(f"{name} {1e3 * r['median_s']:.1f}" for name, r in resampling.items()))
    ratios = [r["ratio_numpy_over_jax"] for r in results]
    at = results[-1]
    outcome = (f"outcome: {at['particles']:,} particles in {1e3 * at['jax_median_s']:.1f} ms "
               f"per frame ({at['ratio_numpy_over_jax']:.1f}x the NumPy step); JAX faster at "
               f"{sum(x > 1 for x in ratios)} of {len(ratios)} sizes")
    held = {"jax_faster_than_numpy_at_every_size": all(x > 1 for x in ratios),
            "fitness_agrees_with_numpy": diff < 1e-3}

    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.loglog(sizes, [1e3 * r["jax_median_s"] for r in results], "o-", label="jaxshape")
        ax.loglog(sizes, [1e3 * r["numpy_median_s"] for r in results], "^-", label="NumPy")
        ax.set_xlabel("particles")
        ax.set_ylabel("ms per frame")
        ax.set_title("CONDENSATION step")
        ax.legend()
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")
    print(outcome)

    _common.write_json(args.json, {
        "experiment": "perf_condensation",
        "params": {"sizes": sizes, "n_landmarks": N_LANDMARKS, "n_modes": N_MODES,
                   "n_samples": N_SAMPLES, "image": SIZE, "pose_sd": POSE_SD,
                   "shape_sd": SHAPE_SD, "resampling": "systematic", "seed": args.seed,
                   "quick": args.quick},
        "results": results, f"resampling_1e{weights_exp}": resampling, "outcome": outcome,
        "held": held,
    })


if __name__ == "__main__":
    main()
