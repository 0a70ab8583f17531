r"""Active Shape Model search (Heap 1998, §2.2.3, eqs 2.7-2.12), for any shape model.

One iteration, with the model instance `X = M(s, θ)[x(b)] + X_c` (eq 2.6) in the image:

1. **Evidence.** Along each landmark's normal, the strongest edge of the grey-level profile
   (`jaxshape.image.strongest_edges`): a suggested movement `dX_i` and a weight `W_i` (the
   edge's strength; 0 where no edge was found).
2. **Pose.** `weighting="none"` is the thesis's ASM, eqs 2.7-2.10:
   `dX_c = mean_i dX_i`, `ds = mean_i (dX_i - dX_c)·(X_i - X_c) / |X_i - X_c|²`,
   `dθ = mean_i (dX_i - dX_c)·R(X_i - X_c) / |X_i - X_c|²`, then `s ← s(1 + ds)`,
   `θ ← θ + dθ`, `X_c ← X_c + dX_c`. `"weighted"` is the weighted least-squares pose of §6.3.2
   written in 2D: `du = Σ W_i dX_i / Σ W_i` (eq 6.8); the scale ratio of eq 6.9,
   `√(Σ W_i |c_i|² / Σ W_i |a_i|²)`; the rotation of the weighted Arun solution (eqs
   6.10-6.12), which in 2D is `dθ = atan2(Σ W_i a_i × c_i, Σ W_i a_i · c_i)`, with
   `a_i = X_i - u_W`, `c_i = X_i + dX_i - (u_W + du)` taken about the weighted centroid
   `u_W = Σ W_i X_i / Σ W_i` (as Arun's method requires; the thesis writes the model's
   origin `u`, the same point when the weights are equal), the scaling and rotation applied
   about `u_W`. `"directional"` uses the directional
   weights of eqs 6.15-6.17 in those same formulas: `W_u,i = W_i (|n_x|, |n_y|)` per axis,
   `W_s,i = W_i |n̂·â|`, `W_R,i = √(W_i² - W_s,i²)`. We read `dX_i` in eqs 6.15-6.18 as its
   unit direction, which is `±n_i` (the thesis's formulas mix units otherwise).
3. **Residual into the model frame** (eq 2.11): `dx = M'^{-1}[X + dX] - x`, `M'` the new
   pose.
4. **Shape.** `"none"`: `db = model.residual_to_params(x, dx)` — `Pᵀ dx` for a PDM or HPDM
   (eq 2.12), the eq 3.10 map `dq = M(dx, x)` then `Pᵀ dq` for a hybrid PDM.
   `"weighted"` / `"directional"`: the weighted least-squares `db` minimising
   `Σ_i (dx_i - J_i db)ᵀ W_i (dx_i - J_i db)` with `J = ∂x/∂b` (the model's Jacobian at `b`:
   `P` for a linear PDM, the exact linearisation of a hybrid or polynomial model) and
   `W_i` the landmark weight (`W_i I`), or eq 6.18's `diag(W_i |n_x|, W_i |n_y|)` given in the
   image frame and rotated into the model frame. `shape_update="diagonal"` solves it as
   eq 6.14 does, one parameter at a time (`db_j = p_jᵀ W dx / p_jᵀ W p_j`); the default
   `"exact"` solves the `t x t` normal equations (with a ridge of `1e-6` of their mean
   diagonal, so landmarks without evidence leave the parameters only they determine alone).
5. **Constraint.** `b ← model.constrain(b + db)` (PDM: ±3√λ; HPDM: its patch constraint).

The search repeats until the landmarks move less than `tol` pixels (of the full-resolution
image) on average in an iteration, or `n_iter` iterations have run, inside one
`lax.while_loop`. Multi-resolution search runs it on each level of a Gaussian pyramid,
coarsest first, the pose scaled by `2^-l` on level `l`; profiles keep their length in pixels
of the level, so coarse levels search far.
The fitness (`jaxshape.image.fitness`) of every iteration's instance is recorded.
Everything is a pure function of arrays: `asm_search` can be `jit`-ed and `vmap`-ed over
starting poses, shapes, or images; `asm_track` runs a whole sequence in one `lax.scan`.
"""

