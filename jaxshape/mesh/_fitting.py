"""Guided three-stage fitting of a simplex mesh to a 3D volume (Heap 1998, §6.2.6-6.2.7).

Every vertex moves by eq. 6.2 under Delingette's internal force (`internal_force`), guiding
springs to hand-placed targets (eq. 6.3) and image forces that pull it along its normal to the
strongest edge within a fixed distance. The thesis's schedule:

1. gross location with guiding forces alone, the stable shape `Φ = 0` (from a random or
   initial mesh) or the initial shape's angles `Φ = φ^0` (from a previous example's fit);
2. refinement with image forces and the guides, `Φ = 0` (maximum continuity);
3. fine tuning with image forces only (the guides removed), still `Φ = 0`.

The first hand took 200 / 200 / 60 iterations (460), later ones 50 / 50 / 25 (125). Each stage
is one compiled `lax.scan`; the compiled stages are cached by mesh size, volume shape,
iteration count and the static options, so every further example of the same size reuses them.
Units are voxels (millimetres on the thesis's 1 mm grid).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._validation import (
    ArrayIn,
    Checked,
    as_float_array,
    check_finite,
    check_positive_float,
    is_tracer,
)
from ..image.internal import (
    check_polarity,
    check_volume,
    pack_volume,
    peak_changes,
    profile_offsets,
    profile_points,
    sample_packed_volume,
)
from ._simplex import _angles_jit, _check_mesh_points, _internal_force, _step
from ._topology import SimplexTopology, vertex_normals

# How many times the compiled stage has been traced (tests check that a second example of the
# same size compiles nothing new).
TRACE_COUNT = {"stage": 0}


class Guides(NamedTuple):
    """Guiding springs: vertex `index[g]` is pulled towards `target[g]` (Heap 1998, eq. 6.3).

    - `index`: `(G,)` int vertex indices.
    - `target`: `(G, 3)` ideal positions `D_i`, `(x, y, z)` voxels.
    """

    index: Int[Array, " G"]
    target: Float[Array, "G 3"]


class FitOptions(eqx.Module):
    """The forces' gains and the edge search of `fit_simplex_mesh` (Heap 1998, §6.2.6).

    **Fields:**
    - `alpha`: internal force gain `α` (`F_int = α (P̃ - P)`), in `[0, 1]`.
    - `beta`: image force gain `β` (`F_ext = β t_i n_i`), in `[0, 1]`.
    - `guide_k`: spring stiffness `k_i` of eq. 6.3 (0.7: "relatively rapid convergence whilst
      avoiding oscillation"), in `[0, 1]`.
    - `damping`: `γ` of eq. 6.2, in `[0, 1]`.
    - `n_samples`: samples per profile along the normal, odd `K >= 3` (static); the search
      reaches `(K-1)/2 * spacing` voxels either side of the vertex.
    - `spacing`: distance between profile samples (voxels, > 0).
    - `polarity`: the edges sought along the outward normal (static): `-1` intensity falling
      (a bright object on a dark background, the thesis's thresholded hands), `+1` rising,
      `0` either.
    - `min_strength`: the intensity change an edge must exceed; a vertex finding none gets no
      image force and is "pulled into position by its neighbours".
    - `max_step`: the largest distance a vertex may move in one iteration (voxels, > 0). The
      simplex-angle force is stiff where a neighbourhood folds or its neighbours fall in line
      (the circumcircle grows without bound); bounding the step keeps the explicit update of
      eq. 6.2 stable there without changing it anywhere else.
    """

    alpha: float = 0.3
    beta: float = 0.5
    guide_k: float = 0.7
    damping: float = 0.5
    n_samples: int = eqx.field(static=True, default=15)
    spacing: float = 1.0
    polarity: int = eqx.field(static=True, default=-1)
    min_strength: float = 0.1
    max_step: float = 2.0

    def __check_init__(self):
        for name in ("alpha", "beta", "guide_k", "damping"):
            value = check_positive_float(getattr(self, name), name, allow_zero=True)
            if value > 1.0:
                raise ValueError(f"{name}: expected a number in [0, 1], got {value!r}")
        check_positive_float(self.spacing, "spacing")
        check_positive_float(self.min_strength, "min_strength", allow_zero=True)
        check_positive_float(self.max_step, "max_step")
        check_polarity(self.polarity)
        k = self.n_samples
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 3 or k % 2 == 0:
            raise ValueError(f"n_samples: expected an odd integer >= 3, got {k!r}")

    def _gains(self) -> Float[Array, "7"]:
        return jnp.asarray(
            [self.alpha, self.beta, self.guide_k, self.damping, self.spacing, self.min_strength,
             self.max_step],
            dtype=jnp.float32,
        )


class FitResult(eqx.Module):
    """The outcome of `fit_simplex_mesh`.

    **Fields:**
    - `points`: `(V, 3)` the fitted vertices.
    - `displacement`: `(T,)` the mean distance the vertices moved in each iteration (voxels),
      `T` the total number of iterations: the convergence record.
    - `residual`: `(T,)` the mean `|truth_sdf(P)|` after each iteration (voxels), or `None`
      when no `truth_sdf` was given.
    - `stage_iterations`: the iterations run in each of the three stages (static).
    """

    points: Float[Array, "V 3"]
    displacement: Float[Array, " T"]
    residual: Float[Array, " T"] | None
    stage_iterations: tuple[int, int, int] = eqx.field(static=True)


def _image_force(
    quads, shape, points, normals, spacing, min_strength, beta, n_samples, polarity
):
    """`β t_i n_i` from the volume packed by `pack_volume` (of static `shape`)."""
    samples = profile_points(points, normals, profile_offsets(n_samples, spacing))
    profiles = sample_packed_volume(quads, shape, samples)  # (K, V)
    edges = peak_changes(profiles, spacing, min_strength, polarity)
    return beta * edges.distance[:, None] * normals


_image_force_jit = jax.jit(_image_force, static_argnums=(1, 7, 8))


def _guide_force(points, guide_index, guide_target, k):
    return jnp.zeros_like(points).at[guide_index].add(k * (guide_target - points[guide_index]))


_guide_force_jit = jax.jit(_guide_force)
_normals_jit = jax.jit(vertex_normals)


@eqx.filter_jit
def _run_stage(
    points, previous, quads, neighbours, guide_index, guide_target, target_angles, gains,
    shape, n_iter, n_samples, polarity, use_image, use_guides, truth_sdf,
):
    TRACE_COUNT["stage"] += 1
    alpha, beta, guide_k, damping, spacing, min_strength, max_step = (gains[i] for i in range(7))
    eps = jnp.full(points.shape, 1.0 / 3.0, dtype=points.dtype)

    def body(carry, _):
        p, p_prev = carry
        force = _internal_force(p, neighbours, target_angles, eps, alpha)
        if use_image:
            normals = vertex_normals(p, neighbours)
            force = force + _image_force(
                quads, shape, p, normals, spacing, min_strength, beta, n_samples, polarity
            )
        if use_guides:
            force = force + _guide_force(p, guide_index, guide_target, guide_k)
        step = _step(p, p_prev, force, damping) - p
        length = jnp.linalg.norm(step, axis=-1, keepdims=True)
        p_new = p + step * jnp.minimum(1.0, max_step / jnp.maximum(length, 1e-12))
        moved = jnp.mean(jnp.linalg.norm(p_new - p, axis=-1))
        residual = jnp.mean(jnp.abs(truth_sdf(p_new))) if truth_sdf is not None else moved
        return (p_new, p), (moved, residual)

    (p, p_prev), (moved, residual) = jax.lax.scan(body, (points, previous), None, length=n_iter)
    return p, p_prev, moved, residual


def image_forces(
    volume: ArrayIn,
    points: ArrayIn,
    neighbours: ArrayIn,
    *,
    beta: float = 1.0,
    n_samples: int = 15,
    spacing: float = 1.0,
    polarity: int = -1,
    min_strength: float = 0.0,
) -> Float[Array, "V 3"]:
    """Image forces on every vertex, `F_ext = β t_i n_i` (Heap 1998, §6.2.6).

    The profile of `n_samples` trilinear samples along the vertex normal `n_i` (the normal of
    its neighbours' plane), centred on the vertex, gives the strongest edge within
    `(n_samples - 1)/2 * spacing` voxels (`jaxshape.image.profile_edges`), at signed distance
    `t_i` along `n_i`. Vertices that find no edge (peak change `<= min_strength`) get no force.

    **Arguments:**
    - `volume`: `(Z, Y, X)` volume.
    - `points`: `(V, 3)` vertices, `(x, y, z)` voxels.
    - `neighbours`: `(V, 3)` neighbour indices or a `SimplexTopology`.
    - `beta`, `n_samples`, `spacing`, `polarity`, `min_strength`: as `FitOptions`.

    **Returns:** `(V, 3)` forces (voxels).
    """
    volume = check_volume(volume)
    points, neighbours = _check_mesh_points(points, neighbours)
    opts = FitOptions(
        beta=beta, n_samples=n_samples, spacing=spacing, polarity=polarity,
        min_strength=min_strength,
    )
    normals = _normals_jit(points, neighbours)
    return _image_force_jit(
        pack_volume(volume), tuple(volume.shape), points, normals,
        jnp.float32(opts.spacing), jnp.float32(opts.min_strength), jnp.float32(opts.beta),
        opts.n_samples, opts.polarity,
    )


def _check_guides(guides, n_vertices: int) -> Guides:
    if not isinstance(guides, tuple) or len(guides) != 2:
        raise ValueError(
            f"guides: expected Guides(index, target) or an (index, target) pair, got "
            f"{type(guides).__name__}"
        )
    index, target = guides
    if is_tracer(index):
        raise ValueError("guides.index: expected concrete indices, got a traced array")
    idx = np.asarray(index)
    if idx.ndim != 1 or not (np.issubdtype(idx.dtype, np.integer) or idx.size == 0):
        raise ValueError(
            f"guides.index: expected a (G,) integer array, got {idx.dtype} {idx.shape}"
        )
    if idx.size and (idx.min() < 0 or idx.max() >= n_vertices):
        raise ValueError(
            f"guides.index: expected vertex indices in [0, {n_vertices}), got "
            f"[{idx.min()}, {idx.max()}]"
        )
    if len(np.unique(idx)) != idx.size:
        raise ValueError("guides.index: expected each vertex to be guided at most once")
    tgt = as_float_array(target, "guides.target")
    if tgt.shape != (idx.size, 3):
        raise ValueError(
            f"guides.target: expected shape ({idx.size}, 3), one (x, y, z) per guided vertex, "
            f"got {tuple(tgt.shape)}"
        )
    check_finite(tgt, "guides.target")
    return Guides(jnp.asarray(idx, dtype=jnp.int32), tgt.astype(jnp.float32))


def guiding_forces(
    points: ArrayIn, guides: Guides | tuple, k: float = 0.7
) -> Float[Array, "V 3"]:
    """Guiding forces, `S_i = k_i (D_i - P_i)` on the guided vertices, zero elsewhere (Heap
    1998, eq. 6.3).

    **Arguments:**
    - `points`: `(V, 3)` vertices.
    - `guides`: `Guides(index (G,), target (G, 3))`.
    - `k`: the stiffness `k_i` (0.7 in the thesis), in `[0, 1]`.

    **Returns:** `(V, 3)` forces.
    """
    points = as_float_array(points, "points")
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected vertices of shape (V, 3), got {tuple(points.shape)}")
    check_finite(points, "points")
    guides = _check_guides(guides, points.shape[0])
    k = FitOptions(guide_k=k).guide_k
    return _guide_force_jit(
        points.astype(jnp.float32), guides.index, guides.target, jnp.float32(k)
    )


def _check_iterations(iterations) -> tuple[int, int, int]:
    try:
        its = tuple(iterations)
    except TypeError:
        its = ()
    if len(its) != 3 or any(
        isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0 for n in its
    ):
        raise ValueError(
            f"iterations: expected three integers >= 0 (guides, image + guides, image), got "
            f"{iterations!r}"
        )
    return tuple(int(n) for n in its)


def fit_simplex_mesh(
    volume: ArrayIn,
    topology: Checked,
    initial: ArrayIn,
    *,
    guides: Checked = None,
    iterations: Checked = (200, 200, 60),
    keep_shape: bool = False,
    options: Checked = None,
    truth_sdf: Callable[[Array], Array] | None = None,
) -> FitResult:
    """Fit a simplex mesh to a volume by the three-stage guided deformation of Heap (1998),
    §6.2.6 (eqs. 6.2, 6.3; the schedule in the module docstring).

    Stage 1 (`iterations[0]`): internal force and guides (without guides, internal force
    alone), stable shape `Φ = 0`, or `Φ = φ^0`, the angles of `initial`, when `keep_shape`.
    Stage 2 (`iterations[1]`): internal (`Φ = 0`), image and guiding forces. Stage 3
    (`iterations[2]`): internal (`Φ = 0`) and image forces. The vertices start at rest
    (`P^{-1} = P^0`); velocity carries over from stage to stage.

    **Arguments:**
    - `volume`: `(Z, Y, X)` volume indexed `[z, y, x]` (e.g. `preprocess_volume`'s binary one).
    - `topology`: the mesh's `SimplexTopology`.
    - `initial`: `(V, 3)` starting vertices `(x, y, z)` (random, a sphere, a previous fit).
    - `guides`: optional `Guides(index, target)`: hand-placed targets for some vertices.
    - `iterations`: iterations of the three stages (thesis: 200/200/60 first, then 50/50/25).
    - `keep_shape`: stage 1's stable shape is the initial shape (`Φ = φ^0`), not `Φ = 0`.
    - `options`: `FitOptions` (gains, damping, edge search).
    - `truth_sdf`: optional JAX-traceable `(V, 3) -> (V,)` signed distance to the true surface;
      its mean absolute value is recorded after every iteration.

    **Returns:** a `FitResult` (final points, per-iteration displacement and residual).
    """
    volume = check_volume(volume)
    if not isinstance(topology, SimplexTopology):
        raise ValueError(f"topology: expected a SimplexTopology, got {type(topology).__name__}")
    initial, neighbours = _check_mesh_points(initial, topology, "initial")
    v = initial.shape[0]
    options = FitOptions() if options is None else options
    if not isinstance(options, FitOptions):
        raise ValueError(f"options: expected FitOptions, got {type(options).__name__}")
    its = _check_iterations(iterations)
    if truth_sdf is not None and not callable(truth_sdf):
        raise ValueError(f"truth_sdf: expected a callable or None, got {truth_sdf!r}")
    if guides is None:
        guide = Guides(jnp.zeros((0,), jnp.int32), jnp.zeros((0, 3), jnp.float32))
    else:
        guide = _check_guides(guides, v)
    has_guides = guide.index.shape[0] > 0
    flat = jnp.zeros((v,), jnp.float32)
    stage_one_angles = _angles_jit(initial, neighbours) if keep_shape else flat
    gains = options._gains()
    stages = (
        (its[0], False, has_guides, stage_one_angles),
        (its[1], True, has_guides, flat),
        (its[2], True, False, flat),
    )
    # Packed once per fit for the image stages.
    quads = pack_volume(volume) if its[1] + its[2] > 0 else None
    unused = jnp.zeros((1, 4), volume.dtype)
    shape = tuple(int(n) for n in volume.shape)
    p, p_prev = initial, initial
    moved, residual = [], []
    for n_iter, use_image, use_guides, angles in stages:
        if n_iter == 0:
            continue
        # The guides-only stage gets a stand-in volume, so it compiles once whatever the size.
        stage_volume, stage_shape = (quads, shape) if use_image else (unused, None)
        p, p_prev, m, r = _run_stage(
            p, p_prev, stage_volume, neighbours, guide.index, guide.target, angles, gains,
            stage_shape, n_iter, options.n_samples, options.polarity, use_image, use_guides,
            truth_sdf,
        )
        moved.append(m)
        residual.append(r)
    empty = jnp.zeros((0,), jnp.float32)
    moved = jnp.concatenate(moved) if moved else empty
    residual = (jnp.concatenate(residual) if residual else empty) if truth_sdf is not None else None
    return FitResult(p, moved, residual, its)
