r"""CONDENSATION: stochastic tracking with a population of model instances (Heap 1998, §2.2.4,
§5.3-5.5; Isard & Blake 1996).

The pdf over the state `s = (t_x, t_y, log s, θ, b)` is a population of `P` particles with
log weights. One frame:

1. **Factored sampling** (§2.2.4 step 2(b)i): draw `P` particles from the previous population
   with probability `w_j = f_j / Σ_i f_i` (`jaxshape.track.RESAMPLERS`; systematic by
   default).
2. **Propagation** (step 2(b)ii): `dynamics.propagate_many`, a sample from
   `p(s_{t+1} | s_t, s_{t-1})` for each (Fokker-Planck eq 2.13, the Markov patch
   transitions of §5.3, ...).
3. **Constraint**: `model.constrain(b)`, so the population stays in the valid shape region
   ("truncated by the HPDM constraints", §5.4).
   Beyond the thesis, and off by default: `reseed` draws a fraction of the population
   afresh from the prior over the whole frame instead of resampling it, and `confine`
   clamps translation to the frame and scale to a range (see the class's fields).
4. **Measurement** (step 2(a)): the contour fitness `f` of each instance on this frame's
   edge-strength image (`jaxshape.image.fitness`).
5. **Refinement** (optional, §5.5): a `refiner` moves the particles (e.g. ASM iterations shared
   out by fitness: the hybrid tracker), and the fitness is measured again.
6. **Weights**: `log w = log max(f, tiny)` (`likelihood="fitness"`, the thesis's selection
   probability `f_j / Σ f_i`; `tiny` is float32's smallest normal, so a particle with no
   edge at all keeps a negligible but finite weight and a blank frame leaves the weights
   uniform), or `log w = f / temperature` (`likelihood="exponential"`, a sharper
   likelihood `∝ exp(f / τ)`).
7. **Estimates**: the modal particle (the highest weight; the thesis plots its fitness,
   §5.4 footnote 3) and the weighted mean of eq 2.14, `s̄ = Σ w_i s_i / Σ w_i` (taken
   component-wise in the state vector, so over the log-scale and the angle as they are),
   each with its shape and fitness, and the effective sample size `1 / Σ w²`.

Particles whose fitness is NaN (an instance with non-finite landmarks) count as fitness 0.
Everything is pure: `run` puts a whole sequence in one `lax.scan` under one compiled call.
The time per frame is dominated by the fitness from a few thousand particles on; measured
beside a NumPy step by `benchmarks/perf_condensation.py`.
"""

from __future__ import annotations

import math
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, Int

from .._validation import (
    ArrayIn,
    as_float_array,
    check_finite,
    check_key,
    check_positive_float,
    check_positive_int,
)
from ..image import ContourMeasure, PreparedImage
from ..image.internal import check_frames, check_measure
from ..models import AbstractShapeModel
from ..models.internal import check_model
from ._resample import _IMPLS, RESAMPLERS, _ess, _normalise
from ._state import POSE_DIM, AbstractDynamics, Particles, shapes_of

LIKELIHOODS = ("fitness", "exponential")
FITNESS_FLOOR = float(np.finfo(np.float32).tiny)
"""The fitness below which `likelihood="fitness"` stops lowering a log weight."""

_CHUNK = 2048
DEFAULT_SCALE = (0.5, 2.0)
"""`init`'s default scale range, relative to the model frame (in pixels for a model fitted
with `procrustes`' default `scale="mean"`)."""
DEFAULT_ANGLE = (-math.pi / 12, math.pi / 12)
"""`init`'s default rotation range in radians (±15°)."""


class FrameEstimate(eqx.Module):
    """One frame's estimates (CONDENSATION's output for the frame).

    - `modal_state`, `mean_state`: `(d,)` the highest-weight particle's state and the
      weighted mean state (eq 2.14).
    - `modal_fitness`, `mean_fitness`: the fitness of their shapes on the frame.
    - `ess`: the effective sample size `1 / Σ w²` of the new weights.
    - `modal_shape`, `mean_shape`: `(N, 2)` their model instances in the image.
    - `modal_patch`: the modal particle's HPDM patch (`-1` when none).
    """

    modal_state: Float[Array, " d"]
    mean_state: Float[Array, " d"]
    modal_fitness: Float[Array, ""]
    mean_fitness: Float[Array, ""]
    ess: Float[Array, ""]
    modal_shape: Float[Array, "N 2"]
    mean_shape: Float[Array, "N 2"]
    modal_patch: Int[Array, ""]