from __future__ import annotations

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from .._reduce import split_mean
from .._validation import (
    ArrayIn,
    check_positive_float,
    check_positive_int,
)
from ..geometry import Similarity2D
from ..geometry.internal import check_similarity2d
from ..image import ContourMeasure, PackedImage, PreparedImage
from ..image.internal import check_frames, check_measure
from ..models import AbstractShapeModel
from ..models.internal import check_model, check_params

WEIGHTINGS = ("none", "weighted", "directional")
SHAPE_UPDATES = ("exact", "diagonal")


class ASMOptions(eqx.Module):
    """The search settings of an ASM (static: one compilation per distinct set). How the
    image is measured (profiles, edges, fitness) is the `jaxshape.image.ContourMeasure`
    passed beside them.

    - `n_iter` (20): the most iterations per pyramid level (>= 1).
    - `weighting` (`"none"`): `"none"` (eqs 2.7-2.12), `"weighted"` (`W_i`, §6.3.2) or
      `"directional"` (eqs 6.15-6.18); see the module docstring.
    - `shape_update` (`"exact"`): `"exact"` or `"diagonal"` (eq 6.14), for the weighted updates.
    - `tol` (0.01): stop a level when the landmarks' mean movement in an iteration falls below
      this (full-resolution px).
    - `history` (True): score the fitness of every iteration's instance
      (`ASMResult.history`). `False` scores only each level's last one, which saves a fifth
      to a third of a single-shape search (`benchmarks/perf_fitness.py`) for callers that
      keep only the result, as `asm_track` does.
    """

    n_iter: int = eqx.field(static=True, default=20)
    weighting: str = eqx.field(static=True, default="none")
    shape_update: str = eqx.field(static=True, default="exact")
    tol: float = eqx.field(static=True, default=0.01)
    history: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        check_positive_int(self.n_iter, "n_iter")
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"weighting: expected one of {WEIGHTINGS}, got {self.weighting!r}")
        if self.shape_update not in SHAPE_UPDATES:
            raise ValueError(
                f"shape_update: expected one of {SHAPE_UPDATES}, got {self.shape_update!r}"
            )
        check_positive_float(self.tol, "tol", allow_zero=True)
        if not isinstance(self.history, bool):
            raise ValueError(f"history: expected True or False, got {self.history!r}")


class ASMResult(eqx.Module):
    """The outcome of an ASM search (batched leaves when vmapped).

    - `pose`: the final `Similarity2D`; `b`: the final (constrained) shape parameters.
    - `shape`: `(N, 2)` the final instance in the image, `pose.apply(model.from_params(b))`.
    - `fitness`: its contour fitness on the full-resolution image.
    - `history`: `(levels, n_iter)` the fitness after each iteration, coarsest level first,
      on that level's image; NaN after a level stopped (with `ASMOptions(history=False)`,
      only each level's last iteration is scored, the rest NaN).
    - `n_iter`: `(levels,)` iterations run on each level.
    - `converged`: whether the finest level stopped because the mean movement fell below
      `tol`.
    """

    pose: Similarity2D
    b: Float[Array, " t"]
    shape: Float[Array, "N 2"]
    fitness: Float[Array, ""]
    history: Float[Array, "L n"]
    n_iter: Int[Array, " L"]
    converged: Bool[Array, ""]


def _safe_div(num, den):
    ok = den > 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def _dot2(p, q):
    """The row-wise dot product of `(N, 2)` arrays, written out (a sum over the length-2 axis
    would be a kernel of its own on XLA CPU)."""
    return p[:, 0] * q[:, 0] + p[:, 1] * q[:, 1]


