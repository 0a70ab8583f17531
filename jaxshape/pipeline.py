"""Train-and-track steps shared by the `jaxshape` commands, the demo and the Chapter 5
benchmarks: the shape-parameter runs the dynamics learn from, a tracker's starting state
and population, and one call that runs any of the four trackers over a sequence.

The four trackers (`TRACKERS`), all on the same model and frames:

- `"asm"`: `fit.asm_track`, each frame started from the last (§2.2.3);
- `"fokker-planck"`: CONDENSATION with the untrained Fokker-Planck dynamics of §5.4 (zero
  velocity, a Gaussian spread), or the dynamics given when they are a `FokkerPlanck`;
- `"markov"`: CONDENSATION with the learned patch-to-patch Markov dynamics (eq 5.4);
- `"hybrid"`: the §5.5 hybrid tracker, CONDENSATION with a shared ASM budget per frame.

Every tracker's output is a `TrackRecord`: per frame the state `(t_x, t_y, log s, θ, b)`,
the shape in the image, its fitness and its HPDM patch.
"""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import fit, image, models, track
from ._names import TRACKERS
from ._validation import check_positive_int

# The §4.4.4 / §5.4 hand set-up: 100 equally spaced landmarks, an HPDM of 20 patches on the
# global PCA keeping 95% of the variance, patch overlap 1.5.
N_LANDMARKS = 100
K_PATCHES = 20
VARIANCE = 0.95
OVERLAP = 1.5
# The §5.4-5.5 settings the Chapter 5 benchmarks use (pose noise per frame in px, px,
# log-scale and radians; a sharp exponential likelihood on the contour fitness).
POSE_SD = (1.5, 1.5, 0.01, 0.02)
OPTIONS = track.CondensationOptions(likelihood="exponential", temperature=0.05)
# The hand's outline is open at the wrist.
MEASURE = image.ContourMeasure(closed=False)


class TrackRecord(eqx.Module):
    """One tracker's output over `T` frames (NumPy arrays).

    - `states`: `(T, 4 + t)` the estimate's state `(t_x, t_y, log s, θ, b)` (CONDENSATION:
      the modal particle's).
    - `shapes`: `(T, N, 2)` the estimate in the image.
    - `fitness`: `(T,)` its contour fitness.
    - `patch`: `(T,)` its HPDM patch (`-1` where the model has none).
    - `seconds`: the wall time of the run, compile included.
    """

    states: np.ndarray
    shapes: np.ndarray
    fitness: np.ndarray
    patch: np.ndarray
    seconds: float


# Compiled once per model type and size: run op by op, each of these compiles (the first time)
# and dispatches every primitive of the model's alignment and fitting separately, a hundred
# small programs that cost seconds where the whole function is one.
@eqx.filter_jit
def _aligned_params(model, shapes):
    return jax.vmap(lambda x: model.to_params(model.align(x)[0]))(shapes)


@eqx.filter_jit
def _fitted_state(model, points):
    b, pose = model.fit_points(points)
    return track.state_vector(pose, b)


@eqx.filter_jit
def _memberships(model, b):
    return jax.vmap(model.membership)(b)


def fit_hpdm(key, shapes, k: int = K_PATCHES, overlap: float = OVERLAP,
             variance: float = VARIANCE) -> models.HPDM:
    """The HPDM of the hand set-up: `models.HPDM.fit(key, shapes, k, overlap,
    variance=variance)` with the defaults above."""
    return models.HPDM.fit(key, shapes, k, overlap, variance=variance)


def consecutive_runs(frame_index, min_length: int = 4) -> list[np.ndarray]:
    """Indices into `frame_index` `(E,)` (increasing frame numbers) split into runs of
    consecutive frames (a missing frame, e.g. a failed silhouette, breaks a run), keeping
    runs of at least `min_length` frames."""
    frame_index = np.asarray(frame_index)
    if frame_index.ndim != 1:
        raise ValueError(f"frame_index: expected a (E,) array, got shape {frame_index.shape}")
    min_length = check_positive_int(min_length, "min_length")
    breaks = np.flatnonzero(np.diff(frame_index) != 1) + 1
    return [r for r in np.split(np.arange(len(frame_index)), breaks) if len(r) >= min_length]


def _check_one_frame_per_shape(shapes, frame_index) -> None:
    if np.ndim(shapes) != 3 or np.shape(frame_index) != (np.shape(shapes)[0],):
        raise ValueError(f"frame_index: expected one frame per shape of the (E, N, 2) shapes "
                         f"{tuple(np.shape(shapes))}, got shape {np.shape(frame_index)}")


def parameter_runs(model, shapes, frame_index, min_length: int = 4) -> list[np.ndarray]:
    """The training shapes' parameters `b` in runs of consecutive frames
    (`consecutive_runs`): the sequences `MarkovDynamics.fit` learns from.

    **Arguments:** `model` (any shape model), `shapes` `(E, N, 2)`, `frame_index` `(E,)`
    each shape's frame (increasing); `min_length` a positive integer.
    """
    shapes = jnp.asarray(shapes, jnp.float32)
    _check_one_frame_per_shape(shapes, frame_index)
    runs = consecutive_runs(frame_index, min_length)
    b = np.asarray(_aligned_params(model, shapes))
    return [b[r] for r in runs]