class CondensationTrack(eqx.Module):
    """A CONDENSATION run over `T` frames: the `FrameEstimate` fields with a leading axis `T`
    (`modal_state` `(T, d)`, `mean_state`, `modal_fitness` `(T,)`, `mean_fitness`, `ess`,
    `modal_shape` `(T, N, 2)`, `mean_shape`, `modal_patch` `(T,)`); with
    `keep_populations=True` also every frame's population after measurement: `states`
    `(T, P, d)`, `log_weights` `(T, P)`, `patches` `(T, P)` and `fitness` `(T, P)` (else
    None); and the final population and log weights (`particles`, `final_log_weights`), to
    continue with `run(key, more_frames, track.particles, log_weights=track.final_log_weights)`.
    """

    modal_state: Float[Array, "T d"]
    mean_state: Float[Array, "T d"]
    modal_fitness: Float[Array, " T"]
    mean_fitness: Float[Array, " T"]
    ess: Float[Array, " T"]
    modal_shape: Float[Array, "T N 2"]
    mean_shape: Float[Array, "T N 2"]
    modal_patch: Int[Array, " T"]
    states: Float[Array, "T P d"] | None
    log_weights: Float[Array, "T P"] | None
    patches: Int[Array, "T P"] | None
    fitness: Float[Array, "T P"] | None
    particles: Particles
    final_log_weights: Float[Array, " P"]


def _pair(value, name: str, *, positive: bool = False) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a (low, high) pair of numbers, got {value!r}") from None
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo > hi or (positive and lo <= 0):
        want = "0 < low <= high" if positive else "finite low <= high"
        raise ValueError(f"{name}: expected a (low, high) pair with {want}, got {value!r}")
    return lo, hi


def _xy(value, name: str, *, non_negative: bool = False):
    arr = np.asarray(as_float_array(value, name), np.float32)
    if arr.ndim == 0 and non_negative:
        arr = np.full((2,), arr, np.float32)
    if arr.shape != (2,):
        raise ValueError(f"{name}: expected an (x, y) pair, got shape {arr.shape}")
    check_finite(arr, name)
    if non_negative and np.any(arr < 0):
        raise ValueError(f"{name}: expected non-negative values, got {arr.tolist()}")
    return jnp.asarray(arr)


class CondensationOptions(eqx.Module):
    """CONDENSATION's settings beyond the model, dynamics and measurement (all static: one
    compilation per distinct set).

    **Fields:**
    - `resampling` (`"systematic"`): `"systematic"`, `"stratified"` or `"multinomial"`.
    - `likelihood` (`"fitness"`): `"fitness"` (`log w = log f`, the thesis) or `"exponential"`
      (`log w = f / temperature`); `temperature` (0.05) is used only by the latter.
    - `constrain` (True): apply `model.constrain` to `b` after propagation (and in `init`).
    - `reseed` (0.0): the fraction of the population drawn afresh every frame from the prior
      over the whole frame (translation uniform over it, scale in `scale_range`, angle in
      `DEFAULT_ANGLE`, `b` from the model's prior) instead of being resampled: the other
      `P - round(reseed P)` are resampled as usual. A small fraction (0.05) lets the tracker
      find an object that left the image and came back, or one it lost.
    - `confine` (False): after propagation, clamp each particle's translation to the frame
      and its scale to `scale_range`, so a population with nothing to follow (blank frames,
      the object gone) diffuses inside the frame instead of drifting away without bound.
    - `scale_range` (`DEFAULT_SCALE`): `(low, high)` scales for `reseed` and `confine`.
    - `weights_sharding` (None): a `jax.sharding.Sharding` the log weights are constrained
      to before resampling (`track.run_sharded` sets it to replicated, so the cumulative
      weights are summed in the same order as on one device and the same particles are
      chosen).
    """

    resampling: str = eqx.field(static=True)
    likelihood: str = eqx.field(static=True)
    temperature: float = eqx.field(static=True)
    constrain: bool = eqx.field(static=True)
    reseed: float = eqx.field(static=True)
    confine: bool = eqx.field(static=True)
    scale_range: tuple[float, float] = eqx.field(static=True)
    weights_sharding: Any = eqx.field(static=True)

    def __init__(self, resampling: str = "systematic", likelihood: str = "fitness",
                 temperature: float = 0.05, constrain: bool = True, reseed: float = 0.0,
                 confine: bool = False, scale_range: Any = DEFAULT_SCALE,
                 weights_sharding: Any = None):
        if resampling not in RESAMPLERS:
            raise ValueError(f"resampling: expected one of {tuple(RESAMPLERS)}, got "
                             f"{resampling!r}")
        self.resampling = resampling
        if likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood: expected one of {LIKELIHOODS}, got {likelihood!r}")
        self.likelihood = likelihood
        self.temperature = check_positive_float(temperature, "temperature")
        self.constrain = bool(constrain)
        reseed = check_positive_float(reseed, "reseed", allow_zero=True)
        if reseed >= 1.0:
            raise ValueError(f"reseed: expected a fraction in [0, 1), got {reseed!r}")
        self.reseed = reseed
        self.confine = bool(confine)
        self.scale_range = _pair(scale_range, "scale_range", positive=True)
        if weights_sharding is not None and not isinstance(weights_sharding,
                                                           jax.sharding.Sharding):
            raise ValueError(f"weights_sharding: expected None or a jax.sharding.Sharding, got "
                             f"{type(weights_sharding).__name__}")
        self.weights_sharding = weights_sharding