def _pose_update(pose: Similarity2D, X, dX, W, normals, weighting: str) -> Similarity2D:
    # The thesis's update averages over the landmarks with `split_mean`, which XLA CPU fuses
    # with the work feeding it (fewer kernels in a single-shape search). The weighted
    # updates keep plain sums: split, a single shape gained 2-3% but `asm_iteration`
    # vmapped over 1,000 starts (as `asm_capture` batches them) lost 9-19%.
    u = pose.translation
    if weighting == "none":  # eqs 2.7-2.10
        du = split_mean(dX)
        a = X - u
        r2 = _dot2(a, a)
        e = dX - du
        ds = split_mean(_safe_div(_dot2(e, a), r2))
        dtheta = split_mean(_safe_div(e[:, 1] * a[:, 0] - e[:, 0] * a[:, 1], r2))
        return Similarity2D(u + du, pose.scale * (1.0 + ds), pose.angle + dtheta)
    if weighting == "weighted":  # eqs 6.8-6.12 in 2D
        w_u = jnp.stack([W, W], axis=-1)
    else:  # directional, eq 6.15
        w_u = W[:, None] * jnp.abs(normals)
    # Arun's solution (eqs 6.9-6.12) centres both point sets on their weighted centroids;
    # eq 6.8's du is the shift between them.
    centre = _safe_div(jnp.sum(w_u * X, axis=0), jnp.sum(w_u, axis=0))
    centre = jnp.where(jnp.sum(w_u, axis=0) > 0, centre, u)
    du = _safe_div(jnp.sum(w_u * dX, axis=0), jnp.sum(w_u, axis=0))
    a = X - centre
    c = X + dX - (centre + du)
    if weighting == "weighted":
        w_s = w_r = W
    else:  # eqs 6.16-6.17
        cos = _safe_div(jnp.abs(jnp.sum(normals * a, axis=-1)), jnp.linalg.norm(a, axis=-1))
        w_s = W * jnp.minimum(cos, 1.0)
        w_r = jnp.sqrt(jnp.maximum(W * W - w_s * w_s, 0.0))
    ratio2 = _safe_div(jnp.sum(w_s * jnp.sum(c * c, axis=-1)), jnp.sum(w_s * jnp.sum(a * a, -1)))
    ratio = jnp.where(ratio2 > 0, jnp.sqrt(ratio2), 1.0)
    cross = jnp.sum(w_r * (a[:, 0] * c[:, 1] - a[:, 1] * c[:, 0]))
    dot = jnp.sum(w_r * jnp.sum(a * c, axis=-1))
    dtheta = jnp.where((cross != 0) | (dot != 0), jnp.arctan2(cross, dot), 0.0)
    # X' = ratio dR (X - centre) + centre + du, with X = s R x + t
    cs, sn = jnp.cos(dtheta), jnp.sin(dtheta)
    off = u - centre
    rotated = jnp.stack([cs * off[0] - sn * off[1], sn * off[0] + cs * off[1]])
    return Similarity2D(centre + du + ratio * rotated, pose.scale * ratio, pose.angle + dtheta)


def _landmark_weights(W, normals, angle, weighting: str):
    """`(N, 2, 2)` weight matrices in the model frame."""
    eye = jnp.eye(2, dtype=W.dtype)
    if weighting == "weighted":
        return W[:, None, None] * eye
    d = W[:, None] * jnp.abs(normals)  # eq 6.18, image frame
    c, s = jnp.cos(angle), jnp.sin(angle)
    rot = jnp.array([[c, -s], [s, c]])  # model -> image directions
    # A quadratic form diag(d) on image-frame vectors v = R u is uᵀ Rᵀ diag(d) R u.
    return jnp.einsum("ji,nj,jk->nik", rot, d, rot)


def _shape_update(model, x, b, dx, W, normals, angle, opts: ASMOptions):
    if opts.weighting == "none":
        return model.residual_to_params(x, dx)
    J = jax.jacfwd(model.from_params)(b)  # (N, 2, t)
    Wm = _landmark_weights(W, normals, angle, opts.weighting)
    WJ = jnp.einsum("nij,njt->nit", Wm, J)
    A = jnp.einsum("nis,nit->st", J, WJ)
    g = jnp.einsum("nit,ni->t", WJ, dx)
    diag = jnp.diagonal(A)
    if opts.shape_update == "diagonal":  # eq 6.14
        return _safe_div(g, diag)
    ridge = 1e-6 * jnp.mean(diag) + 1e-20
    return jnp.linalg.solve(A + ridge * jnp.eye(A.shape[0], dtype=A.dtype), g)