def state_runs(model, shapes, frame_index, min_length: int = 4) -> list[np.ndarray]:
    """The training shapes' state vectors `(t_x, t_y, log s, θ, b)` (`track.state_sequence`)
    in runs of consecutive frames: the sequences `FokkerPlanck.fit` learns from."""
    shapes = np.asarray(shapes, np.float32)
    _check_one_frame_per_shape(shapes, frame_index)
    return [np.asarray(track.state_sequence(model, shapes[r]))
            for r in consecutive_runs(frame_index, min_length)]


def fit_markov(model, shapes, frame_index, min_length: int = 4) -> track.MarkovDynamics:
    """The Markov dynamics of an HPDM learned from a training sequence's shapes (in
    `state_runs`), with the pose of each move between patches learned and applied on a
    jump (`MarkovDynamics.fit(jump_pose=True)`: a shape's pose jumps with it when its
    outline changes suddenly; docs/reproduction.md) and the pose noise `POSE_SD`."""
    runs = state_runs(model, shapes, frame_index, min_length)
    return track.MarkovDynamics.fit(model, runs, pose_sd=POSE_SD, jump_pose=True)


def initial_state(model, landmarks) -> np.ndarray:
    """`(4 + t,)` the state whose model instance best fits image landmarks `(N, 2)` (e.g.
    the first frame's silhouette): pose and constrained `b` by `fit_points`."""
    pts = jnp.asarray(landmarks, jnp.float32)
    if pts.shape != model.mean.shape or not bool(jnp.all(jnp.isfinite(pts))):
        raise ValueError(f"landmarks: expected finite points of shape {model.mean.shape}, got "
                         f"shape {pts.shape}")
    return np.asarray(_fitted_state(model, pts))


def initial_population(model, s0, n: int) -> track.Particles:
    """`n` particles at state `s0` (every tracker starts from the same state), each in the
    patch of its shape when the model has patches."""
    n = check_positive_int(n, "n")
    s = jnp.broadcast_to(jnp.asarray(s0, jnp.float32), (n, np.shape(s0)[-1]))
    return track.particles(s, _memberships(model, s[:, track.POSE_DIM:]))


def make_tracker(name: str, model, dynamics=None, *, n_particles: int = 100, budget: int = 50,
                 measure=MEASURE, options=OPTIONS, pose_sd=POSE_SD):
    """The CONDENSATION tracker called `name` (one of `TRACKERS` but `"asm"`). `dynamics`:
    the learned `MarkovDynamics` for `"markov"` and `"hybrid"`; for `"fokker-planck"` a
    `FokkerPlanck` or None (the untrained one, with `pose_sd`). `measure`: a
    `jaxshape.image.ContourMeasure`; `options`: a `jaxshape.track.CondensationOptions`."""
    opts = {"measure": measure, "options": options}
    if name == "fokker-planck":
        if not isinstance(dynamics, track.FokkerPlanck):
            dynamics = track.FokkerPlanck.untrained(model, pose_sd=pose_sd)
        return track.Condensation(model, dynamics, n_particles=n_particles, **opts)
    if name not in ("markov", "hybrid"):
        raise ValueError(f"name: expected one of {TRACKERS[1:]}, got {name!r}")
    if dynamics is None:
        raise ValueError(f"dynamics: expected learned dynamics (MarkovDynamics.fit) for the "
                         f"{name} tracker, got None")
    if name == "hybrid":
        return track.hybrid_tracker(model, dynamics, n_particles=n_particles, budget=budget,
                                    **opts)
    return track.Condensation(model, dynamics, n_particles=n_particles, **opts)


def run_tracker(name: str, key, model, frames, s0, dynamics=None, *, n_particles: int = 100,
                budget: int = 50, measure=MEASURE, options=OPTIONS) -> TrackRecord:
    """Track `frames` `(T, H, W)` (grey, float in [0, 1] or uint8) with the tracker `name`
    (one of `TRACKERS`) from state `s0`; `key` drives the stochastic trackers. The other
    arguments go to `make_tracker`. Returns a `TrackRecord`."""
    if name not in TRACKERS:
        raise ValueError(f"name: expected one of {TRACKERS}, got {name!r}")
    frames = jnp.asarray(frames)
    if frames.ndim != 3 or frames.shape[0] == 0:
        raise ValueError(f"frames: expected (T, H, W) grey frames with T >= 1, got shape "
                         f"{frames.shape}")
    s0 = jnp.asarray(s0, jnp.float32)
    t0 = time.perf_counter()
    if name == "asm":
        res = fit.asm_track(model, frames, track.pose_of(s0), s0[track.POSE_DIM:],
                            measure=measure)
        states = track.state_vector(res.pose, res.b)
        patch = _memberships(model, res.b).astype(jnp.int32)
        out = (states, res.shape, res.fitness, patch)
    else:
        trk = make_tracker(name, model, dynamics, n_particles=n_particles, budget=budget,
                           measure=measure, options=options)
        res = trk.run(key, frames, initial_population(model, s0, n_particles))
        out = (res.modal_state, res.modal_shape, res.modal_fitness, res.modal_patch)
    out = jax.block_until_ready(out)
    seconds = time.perf_counter() - t0
    states, shapes, fitness, patch = (np.asarray(a) for a in out)
    return TrackRecord(states, shapes, fitness, patch.astype(np.int64), seconds)