class Condensation(eqx.Module):
    """The CONDENSATION tracker (Heap 1998, §2.2.4, §5.3; the module docstring gives one
    frame's steps).

    **Fields** (arguments of the constructor):
    - `model`: a 2D shape model (its `constrain`, `param_sd` and `membership` are used).
    - `dynamics`: an `AbstractDynamics`, the propagation function; its `dim` must be
      `4 + model.n_params`.
    - `n_particles` (static): `P`, the population size.
    - `measure`: the `jaxshape.image.ContourMeasure` each frame is prepared and scored with
      (its smoothing and edge strength; the fitness's samples, spacing, contour structure and
      proximity), and that a `refiner` measures with too.
    - `options`: a `CondensationOptions` (resampling, likelihood, constraint, reseeding, ...).
    - `refiner`: None, or the hook of the hybrid tracker (§5.5). Called once per frame after
      propagation, constraint and measurement as
      `refiner(key, model, measure, particles, fitness, image) -> particles`, with
      `particles` the population (`Particles`, leaves `(P, ...)`), `fitness` `(P,)` its
      fitness on this frame, and `image` the frame's `jaxshape.image.PreparedImage` (one
      level, its grey levels and edge strengths). It must be pure and traceable (it runs
      inside `lax.scan`), and return a population of the same shapes and dtypes (it may
      move `s`, and set `s_prev` and `patch` as it sees fit; it should keep `b` in the valid
      region itself, e.g. through an ASM's own constraint). The fitness is then measured
      again on the refined population and weights it. An `eqx.Module` with a `__call__` is
      the natural form (`jaxshape.track.ASMRefiner`).
    """

    model: AbstractShapeModel
    dynamics: AbstractDynamics
    n_particles: int = eqx.field(static=True)
    measure: ContourMeasure
    options: CondensationOptions
    refiner: Any

    def __init__(
        self,
        model: Any,
        dynamics: Any,
        n_particles: Any,
        *,
        measure: Any = ContourMeasure(),
        options: Any = CondensationOptions(),
        refiner: Any = None,
    ):
        check_model(model, 2, "image tracking")
        if not isinstance(dynamics, AbstractDynamics):
            raise ValueError(f"dynamics: expected a jaxshape.track.AbstractDynamics, got "
                             f"{type(dynamics).__name__}")
        d = POSE_DIM + model.n_params
        if dynamics.dim != d:
            raise ValueError(f"dynamics: expected a state of dimension {d} (4 pose + "
                             f"{model.n_params} shape parameters), got dim {dynamics.dim}")
        self.model = model
        self.dynamics = dynamics
        self.n_particles = check_positive_int(n_particles, "n_particles")
        if self.n_particles > (1 << 24):
            raise ValueError(f"n_particles: expected at most {1 << 24}, got {n_particles}")
        self.measure = check_measure(measure, model.n_landmarks)
        if not isinstance(options, CondensationOptions):
            raise ValueError(f"options: expected a jaxshape.track.CondensationOptions, got "
                             f"{type(options).__name__}")
        self.options = options
        if refiner is not None and not callable(refiner):
            raise ValueError(f"refiner: expected None or a callable (key, model, measure, "
                             f"particles, fitness, image) -> particles, got "
                             f"{type(refiner).__name__}")
        self.refiner = refiner

    # ---- properties ---------------------------------------------------------------------

    @property
    def dim(self) -> int:
        """`d = 4 + t`, the state's dimension."""
        return POSE_DIM + self.model.n_params

    @property
    def n_reseeded(self) -> int:
        """How many particles each frame draws from the prior (`round(reseed P)`, leaving at
        least one to resample)."""
        return min(int(round(self.options.reseed * self.n_particles)), self.n_particles - 1)

    # ---- pure pieces ----------------------------------------------------------------------

    def _fitness(self, image: PreparedImage, s):
        shapes = shapes_of(self.model, s)
        f = self.measure.fitness(image, shapes)
        return jnp.where(jnp.isfinite(f), f, 0.0), shapes

    def _log_weights(self, f):
        if self.options.likelihood == "fitness":
            return jnp.log(jnp.maximum(f, FITNESS_FLOOR))
        return f / jnp.float32(self.options.temperature)

    def _constrain_b(self, b):
        # One vmap for small populations (cheaper to compile); cache-sized chunks for large.
        if b.shape[0] <= _CHUNK:
            return jax.vmap(self.model.constrain)(b)
        return self.model.constrain_many(b, _CHUNK)

    def _constrained(self, population: Particles) -> Particles:
        if not self.options.constrain:
            return population
        b = self._constrain_b(population.s[:, POSE_DIM:])
        s = jnp.concatenate([population.s[:, :POSE_DIM], b.astype(population.s.dtype)], -1)
        return Particles(s, population.s_prev, population.patch)

    def _prepare(self, frame) -> PreparedImage:
        if isinstance(frame, PreparedImage):
            return frame
        # Without a refiner only the edge strengths are read: skip packing the grey levels.
        return self.measure._prepare(frame, 1, grey=self.refiner is not None)

    def _frame_prior(self, key, image: PreparedImage, n: int) -> Particles:
        h, w = image.height, image.width
        half = jnp.asarray([(w - 1) / 2, (h - 1) / 2], jnp.float32)
        lo, hi = self.options.scale_range
        return self._init(key, half, half, jnp.log(jnp.asarray([lo, hi], jnp.float32)),
                          jnp.asarray(DEFAULT_ANGLE, jnp.float32), n)

    def _confined(self, population: Particles, image: PreparedImage) -> Particles:
        h, w = image.height, image.width
        lo_s, hi_s = self.options.scale_range
        lo = jnp.asarray([0.0, 0.0, math.log(lo_s)], population.s.dtype)
        hi = jnp.asarray([w - 1.0, h - 1.0, math.log(hi_s)], population.s.dtype)
        s = population.s.at[:, :3].set(jnp.clip(population.s[:, :3], lo, hi))
        return Particles(s, population.s_prev, population.patch)

    def _step(self, key, population: Particles, log_weights, image: PreparedImage):
        k_resample, k_propagate, k_refine = jax.random.split(key, 3)
        n_new = self.n_reseeded
        if n_new:  # only then, so that runs without reseeding keep their random streams
            k_refine, k_reseed = jax.random.split(k_refine)
        opts = self.options
        if opts.weights_sharding is not None:  # e.g. replicated, so resampling sums in order
            log_weights = lax.with_sharding_constraint(log_weights, opts.weights_sharding)
        index = _IMPLS[opts.resampling](k_resample, log_weights, self.n_particles - n_new)
        chosen = jax.tree.map(lambda leaf: leaf[index], population)
        moved = self._constrained(self.dynamics.propagate_many(k_propagate, chosen))
        if n_new:
            fresh = self._frame_prior(k_reseed, image, n_new)
            moved = jax.tree.map(lambda a, b: jnp.concatenate([a, b.astype(a.dtype)]),
                                 moved, fresh)
        if opts.confine:
            moved = self._confined(moved, image)
        f, shapes = self._fitness(image, moved.s)
        if self.refiner is not None:
            moved = self.refiner(k_refine, self.model, self.measure, moved, f, image)
            f, shapes = self._fitness(image, moved.s)
        new_log_weights = self._log_weights(f)
        estimate = self._estimate(image, moved, new_log_weights, f, shapes)
        return moved, new_log_weights, f, estimate

    def _estimate(self, image, population: Particles, log_weights, f, shapes) -> FrameEstimate:
        w = jnp.exp(_normalise(log_weights))
        mean_state = jnp.matmul(w, population.s, precision=lax.Precision.HIGHEST)
        mean_fitness, mean_shape = self._fitness(image, mean_state[None])
        best = jnp.argmax(log_weights)
        return FrameEstimate(
            modal_state=population.s[best],
            mean_state=mean_state,
            modal_fitness=f[best],
            mean_fitness=mean_fitness[0],
            ess=_ess(log_weights),
            modal_shape=shapes[best],
            mean_shape=mean_shape[0],
            modal_patch=population.patch[best],
        )

    def _init(self, key, centre, half_extent, log_scale, angle, n=None) -> Particles:
        k_t, k_s, k_a, k_b = jax.random.split(key, 4)
        p, t = (self.n_particles if n is None else n), self.model.n_params
        translation = centre + half_extent * jax.random.uniform(
            k_t, (p, 2), jnp.float32, -1.0, 1.0)
        log_s = jax.random.uniform(k_s, (p,), jnp.float32, log_scale[0], log_scale[1])
        theta = jax.random.uniform(k_a, (p,), jnp.float32, angle[0], angle[1])
        sd = jnp.asarray(self.model.param_sd, jnp.float32)
        b = sd * jax.random.normal(k_b, (p, t), jnp.float32)
        if self.options.constrain:
            b = self._constrain_b(b).astype(jnp.float32)
        s = jnp.concatenate([translation, log_s[:, None], theta[:, None], b], axis=-1)
        patch = jax.vmap(self.model.membership)(b).astype(jnp.int32)
        return Particles(s, s, patch)

    # ---- public -----------------------------------------------------------------------------

    def init(
        self,
        key,
        centre: ArrayIn,
        half_extent: ArrayIn,
        scale: tuple[float, float] = DEFAULT_SCALE,
        angle: tuple[float, float] = DEFAULT_ANGLE,
    ) -> Particles:
        """A population sampled from the model's prior over an image region: translation
        uniform in the box `centre ± half_extent`, `log s` uniform in `log scale`, `θ`
        uniform in `angle`, `b ~ N(0, diag(param_sd²))` then constrained (when `constrain`);
        `patch` the HPDM patch nearest `b` (`model.membership`) or `-1`.

        **Arguments:**
        - `key`: a `jax.random` key.
        - `centre`: `(x, y)` in pixels; `half_extent`: `(hx, hy)` or one number, `>= 0`.
        - `scale`: `(low, high)`, `0 < low <= high` (default `DEFAULT_SCALE`).
        - `angle`: `(low, high)` radians (default `DEFAULT_ANGLE`).

        **Returns:** `Particles` with `s` `(P, d)`, `s_prev = s`.
        """
        key = check_key(key)
        centre = _xy(centre, "centre")
        half_extent = _xy(half_extent, "half_extent", non_negative=True)
        lo, hi = _pair(scale, "scale", positive=True)
        a_lo, a_hi = _pair(angle, "angle")
        log_scale = jnp.asarray([math.log(lo), math.log(hi)], jnp.float32)
        return _init_jit(self, key, centre, half_extent, log_scale,
                         jnp.asarray([a_lo, a_hi], jnp.float32))

    def step(self, key, particles: Particles, log_weights: ArrayIn, frame: Any):
        """One frame of CONDENSATION (the module docstring's steps 1-7). Pure and jit-able.

        **Arguments:**
        - `key`: a `jax.random` key.
        - `particles`: the previous population (`P` particles, `s` `(P, d)`).
        - `log_weights`: `(P,)` its log weights (zeros: uniform).
        - `frame`: `(H, W)` grey image (float in [0, 1], or uint8), or a `PreparedImage` of it
          (`measure.prepare(frame)`, with its grey levels when there is a refiner).

        **Returns:** `(particles, log_weights, estimate)`: the new population, its log
        weights and the frame's `FrameEstimate`.
        """
        self._check_population(particles, log_weights)
        if not isinstance(frame, PreparedImage):
            frame = jnp.asarray(frame)
            if frame.ndim != 2 or min(frame.shape) < 1:
                raise ValueError(f"frame: expected a grey image of shape (H, W), got shape "
                                 f"{tuple(frame.shape)}")
        moved, lw, _, estimate = _step_jit(self, key, particles, jnp.asarray(log_weights,
                                                                              jnp.float32), frame)
        return moved, lw, estimate

    def run(
        self,
        key,
        frames: ArrayIn,
        init: Particles | None = None,
        *,
        log_weights: ArrayIn | None = None,
        keep_populations: bool = False,
    ) -> CondensationTrack:
        """Track through a sequence: every frame (the first included) resamples, propagates,
        constrains, measures (and refines) as `step` does, all frames in one `lax.scan` in
        one compiled call (compiled once per population size, sequence length, frame size
        and options; the same key gives the same result).

        **Arguments:**
        - `key`: a `jax.random` key.
        - `frames`: `(T, H, W)` grey frames, float in [0, 1] or uint8 (divided by 255).
        - `init`: the population before the first frame (`P = n_particles` particles); None
          samples `init` over the whole image (translation anywhere in it, scale in
          `DEFAULT_SCALE`, angle in `DEFAULT_ANGLE`) with a key split from `key`.
        - `log_weights`: `(P,)` log weights of `init` (default uniform), e.g. a previous
          run's `final_log_weights`.
        - `keep_populations`: also return every frame's population, weights and fitness
          (`(T, P, ...)` arrays); by default only the per-frame estimates are kept, so memory
          stays flat in `T`.

        **Returns:** a `CondensationTrack`.
        """
        key = check_key(key)
        frames = _check_frames(frames)
        k_init, k_frames = jax.random.split(key)
        if init is None:
            _, h, w = frames.shape
            half = ((w - 1) / 2, (h - 1) / 2)
            init = self.init(k_init, half, half)
        if log_weights is None:
            log_weights = jnp.zeros((self.n_particles,), jnp.float32)
        self._check_population(init, log_weights, "init")
        return _run_jit(self, k_frames, frames, init, jnp.asarray(log_weights, jnp.float32),
                        bool(keep_populations))

    def _check_population(self, particles, log_weights, name: str = "particles"):
        p, d = self.n_particles, self.dim
        if not isinstance(particles, Particles):
            raise ValueError(f"{name}: expected a jaxshape.track.Particles population, got "
                             f"{type(particles).__name__}")
        for field in ("s", "s_prev"):
            leaf = getattr(particles, field)
            if jnp.shape(leaf) != (p, d):
                raise ValueError(f"{name}.{field}: expected shape {(p, d)} (n_particles, "
                                 f"4 + n_params), got {tuple(jnp.shape(leaf))}")
            check_finite(leaf, f"{name}.{field}")
        if jnp.shape(particles.patch) != (p,):
            raise ValueError(f"{name}.patch: expected shape {(p,)}, got "
                             f"{tuple(jnp.shape(particles.patch))}")
        if not jnp.issubdtype(jnp.result_type(particles.patch), jnp.integer):
            raise ValueError(f"{name}.patch: expected integers, got dtype "
                             f"{jnp.result_type(particles.patch)}")
        lw = as_float_array(log_weights, "log_weights")
        if lw.shape != (p,):
            raise ValueError(f"log_weights: expected shape {(p,)}, got {tuple(lw.shape)}")