def _update(model, pose, b, x, X, normals, ev, opts: ASMOptions):
    """Steps 2-5 of an iteration from the evidence `ev` at the instance `X = pose(x)`,
    `x = model.from_params(b)`: the new pose, `b`, `x`, `X`, and the mean movement."""
    new_pose = _pose_update(pose, X, ev.movement, ev.weight, normals, opts.weighting)
    dx = new_pose.inverse().apply(X + ev.movement) - x
    db = _shape_update(model, x, b, dx, ev.weight, normals, new_pose.angle, opts)
    new_b = model.constrain(b + db)
    new_x = model.from_params(new_b)
    new_X = new_pose.apply(new_x)
    step = new_X - X
    moved = split_mean(jnp.sqrt(_dot2(step, step)))
    return new_pose, new_b, new_x, new_X, moved


class ASMState(eqx.Module):
    """One shape part-way through an ASM search: what the next iteration reads. The
    profiles are sampled as soon as the instance is made and carried to the next iteration
    (sampled and searched in one compiled step, XLA would recompute every sample for each
    of the peak search's reductions). Batched leaves when vmapped.

    **Fields:** `pose`; `b` `(t,)`; `x` `(N, 2)` the instance in the model frame; `X`
    `(N, 2)` in the image; `normals` `(N, 2)` at `X`; `profile` `(K, N)` the grey-level
    profiles along them (`ContourMeasure.profiles`)."""

    pose: Similarity2D
    b: Float[Array, " t"]
    x: Float[Array, "N 2"]
    X: Float[Array, "N 2"]
    normals: Float[Array, "N 2"]
    profile: Float[Array, "K N"]


def _observed(measure: ContourMeasure, grey, pose, b, x, X) -> ASMState:
    normals = measure.normals(X)
    return ASMState(pose, b, x, X, normals, measure.profiles(grey, X, normals))


def asm_start(model: AbstractShapeModel, measure: ContourMeasure, grey: PackedImage,
              pose: Similarity2D, b: Float[Array, " t"]) -> ASMState:
    """The search state at `(pose, b)` on one pyramid level's smoothed grey image
    (`PreparedImage.grey[level]`): the instance, its normals and its profiles. Pure, no
    checks."""
    x = model.from_params(b)
    return _observed(measure, grey, pose, b, x, pose.apply(x))


def asm_step(model: AbstractShapeModel, measure: ContourMeasure, grey: PackedImage,
             state: ASMState, options: ASMOptions = ASMOptions()
             ) -> tuple[ASMState, Float[Array, ""]]:
    """One ASM iteration (steps 1-5 of the module docstring) from a search state: the
    strongest edge along each carried profile (`measure.edges`), the pose and shape update,
    then the new instance's profiles. Returns the new state and the landmarks' mean movement
    in px. Pure, no checks; `vmap` it over a population (the hybrid tracker of §5.5 does)."""
    ev = measure.edges(state.profile, state.normals)
    pose, b, x, X, moved = _update(model, state.pose, state.b, state.x, state.X,
                                   state.normals, ev, options)
    return _observed(measure, grey, pose, b, x, X), moved


def asm_iteration(
    model: AbstractShapeModel,
    measure: ContourMeasure,
    grey: PackedImage,
    pose: Similarity2D,
    b: Float[Array, " t"],
    options: ASMOptions = ASMOptions(),
) -> tuple[Similarity2D, Float[Array, " t"], Float[Array, "N 2"], Float[Array, ""]]:
    """One ASM iteration from `(pose, b)`: `asm_step(asm_start(...))`. Returns the new pose,
    the new (constrained) `b`, the new instance in the image `(N, 2)`, and the landmarks'
    mean movement in px. For several iterations in a loop, carry `asm_step`'s state."""
    state = asm_start(model, measure, grey, pose, b)
    state, moved = asm_step(model, measure, grey, state, options)
    return state.pose, state.b, state.X, moved


