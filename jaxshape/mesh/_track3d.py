r"""Tracking a 3D PDM from 2D images: the 3D Active Shape Model of Heap (1998), §6.3-6.5.

One iteration, with the posed model `X_i = s R x_i + u` (eq 6.5), `x = x̄ + P b` (eq 6.4):

1. **Evidence** (§6.3.1), in each view (`View`, scaled orthographic): the unit normal `n_i`
   of the plane through vertex `i`'s three neighbours (`vertex_normals`); the vertex is on
   the projected boundary when `n_i` is within `max_angle_deg` (30°) of the image plane
   (`boundary_vertices`), and visible unless a facet occludes it (eqs 6.19-6.20,
   `occluded_vertices`; option `occlusion`). For each such vertex the strongest edge along
   the projection of `n_i` into the image (normalised) is found by
   `jaxshape.image.strongest_edges`' search; its pixel movement is mapped back to a world
   movement `dX_i` with zero depth in that view's frame, and `W_i` is the edge's strength.
   Other vertices get `dX_i = 0`, `W_i = 0`.
2. **Stereo** (§6.5.1): with several views, every view's evidence is taken in world
   coordinates and, where a vertex has evidence in more than one view, the strongest is kept.
3. **Update** (eqs 6.8-6.18): `jaxshape.mesh._update3d` (module docstring there): weighted
   Arun pose, scale as a ratio (`s' = s ds`, or fixed, §6.4), pose-compensated residual in
   the model frame, weighted per-mode shape update, then the PDM constraint. Optionally the
   directional weights of eqs 6.15-6.18.

The thesis performs "only a single iteration" per frame (`n_iter=1`, the default); the
model's pose in one frame starts the next. `track3d` runs a whole sequence in one
`lax.scan` under `jit`.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float, Int

from .._validation import (
    ArrayIn,
    Checked,
    as_float_array,
    check_finite,
    check_positive_float,
    check_positive_int,
)
from ..geometry import Similarity3D
from ..image import ContourMeasure
from ..image.internal import check_frames, check_image, gaussian_taps, pack, smooth_axis
from ..models import AbstractShapeModel
from ..models.internal import check_model
from ._camera import View, boundary_vertices, check_views
from ._occlusion import occluded_vertices
from ._topology import SimplexTopology, vertex_normals
from ._update3d import model_update

SHAPE_UPDATES = ("exact", "diagonal")


TRACK3D_MEASURE = ContourMeasure(smooth=0.0)
"""The 3D tracker's default measurement: 21 samples 1 px apart along each projected normal,
either polarity, on the unsmoothed frame (`jaxshape.image.ContourMeasure`)."""


class Track3DOptions(eqx.Module):
    """The settings of the 3D tracker beyond its measurement (the `ContourMeasure` passed
    beside them gives the edge search: `n_samples`, `spacing`, `polarity`, `min_strength`,
    and the frame's `smooth`ing). All but `directional` and `fixed_scale` are static (one
    compilation per distinct set); those two only change arithmetic and are passed into the
    compiled tracker as arrays.

    - `max_angle_deg` (30): a vertex is on the boundary when its normal is within this angle
      of the image plane (§6.3.1: 30°).
    - `occlusion` (True): drop vertices a facet occludes (eqs 6.19-6.20).
    - `occlusion_chunk` (None): optional vertices per block in the occlusion test (memory).
    - `directional` (True): the directional weights of eqs 6.15-6.18 (else "simply
      weighted").
    - `fixed_scale` (False): hold the scale `s` constant (§6.4).
    - `n_iter` (1): iterations per frame (the thesis: 1).
    - `shape_update` (`"exact"`): `"exact"` (normal equations) or `"diagonal"` (eq 6.14 as
      printed).
    """

    max_angle_deg: float = eqx.field(static=True, default=30.0)
    occlusion: bool = eqx.field(static=True, default=True)
    occlusion_chunk: int | None = eqx.field(static=True, default=None)
    directional: bool = eqx.field(static=True, default=True)
    fixed_scale: bool = eqx.field(static=True, default=False)
    n_iter: int = eqx.field(static=True, default=1)
    shape_update: str = eqx.field(static=True, default="exact")

    def __check_init__(self):
        angle = check_positive_float(self.max_angle_deg, "max_angle_deg")
        if angle > 90.0:
            raise ValueError(f"max_angle_deg: expected an angle in (0, 90], got {angle}")
        if self.occlusion_chunk is not None:
            check_positive_int(self.occlusion_chunk, "occlusion_chunk")
        check_positive_int(self.n_iter, "n_iter")
        if self.shape_update not in SHAPE_UPDATES:
            raise ValueError(
                f"shape_update: expected one of {SHAPE_UPDATES}, got {self.shape_update!r}"
            )
        for name in ("occlusion", "directional", "fixed_scale"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected True or False, got {getattr(self, name)!r}")


class Track3DState(eqx.Module):
    """The tracker's state: the pose `(u, s, R)` (eq 6.5) and the shape parameters `b`.

    **Fields:**
    - `pose`: a `Similarity3D` (`translation` `u`, `scale` `s`, `rotation` `R`).
    - `b`: `(t,)` shape parameters.
    """

    pose: Similarity3D
    b: Float[Array, " t"]

    @classmethod
    def create(cls, translation=(0.0, 0.0, 0.0), scale=1.0, rotation=None, b=None,
               *, n_params: int | None = None) -> Track3DState:
        """A state from plain numbers (`b` zeros of length `n_params` when not given)."""
        if b is None:
            if n_params is None:
                raise ValueError("b: give b or n_params")
            b = jnp.zeros(check_positive_int(n_params, "n_params"), jnp.float32)
        return cls(Similarity3D.create(translation, scale, rotation),
                   jnp.asarray(b, jnp.float32))


class Evidence3D(eqx.Module):
    """Image evidence for every vertex, in world coordinates (§6.3.1, §6.5.1).

    - `movement`: `(N, 3)` suggested world movements `dX_i` (zero depth in their view).
    - `weight`: `(N,)` `W_i` (0: no evidence).
    - `direction`: `(N, 3)` the unit world direction the edge was sought along.
    - `translation_weights`: `(N, 3, 3)` `Qᵀ diag(a_i, b_i, 0) Q`, eq 6.8 / 6.15's weight
      vector in the frame of the view the evidence came from.
    - `view`: `(N,)` int32 index of that view (-1: none).
    """

    movement: Float[Array, "N 3"]
    weight: Float[Array, " N"]
    direction: Float[Array, "N 3"]
    translation_weights: Float[Array, "N 3 3"]
    view: Int[Array, " N"]


class Track3DResult(eqx.Module):
    """Per-frame output of `track3d` (leading axis `T`).

    - `translation` `(T, 3)`, `scale` `(T,)`, `rotation` `(T, 3, 3)`: the pose after each
      frame; `b` `(T, t)`; `n_evidence` `(T,)` int32, the vertices with evidence in the
      frame's last iteration.
    """

    translation: Float[Array, "T 3"]
    scale: Float[Array, " T"]
    rotation: Float[Array, "T 3 3"]
    b: Float[Array, "T t"]
    n_evidence: Int[Array, " T"]

    @property
    def final_state(self) -> Track3DState:
        return Track3DState(Similarity3D(self.translation[-1], self.scale[-1],
                                         self.rotation[-1]), self.b[-1])


def posed_points(model, state: Track3DState) -> Float[Array, "N 3"]:
    """The posed model `X = s R (x̄ + P b) + u` (eqs 6.4-6.5). Pure."""
    return state.pose.apply(model.from_params(state.b))


def _view_evidence(packed, X, normals, view: View, faces, opts: Track3DOptions,
                   measure: ContourMeasure, directional):
    boundary = boundary_vertices(normals, view, opts.max_angle_deg)
    n2 = view.project_vectors(normals)
    length = jnp.linalg.norm(n2, axis=-1, keepdims=True)
    n2 = jnp.where(length > 0, n2 / jnp.where(length > 0, length, 1.0), 0.0)
    edges = measure.edges(measure.profiles(packed, view.project(X), n2), n2)
    ok = boundary & (length[:, 0] > 0)
    if opts.occlusion:
        ok = ok & ~occluded_vertices(view.to_frame(X), faces, chunk_size=opts.occlusion_chunk)
    W = jnp.where(ok, edges.weight, 0.0)
    dX = jnp.where(ok[:, None], view.unproject_movement(edges.movement), 0.0)
    direction = n2 @ view.rotation[:2]  # unit: Q's rows are orthonormal
    # eq 6.15 (per axis of the view frame) or eq 6.8
    diag = jnp.where(directional, W[:, None] * jnp.abs(n2), jnp.stack([W, W], axis=-1))
    q = view.rotation[:2]
    M = jnp.einsum("ai,na,aj->nij", q, diag, q)
    return W, dX, direction, M


def gather_evidence(model, topology: SimplexTopology, views: tuple[View, ...], packed,
                    state: Track3DState, opts: Track3DOptions,
                    measure: ContourMeasure = TRACK3D_MEASURE, directional=None) -> Evidence3D:
    """Steps 1-2 of the module docstring for one frame (a `PackedImage` every view samples,
    the frame's grey levels). Pure, no checks. `directional` (default
    `opts.directional`) may be a traced bool."""
    if directional is None:
        directional = opts.directional
    X = posed_points(model, state)
    normals = vertex_normals(X, topology.neighbours)
    per_view = [_view_evidence(packed, X, normals, v, topology.faces, opts, measure, directional)
                for v in views]
    W, dX, direction, M = (jnp.stack(parts) for parts in zip(*per_view))
    best = jnp.argmax(W, axis=0)  # the strongest measurement of each vertex (§6.5.1)
    idx = jnp.arange(W.shape[1])
    w = W[best, idx]
    view_id = jnp.where(w > 0, best, -1).astype(jnp.int32)
    return Evidence3D(dX[best, idx], w, direction[best, idx], M[best, idx], view_id)


def _iteration(model, topology, views, packed, state: Track3DState, opts: Track3DOptions,
               measure, flags):
    directional, fixed_scale = flags
    ev = gather_evidence(model, topology, views, packed, state, opts, measure, directional)
    # eq 6.18: the same per-axis weights as eq 6.15; else W_i I (eq 6.14)
    iso = ev.weight[:, None, None] * jnp.eye(3, dtype=ev.weight.dtype)
    Wb = jnp.where(directional, ev.translation_weights, iso)
    pose, b = model_update(model, state.pose, state.b, ev.movement, ev.weight,
                           ev.translation_weights, Wb, ev.direction,
                           directional=directional, fixed_scale=fixed_scale,
                           exact=opts.shape_update == "exact")
    return Track3DState(pose, b), jnp.sum(ev.weight > 0).astype(jnp.int32)


def _flags(opts: Track3DOptions, flags):
    return (opts.directional, opts.fixed_scale) if flags is None else flags


def _grey(image, measure: ContourMeasure):
    """The frame's grey levels, smoothed by the measure and packed with a 1 px margin: each
    profile sample is clamped to the frame on its own (the 2D searches' wider margin, which
    clamps each landmark instead, reads the same values but rounds the sample positions
    differently, and a 3D track is sensitive to that over a sequence)."""
    image = image.astype(jnp.float32)
    if measure.smooth > 0:
        taps = gaussian_taps(measure.smooth)
        image = smooth_axis(smooth_axis(image, taps, 0), taps, 1)
    return pack(image, 1)


def step_frame(model, topology, views, image, state: Track3DState, opts: Track3DOptions,
               measure: ContourMeasure = TRACK3D_MEASURE, flags=None):
    """`opts.n_iter` iterations on one `(H, W)` frame: `(state', n_evidence)`. Pure.
    `flags`: optional traced `(directional, fixed_scale)` overriding `opts`'."""
    flags = _flags(opts, flags)
    packed = _grey(image, measure)
    if opts.n_iter == 1:
        return _iteration(model, topology, views, packed, state, opts, measure, flags)

    def body(carry, _):
        new, count = _iteration(model, topology, views, packed, carry, opts, measure, flags)
        return new, count

    state, counts = lax.scan(body, state, None, length=opts.n_iter)
    return state, counts[-1]


def _split(opts: Track3DOptions):
    """The options as (static part, traced flags): the weighting and the scale switch only
    change arithmetic, so they travel as arrays and one compilation serves them all."""
    static = dataclasses.replace(opts, directional=False, fixed_scale=False)
    return static, (jnp.asarray(opts.directional), jnp.asarray(opts.fixed_scale))


@jax.jit
def _step_jit(model, topology, views, image, state, opts, measure, flags):
    return step_frame(model, topology, views, image, state, opts, measure, flags)


@jax.jit
def _track_jit(model, topology, views, frames, state: Track3DState, opts: Track3DOptions,
               measure, flags):
    """`track3d` without the checks."""

    def step(carry, frame):
        new, count = step_frame(model, topology, views, frame, carry, opts, measure, flags)
        p = new.pose
        return new, (p.translation, p.scale, p.rotation, new.b, count)

    _, out = lax.scan(step, state, frames)
    return Track3DResult(*out)


def _check_model(model, topology) -> AbstractShapeModel:
    check_model(model, 3, "3D tracking")
    if not isinstance(topology, SimplexTopology):
        raise ValueError(f"topology: expected a SimplexTopology, got {type(topology).__name__}")
    if model.n_landmarks != topology.n_vertices:
        raise ValueError(f"topology: expected {model.n_landmarks} vertices like the model, got "
                         f"{topology.n_vertices}")
    return model


def _check_state(model, state) -> Track3DState:
    if not isinstance(state, Track3DState):
        raise ValueError(f"state: expected a Track3DState, got {type(state).__name__}")
    p = state.pose
    shapes = {"translation": (3,), "scale": (), "rotation": (3, 3)}
    for name, shape in shapes.items():
        leaf = as_float_array(getattr(p, name), f"state.pose.{name}")
        if leaf.shape != shape:
            raise ValueError(f"state.pose.{name}: expected shape {shape}, got {leaf.shape}")
        check_finite(leaf, f"state.pose.{name}")
    b = as_float_array(state.b, "state.b")
    if b.shape != (model.n_params,):
        raise ValueError(f"state.b: expected shape ({model.n_params},), got {tuple(b.shape)}")
    check_finite(b, "state.b")
    scale = float(p.scale) if not isinstance(p.scale, jax.core.Tracer) else 1.0
    if not scale > 0:
        raise ValueError(f"state.pose.scale: expected a scale > 0, got {scale}")
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return Track3DState(Similarity3D(f32(p.translation), f32(p.scale), f32(p.rotation)), f32(b))


def _check_options(options, measure):
    if options is None:
        options = Track3DOptions()
    if not isinstance(options, Track3DOptions):
        raise ValueError(f"options: expected a Track3DOptions, got {type(options).__name__}")
    if not isinstance(measure, ContourMeasure):
        raise ValueError(f"measure: expected a jaxshape.image.ContourMeasure, got "
                         f"{type(measure).__name__}")
    static, flags = _split(options)
    return static, measure, flags


def track3d_step(
    model: Checked,
    topology: Checked,
    views: Checked,
    image: ArrayIn,
    state: Checked,
    options: Checked = None,
    *,
    measure: Checked = TRACK3D_MEASURE,
) -> tuple[Track3DState, Int[Array, ""]]:
    """One frame of 3D PDM tracking (Heap 1998, §6.3-6.5): `options.n_iter` iterations of
    evidence gathering and the weighted update (module docstring). Compiled once per
    model structure, view count, image size and static options (`directional` and
    `fixed_scale` are not static).

    **Arguments:**
    - `model`: a 3D shape model (`PDM.fit` of `(E, N, 3)` meshes).
    - `topology`: the mesh connectivity (`N` vertices).
    - `views`: a `View`, a sequence of `View`s all sampling `image` (a camera and its
      mirror image, §6.5.1), or `None` for the identity view.
    - `image`: `(H, W)` grey image.
    - `state`: the `Track3DState` to start from.
    - `options`: `Track3DOptions`.
    - `measure`: the `jaxshape.image.ContourMeasure` of the edge search along each projected
      normal (default `TRACK3D_MEASURE`: unsmoothed frames).

    **Returns:** `(state', n_evidence)`, the number of vertices with evidence in the last
    iteration.
    """
    model = _check_model(model, topology)
    views = check_views(views)
    image = check_image(image)
    if not hasattr(image, "shape"):
        raise ValueError("image: expected a plain (H, W) image")
    state = _check_state(model, state)
    return _step_jit(model, topology, views, image, state, *_check_options(options, measure))


def track3d(
    model: Checked,
    topology: Checked,
    frames: ArrayIn,
    init_state: Checked,
    views: Checked = None,
    options: Checked = None,
    *,
    measure: Checked = TRACK3D_MEASURE,
) -> Track3DResult:
    """Track a 3D PDM over a sequence of 2D frames (Heap 1998, §6.3-6.5): each frame starts
    from the previous frame's result, the first from `init_state`; the whole sequence is one
    `lax.scan` in one compiled call (no retrace for another sequence of the same size).

    **Arguments:**
    - `model`, `topology`, `views`, `options`, `measure`: as `track3d_step`.
    - `frames`: `(T, H, W)` grey frames, `T >= 1` (with a mirror rig, each frame is the
      combined image both views sample).
    - `init_state`: the `Track3DState` for the first frame.

    **Returns:** a `Track3DResult`.
    """
    model = _check_model(model, topology)
    views = check_views(views)
    frames = check_frames(frames)
    state = _check_state(model, init_state)
    return _track_jit(model, topology, views, frames, state,
                      *_check_options(options, measure))


def posed_trajectory(model, result: Checked) -> Float[Array, "T N 3"]:
    """The posed model of every frame of a `Track3DResult` (or any result-like object with
    `translation`, `scale`, `rotation`, `b` leading axis `T`): `s_t R_t x(b_t) + u_t`."""
    x = jax.vmap(model.from_params)(jnp.asarray(result.b, jnp.float32))
    rot = jnp.asarray(result.rotation, jnp.float32)
    scale = jnp.asarray(result.scale, jnp.float32)
    return (scale[:, None, None] * jnp.einsum("tij,tnj->tni", rot, x)
            + jnp.asarray(result.translation, jnp.float32)[:, None, :])


class PoseErrors(eqx.Module):
    """Per-frame pose errors of a 3D track against ground truth (leading axis `T`).

    - `translation`: `|u - u*|` (world units); `in_plane`: the same in one view's image
      plane (px), `None` when no view was given.
    - `rotation_deg`: the angle of `R R*ᵀ` (degrees).
    - `scale_ratio`: `s / s*`.
    """

    translation: Float[Array, " T"]
    in_plane: Float[Array, " T"] | None
    rotation_deg: Float[Array, " T"]
    scale_ratio: Float[Array, " T"]


def pose_errors(result: Checked, truth: Checked, view: Checked = None
                ) -> PoseErrors:
    """Compare a track with the ground-truth poses (both `Track3DResult`-like: `translation`
    `(T, 3)`, `scale` `(T,)`, `rotation` `(T, 3, 3)`; `truth.b` is not used).

    **Arguments:**
    - `result`: the tracker's output.
    - `truth`: the true poses, same `T`.
    - `view`: optional `View` in whose image plane to measure the translation (px).

    **Returns:** a `PoseErrors`.
    """
    names = ("translation", "scale", "rotation")
    got = [as_float_array(getattr(result, n), f"result.{n}") for n in names]
    want = [as_float_array(getattr(truth, n), f"truth.{n}") for n in names]
    for n, g, w in zip(names, got, want):
        if g.shape != w.shape:
            raise ValueError(f"truth.{n}: expected shape {tuple(g.shape)} like result.{n}, "
                             f"got {tuple(w.shape)}")
    du = got[0] - want[0]
    rel = jnp.einsum("tij,tkj->tik", got[2], want[2])
    cos = jnp.clip((jnp.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    in_plane = None
    if view is not None:
        if not isinstance(view, View):
            raise ValueError(f"view: expected a View, got {type(view).__name__}")
        in_plane = jnp.linalg.norm(view.project_vectors(du), axis=-1)
    return PoseErrors(jnp.linalg.norm(du, axis=-1), in_plane, jnp.rad2deg(jnp.arccos(cos)),
                      got[1] / want[1])