def _check_frames(frames):
    return check_frames(frames, min_size=2)


@eqx.filter_jit
def _init_jit(tracker, key, centre, half_extent, log_scale, angle):
    return tracker._init(key, centre, half_extent, log_scale, angle)


@eqx.filter_jit
def _step_jit(tracker, key, particles, log_weights, frame):
    return tracker._step(key, particles, log_weights, tracker._prepare(frame))


def _run_impl(tracker, key, frames, particles, log_weights, keep: bool) -> CondensationTrack:
    """`run` without the checks: pure (`keep` static)."""
    keys = jax.random.split(key, frames.shape[0])

    def body(carry, inputs):
        population, lw = carry
        k, frame = inputs
        population, lw, f, est = tracker._step(k, population, lw, tracker._prepare(frame))
        kept = (population.s, lw, population.patch, f) if keep else None
        return (population, lw), (est, kept)

    (final, final_lw), (est, kept) = lax.scan(body, (particles, log_weights), (keys, frames))
    states, lws, patches, fit = kept if keep else (None, None, None, None)
    return CondensationTrack(
        est.modal_state, est.mean_state, est.modal_fitness, est.mean_fitness, est.ess,
        est.modal_shape, est.mean_shape, est.modal_patch, states, lws, patches, fit, final,
        final_lw,
    )


_run_jit = eqx.filter_jit(_run_impl)