def _level_search(model, measure, image: PreparedImage, level: int, pose, b,
                  opts: ASMOptions, tol):
    """The iterations on one level, in one `lax.while_loop` carrying an `ASMState`.

    Each iteration ends by sampling the grey-level profiles of the instance it has just made,
    and the loop carries them to the next iteration with the instance itself in both frames
    (`ASMState`: values carried between iterations are stored; values made and used within
    one are fused by XLA, which would otherwise recompute every profile sample once for each
    of its uses in the strongest-edge search). With `opts.history` each iteration's instance is
    recorded and the fitness history scored for all of them at once after the loop (NaN
    instances, for iterations not run, score NaN); without it, only the last instance is."""
    grey = image.grey[level]

    def body(carry):
        state, it, _, shapes = carry
        state, moved = asm_step(model, measure, grey, state, opts)
        if opts.history:
            shapes = lax.dynamic_update_index_in_dim(shapes, state.X, it, 0)
        return state, it + 1, moved, shapes

    def cond(carry):
        it, moved = carry[1], carry[2]
        return (it < opts.n_iter) & ~(moved <= tol)

    state = asm_start(model, measure, grey, pose, b)
    shapes0 = (jnp.full((opts.n_iter,) + state.X.shape, jnp.nan, jnp.float32) if opts.history
               else None)
    state, it, moved, shapes = lax.while_loop(
        cond, body, (state, jnp.int32(0), jnp.float32(jnp.inf), shapes0))
    pose, b, X = state.pose, state.b, state.X
    if opts.history:
        history = measure.fitness(image, shapes, level)
    else:  # the last iteration's alone (the loop runs at least once: it >= 1)
        history = jnp.full((opts.n_iter,), jnp.nan, jnp.float32).at[it - 1].set(
            measure.fitness(image, X, level))
    return pose, b, X, it, moved <= tol, history


def _scaled(pose: Similarity2D, factor: float) -> Similarity2D:
    return Similarity2D(pose.translation * factor, pose.scale * factor, pose.angle)


def asm_search(
    model: AbstractShapeModel,
    measure: ContourMeasure,
    image: PreparedImage,
    pose: Similarity2D,
    b: Float[Array, " t"],
    options: ASMOptions = ASMOptions(),
) -> ASMResult:
    """The ASM search as a pure function (no checks): `jit` it and `vmap` it over starting
    poses and parameters, or over images (`measure` and `options` are pytrees without
    leaves, so they pass through `jit` as ordinary arguments). `image` is
    `measure.prepare(frame, levels)`. `asm` is the checked entry point; the module docstring
    gives the algorithm."""
    pose = Similarity2D(
        jnp.asarray(pose.translation, jnp.float32),
        jnp.asarray(pose.scale, jnp.float32),
        jnp.asarray(pose.angle, jnp.float32),
    )
    b = jnp.asarray(b, jnp.float32)
    counts, done, histories = [], None, []
    for level in reversed(range(image.levels)):
        factor = 0.5**level
        pose_l, b, shape, it, done, history = _level_search(
            model, measure, image, level, _scaled(pose, factor), b, options,
            jnp.float32(options.tol * factor),
        )
        pose = _scaled(pose_l, 1.0 / factor)
        counts.append(it)
        histories.append(history)
    # The finest level's last instance is the final shape, its last history entry the
    # final fitness (the same function on the same full-resolution edge image).
    return ASMResult(pose, b, shape, history[it - 1], jnp.stack(histories), jnp.stack(counts),
                     done)


# `jax.jit` rather than `equinox.filter_jit`: every model and image leaf is an array, and
# filter_jit's partitioning of the arguments costs a few hundred µs a call, as much as a
# whole single-shape search.
_asm_search_jit = jax.jit(asm_search)

_MEASURE_FIELDS = ("n_samples", "spacing", "closed", "parts", "sigma", "smooth",
                   "full_strength", "polarity", "min_strength")


def _checked(model, measure, options) -> tuple[ContourMeasure, ASMOptions]:
    """The checks `asm` and `asm_track` share: a 2D model the measure can measure, and the
    search options (ASMOptions fields as keywords)."""
    check_model(model, 2, "image search")
    check_measure(measure, model.n_landmarks)
    misplaced = sorted(set(options) & set(_MEASURE_FIELDS))
    if misplaced:
        raise ValueError(f"{misplaced[0]}: a measurement setting; pass "
                         f"measure=ContourMeasure({misplaced[0]}=...) instead")
    unknown = sorted(set(options) - set(ASMOptions.__dataclass_fields__))
    if unknown:
        raise ValueError(f"{unknown[0]}: not an ASM option; expected some of "
                         f"{tuple(ASMOptions.__dataclass_fields__)}")
    return measure, ASMOptions(**options)


