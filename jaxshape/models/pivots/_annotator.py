"""The 'annotator' mapping algorithm: rigid parts, the pivots between them, and a mapping
about new pivot landmarks (Heap 1998, §3.3.2).

1. Rigid sets (§3.3.2.1): static landmarks form a base set; sets grow by eq 3.3 on the
   normalised distance-variance matrix (`_rigid_sets`).
2. Pivots (§3.3.2.2): each set gets a local frame per example, and the best pivot between
   every pair of sets is found by linear least squares, eqs 3.4-3.9 (`_pair_pivots`); a pair
   is declared pivoting when its variability, relative angle spread and size-ratio
   constancy pass three tests.
3. The pivotal structure (§3.3.2.3): a breadth-first tree from the largest set; each parented
   set gets a pivot landmark, appended to the training shapes unless an existing landmark is
   always close to it; its landmarks become polar about that pivot.

The numerical stages are batched over trials (`annotator_batch`), which is how the Fig 3.11
benchmark runs hundreds of training sets; only set growing and building the tree loop in
Python, one trial at a time.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..._validation import ArrayIn, check_points, check_positive_float, check_weights
from ...geometry import procrustes
from .._mapping import HybridMapping
from ._pair_pivots import pair_pivots
from ._prune import prune_sets
from ._rigid_sets import _distances, distance_variance, grow_rigid_sets
from ._size import bounding_box_size

#: Relative eigenvalue cut-off of the pivot least squares: in 2D it only guards a pair that
#: never turns (rejected by the angle test anyway), so it sits near float32 precision; in 3D
#: it also drops a hinge's null direction, whose eigenvalue noise lifts to roughly
#: (landmark noise / set radius)² of the largest, well below that of a turning direction,
#: about (angle s.d.)² / 4 (so hinges swinging by at least ~4° are resolved).
RCOND = {2: 1e-6, 3: 1e-3}


class AnnotatorResult(eqx.Module):
    """The output of `annotator`.

    **Fields:**
    - `mapping`: the `HybridMapping` for the augmented shapes (`N + P` landmarks), not yet
      calibrated (`HybridPDM.fit` calibrates it on its aligned training set).
    - `shapes`: `(E, N + P, d)` the training shapes with the `P` new pivot landmarks appended
      (eq 3.8 per example), in the input frame.
    - `rigid_sets`: the rigid sets, tuples of landmark indices, the largest first.
    - `base_set`: the static landmarks (stage 1 of the set growing).
    - `root`: the index (into `rigid_sets`) of the tree's root, the largest set; `-1` when no
      set was found.
    - `parents`: `{child set: parent set}` for every set attached to the tree.
    - `pivot_landmark`: `{child set: landmark index}` of its pivot: `>= N` for a new
      landmark, `< N` where the pivot merged into an existing one.
    - `pivots`: `{child set: (E, d)}` the estimated pivot in each example (eq 3.8), before
      any merging.
    - `variability`: `(G, G)` `V_ab` of every pair of sets (eq 3.9), px.
    - `angle_sd_deg`: `(G, G)` spread of the relative rotation of every pair, degrees.
    - `size_ratio_dev`: `(G, G)` normalised deviation of every pair's size ratio.
    - `accepted`: `(G, G)` which pairs passed all three pivot tests.
    """

    mapping: HybridMapping
    shapes: Float[Array, "E M d"]
    rigid_sets: tuple[tuple[int, ...], ...]
    base_set: tuple[int, ...]
    root: int
    parents: dict[int, int]
    pivot_landmark: dict[int, int]
    pivots: dict[int, np.ndarray]
    variability: np.ndarray
    angle_sd_deg: np.ndarray
    size_ratio_dev: np.ndarray
    accepted: np.ndarray


@jax.jit
def _analyse(shapes, weights):
    """Per trial: each landmark's RMS distance from its mean position after alignment, the
    model size, the mean inter-landmark distance `S̄` and the distance-variance matrix `D`."""
    gpa = procrustes(shapes, weights)
    aligned, mean = gpa.aligned, gpa.mean
    spread = jnp.sqrt(jnp.mean(jnp.sum((aligned - mean) ** 2, axis=-1), axis=0))
    dist, size = _distances(shapes)
    return spread, bounding_box_size(mean), jnp.mean(size), distance_variance(dist, size)


@functools.partial(jax.jit, static_argnames=("rcond",))
def _pairs(shapes, masks, rcond):
    return jax.vmap(pair_pivots, in_axes=(0, 0, None))(shapes, masks, rcond)


def _check_options(rigid_threshold, static_threshold, max_variability, min_angle_sd_deg,
                   max_size_ratio_dev, merge_distance):
    return dict(
        rigid_threshold=check_positive_float(rigid_threshold, "rigid_threshold"),
        static_threshold=check_positive_float(static_threshold, "static_threshold",
                                              allow_zero=True),
        max_variability=check_positive_float(max_variability, "max_variability"),
        min_angle_sd_deg=check_positive_float(min_angle_sd_deg, "min_angle_sd_deg",
                                              allow_zero=True),
        max_size_ratio_dev=check_positive_float(max_size_ratio_dev, "max_size_ratio_dev"),
        merge_distance=check_positive_float(merge_distance, "merge_distance", allow_zero=True),
    )


def _mean_triangle_area(x, i, j, pool):
    u = x[:, j] - x[:, i]
    v = x[:, pool] - x[:, i][:, None]
    return 0.5 * np.linalg.norm(np.cross(u[:, None], v), axis=-1).mean(axis=0)


def _structure(shapes, sets, base_set, stats, opts):
    """Stage 3 for one trial: the tree, the pivot landmarks and the mapping (§3.3.2.3)."""
    e, n, dim = shapes.shape
    n_sets = len(sets)
    pivot, variability, angle_sd, ratio_dev = (np.asarray(s, np.float64)[:n_sets, :n_sets]
                                               for s in stats)
    accepted = ((variability < opts["max_variability"])
                & (angle_sd >= opts["min_angle_sd_deg"])
                & (ratio_dev < opts["max_size_ratio_dev"])
                & ~np.eye(n_sets, dtype=bool))
    # the statistics are symmetric up to rounding; take the pair's verdict from (a < b)
    accepted = np.triu(accepted, 1) | np.triu(accepted, 1).T

    root = 0 if n_sets else -1
    parents: dict[int, int] = {}
    order = [root] if n_sets else []
    for p in order:                                   # breadth-first: shortest chains
        for c in range(n_sets):
            if c != root and c not in parents and accepted[p, c]:
                parents[c] = p
                order.append(c)

    points = np.asarray(shapes, np.float64)
    extra: list[np.ndarray] = []
    pivot_landmark: dict[int, int] = {}
    pivots: dict[int, np.ndarray] = {}
    for c in order[1:]:
        pos = pivot[parents[c], c]                      # (E, d), eq 3.8
        pivots[c] = pos
        existing = np.concatenate([points] + [x[:, None] for x in extra], axis=1)
        dist = np.linalg.norm(existing - pos[:, None], axis=-1)          # (E, M)
        close = np.flatnonzero(np.all(dist < opts["merge_distance"], axis=0))
        if close.size:
            pivot_landmark[c] = int(close[np.argmin(dist[:, close].mean(axis=0))])
        else:
            pivot_landmark[c] = n + len(extra)
            extra.append(pos)
    augmented = np.concatenate([points] + [x[:, None] for x in extra], axis=1)

    # A pivot landmark belongs to its parent set; a landmark in several sets goes with the
    # first in breadth-first order, so every reference is placed before what depends on it.
    effective = {g: list(sets[g]) for g in order}
    for c in order[1:]:
        if pivot_landmark[c] not in effective[parents[c]]:
            effective[parents[c]].append(pivot_landmark[c])
    owner: dict[int, int] = {}
    for g in order:
        for j in effective[g]:
            owner.setdefault(j, g)

    mean_dist = np.linalg.norm(augmented[:, :, None] - augmented[:, None], axis=-1).mean(0)
    refs: dict[int, tuple[int, ...]] = {}
    for c in order[1:]:
        centre = pivot_landmark[c]
        pool = np.asarray([j for j in effective[parents[c]] if j != centre])
        axis = int(pool[np.argmax(mean_dist[centre, pool])])
        if dim == 2:
            refs[c] = (centre, axis)
        else:
            pool2 = np.asarray([j for j in pool if j != axis])
            axis2 = int(pool2[np.argmax(_mean_triangle_area(augmented, centre, axis, pool2))])
            refs[c] = ("cylindrical", centre, axis, axis2)
    polar = {j: refs[g] for j, g in owner.items() if g != root}
    mapping = HybridMapping.create(augmented.shape[1], polar, dim=dim)
    return AnnotatorResult(
        mapping=mapping, shapes=jnp.asarray(augmented, jnp.float32), rigid_sets=tuple(sets),
        base_set=tuple(base_set), root=root, parents=parents, pivot_landmark=pivot_landmark,
        pivots=pivots, variability=variability, angle_sd_deg=angle_sd,
        size_ratio_dev=ratio_dev, accepted=accepted,
    )


def _masks(all_sets, n):
    """Sets of every trial as `(T, G, N)` masks, `G` padded to a power of two, at least 16 (so few
    distinct sizes are compiled); padding repeats a real set, or is every landmark."""
    n_pad = max(2, max(len(s) for s in all_sets))
    n_pad = max(16, 1 << (n_pad - 1).bit_length())
    masks = np.zeros((len(all_sets), n_pad, n), bool)
    for k, sets in enumerate(all_sets):
        for g in range(n_pad):
            members = sets[g] if g < len(sets) else (sets[0] if sets else range(n))
            masks[k, g, list(members)] = True
    return masks


def _sets_of(masks, n_real):
    """Distinct sets of at least three landmarks, the largest first (ties: lowest index)."""
    rows = {tuple(int(i) for i in np.flatnonzero(m)) for m in masks[:n_real]}
    rows = [r for r in rows if len(r) >= 3]
    return tuple(sorted(rows, key=lambda r: (-len(r), r)))


def annotator_batch(
    shapes: ArrayIn,
    *,
    rigid_threshold: float = 2.5e-3,
    static_threshold: float = 0.015,
    max_variability: float = 5.0,
    min_angle_sd_deg: float = 5.0,
    max_size_ratio_dev: float = 0.1,
    merge_distance: float = 5.0,
    prune_factor: float | None = 1.0,
    weights: ArrayIn | None = None,
) -> list[AnnotatorResult]:
    """`annotator` on many training sets of the same size at once: `(T, E, N, d)` in, one
    `AnnotatorResult` per training set out. Alignment, `D`, set pruning, the set frames and
    every pair's pivot run vmapped over the trials (compiled once per size); set growing and
    the tree run per trial. Arguments as `annotator`."""
    shapes = check_points(shapes, "shapes", rank=4)
    t, e, n, dim = shapes.shape
    if e < 3:
        raise ValueError(f"shapes: expected at least 3 examples, got {e}")
    if n < 3:
        raise ValueError(f"shapes: expected at least 3 landmarks, got {n}")
    opts = _check_options(rigid_threshold, static_threshold, max_variability,
                          min_angle_sd_deg, max_size_ratio_dev, merge_distance)
    if prune_factor is not None:
        prune_factor = check_positive_float(prune_factor, "prune_factor")
    w = jnp.ones(n, shapes.dtype) if weights is None else check_weights(weights, "weights", n)
    spread, size, mean_distance, d_matrix = (
        np.asarray(a) for a in jax.vmap(_analyse, in_axes=(0, None))(shapes,
                                                                      w.astype(shapes.dtype)))

    all_sets, bases = [], []
    for k in range(t):
        base = tuple(int(i) for i in np.flatnonzero(spread[k] < opts["static_threshold"]
                                                     * size[k]))
        bases.append(base)
        all_sets.append(grow_rigid_sets(d_matrix[k], opts["rigid_threshold"], base))
    if prune_factor is not None and any(all_sets):
        masks = _masks(all_sets, n)
        # the tolerance of the growing, √threshold of the mean distance, now on positions;
        # the base set was admitted by its stillness, not by eq 3.3, and the thesis means it
        # to be looser than the other sets ("a larger threshold is generally required for
        # the main body"), so it is left as it is
        base_masks = np.zeros((t, n), bool)
        for k, base in enumerate(bases):
            base_masks[k, list(base)] = True
        is_base = (np.all(masks | ~base_masks[:, None], axis=-1)
                   & base_masks.any(axis=-1)[:, None])                        # (T, G)
        grown = prune_factor * np.sqrt(opts["rigid_threshold"]) * mean_distance
        bound = np.where(is_base, np.inf, grown[:, None])
        masks = prune_sets(shapes, masks, jnp.asarray(bound, shapes.dtype))
        all_sets = [_sets_of(masks[k], len(all_sets[k])) for k in range(t)]
    pairs = _pairs(shapes, jnp.asarray(_masks(all_sets, n)), RCOND[dim])
    stats = [np.asarray(s) for s in (pairs.pivot, pairs.variability, pairs.angle_sd_deg,
                                     pairs.size_ratio_dev)]
    return [_structure(shapes[k], all_sets[k], bases[k], [s[k] for s in stats], opts)
            for k in range(t)]


def annotator(
    shapes: ArrayIn,
    *,
    rigid_threshold: float = 2.5e-3,
    static_threshold: float = 0.015,
    max_variability: float = 5.0,
    min_angle_sd_deg: float = 5.0,
    max_size_ratio_dev: float = 0.1,
    merge_distance: float = 5.0,
    prune_factor: float | None = 1.0,
    weights: ArrayIn | None = None,
) -> AnnotatorResult:
    """Find rigid parts and the pivots between them, and build a hybrid mapping about new
    pivot landmarks (Heap 1998, §3.3.2).

    1. **Rigid sets** (§3.3.2.1). Align the training set (generalised Procrustes with
       `weights`); landmarks whose RMS distance from their mean position is below
       `static_threshold` times the model size (`model_size`; the thesis's 1.5%) form the
       base set. On the normalised distance-variance matrix `D` (eqs 3.1-3.2,
       `distance_variance_matrix`) sets grow from the other landmarks by eq 3.3 with
       `rigid_threshold`, then again with the base set reintroduced (as a set of its own, and
       as landmarks other sets may take); sets of two landmarks or fewer are dropped and
       duplicates removed (`grow_rigid_sets`). Then, our addition, each set is pruned of
       members that keep their distances but not their place (`_prune`: e.g. a body
       landmark in line with an arm), one at a time while a member's deleted residual
       exceeds `prune_factor` times the growing's tolerance, `√rigid_threshold · S̄` px
       (`S̄` the mean inter-landmark distance); the base set, admitted by its stillness and
       meant to be looser than the others, is left whole; `prune_factor=None` skips this.
    2. **Pivots** (§3.3.2.2). Each set gets a local frame per example, the inverse of the
       least-squares similarity aligning it onto its mean (eq 3.4); for every pair of sets
       the local points `(u_a, u_b)` minimising eq 3.5 are found at once, a batched linear
       least-squares solve (eq 3.7; see `_pair_pivots` for how it relates to the printed
       formula and how a 3D hinge's line of solutions is resolved); the pivot of each example
       is their mean in global coordinates (eq 3.8) and the variability their mean separation
       (eq 3.9). A pair pivots when `V < max_variability` px, the s.d. of the angle between
       the frames is at least `min_angle_sd_deg`, and the size ratio's s.d./mean is below
       `max_size_ratio_dev` (the thesis's 5 px, 5°, 0.1).
    3. **Structure** (§3.3.2.3). A single tree: the largest set is the root, and a
       breadth-first search attaches each set pivoting with a set already in the tree (so
       chains are as short as possible). Each parented set gets a pivot landmark, the pivot
       with its parent, appended to every example unless an existing landmark (or an earlier
       pivot) is within `merge_distance` px of it in every example, which is then used
       instead. A pivot landmark belongs to its parent set. Every landmark takes the first
       set in breadth-first order that holds it; those of parented sets are polar (3D:
       cylindrical) about their set's pivot, the angle measured from the parent-set landmark
       farthest (on average) from the pivot (3D: and, as secondary reference, the one
       spanning the largest mean triangle with the two). All other landmarks (root, sets off
       the tree, no set) are Cartesian. So a pivot of a set whose parent is itself parented
       is polar about the parent's pivot, as the thumb's pivot 6 hangs off pivot 5 in
       Fig 3.9.

    The default `rigid_threshold`, `2.5e-3`, lets a distance within a set vary with an s.d.
    of 5% of the mean inter-landmark distance (`√2.5e-3 = 0.05`). It is chosen on real
    annotations, the IMM hands: within each finger distances vary by 2.5-3% (median; at most
    4-6%), between a finger and the palm by 6-14% (median), so 5% keeps fingers whole and
    apart from the palm. (The palm's own distances vary by 6%, up to 13%, as the crotches
    move with the fingers: it needs the looser base-set route, as the thesis says of "the
    main body".) For synthetic data of known noise use `rigid_threshold_for_noise`.

    **Arguments:**
    - `shapes`: `(E, N, d)` training shapes, `d` in {2, 3}, `E >= 3`, in pixels.
    - `rigid_threshold`: the set-inclusion threshold on `D` (eq 3.3), dimensionless.
    - `static_threshold`: base-set threshold as a fraction of the model size.
    - `max_variability`: the largest pivot variability `V` accepted, px.
    - `min_angle_sd_deg`: the least spread of the relative angle of two sets, degrees.
    - `max_size_ratio_dev`: the largest s.d./mean of two sets' size ratio.
    - `merge_distance`: px; a pivot this close to a landmark in every example merges into it.
    - `prune_factor`: the pruning tolerance in units of the growing's, or `None` for the
      thesis's algorithm without pruning.
    - `weights`: optional `(N,)` landmark weights for the alignment, e.g.
      `geometry.landmark_weights` (the thesis's weighted least squares); default uniform.

    **Returns:** an `AnnotatorResult`.
    """
    shapes = check_points(shapes, "shapes", rank=3)
    return annotator_batch(
        shapes[None], rigid_threshold=rigid_threshold, static_threshold=static_threshold,
        max_variability=max_variability, min_angle_sd_deg=min_angle_sd_deg,
        max_size_ratio_dev=max_size_ratio_dev, merge_distance=merge_distance,
        prune_factor=prune_factor, weights=weights,
    )[0]