def asm(
    model: AbstractShapeModel,
    image: ArrayIn | PreparedImage,
    pose: Similarity2D,
    b: ArrayIn | None = None,
    *,
    measure: ContourMeasure = ContourMeasure(),
    levels: int = 1,
    **options,
) -> ASMResult:
    """Active Shape Model search of `model` in `image` from `pose` (and `b`, default 0).

    The algorithm is in the module docstring (Heap 1998, §2.2.3, eqs 2.7-2.12; §3.5, eq 3.10
    through the model's `residual_to_params`; §4.5, the model's `constrain` after every
    iteration; §6.3.2, weighted and directional updates). One compiled call for the whole
    search, every level and iteration; it compiles once per model type and size, image size,
    measure and options.

    **Arguments:**
    - `model`: a 2D shape model (PDM, HybridPDM, HPDM, PolynomialPDM, ...).
    - `image`: `(H, W)` grey image (float intensities nominally in [0, 1], or uint8), or a
      `PreparedImage` from `measure.prepare` (then `levels` is its own).
    - `pose`: the starting `Similarity2D` (model frame -> image).
    - `b`: starting shape parameters `(t,)`.
    - `measure`: the `jaxshape.image.ContourMeasure` (profiles, edges, smoothing, fitness).
    - `levels`: the pyramid's levels, searched coarsest first.
    - `**options`: the fields of `ASMOptions` (`n_iter=20`, `weighting="none"`,
      `shape_update="exact"`, `tol=0.01`, `history=True`).

    **Returns:** an `ASMResult`.
    """
    measure, opts = _checked(model, measure, options)
    prepared = image if isinstance(image, PreparedImage) else measure.prepare(image, levels)
    pose = check_similarity2d(pose)
    b = check_params(model, b)
    return _asm_search_jit(model, measure, prepared, pose, b, opts)


class ASMTrack(eqx.Module):
    """ASM tracking over a sequence: one `ASMResult` field per frame (leading axis `T`):
    `pose`, `b`, `shape` `(T, N, 2)`, `fitness` `(T,)`, `n_iter` `(T, levels)`, `converged`."""

    pose: Similarity2D
    b: Float[Array, "T t"]
    shape: Float[Array, "T N 2"]
    fitness: Float[Array, " T"]
    n_iter: Int[Array, "T L"]
    converged: Bool[Array, " T"]


@functools.partial(jax.jit, static_argnums=(6,))
def _track_jit(model, measure, frames, pose, b, opts: ASMOptions, levels: int) -> ASMTrack:
    # A track keeps each frame's result, not its fitness history: skip scoring it.
    opts = dataclasses.replace(opts, history=False)

    def step(carry, frame):
        pose, b = carry
        r = asm_search(model, measure, measure.prepare(frame, levels), pose, b, opts)
        return (r.pose, r.b), (r.pose, r.b, r.shape, r.fitness, r.n_iter, r.converged)

    _, out = lax.scan(step, (pose, b), frames)
    return ASMTrack(*out)


def asm_track(
    model: AbstractShapeModel,
    frames: ArrayIn,
    pose: Similarity2D,
    b: ArrayIn | None = None,
    *,
    measure: ContourMeasure = ContourMeasure(),
    levels: int = 1,
    **options,
) -> ASMTrack:
    """Track with ASM over a sequence (Heap 1998, §2.2.3: "initialising the model in an image
    frame at the final rest position from the previous frame"): frame `k`'s search starts
    from frame `k-1`'s result, the first from `pose`, `b`. The whole sequence is one
    `lax.scan` in one compiled call, each frame prepared (`measure.prepare`) inside it.

    **Arguments:** `frames` `(T, H, W)` grey frames (float, or uint8 divided by 255); the
    rest as `asm`.

    **Returns:** an `ASMTrack`.
    """
    measure, opts = _checked(model, measure, options)
    frames = check_frames(frames)
    levels = check_positive_int(levels, "levels")
    pose = check_similarity2d(pose)
    b = check_params(model, b)
    return _track_jit(model, measure, frames, pose, b, opts, levels)
