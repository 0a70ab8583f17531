"""Rigid sets of landmarks, grown from the normalised distance-variance matrix
(Heap 1998, §3.3.2.1, eqs 3.1-3.3)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..._validation import ArrayIn, as_float_array, check_finite, check_points, check_positive_float


def _distances(shapes):
    """`(E, N, N)` inter-landmark distances and `(E,)` each example's size `S_e`, the mean
    distance between distinct landmarks (eq 3.2, see `distance_variance_matrix`)."""
    n = shapes.shape[1]
    diff = shapes[:, :, None, :] - shapes[:, None, :, :]
    off = ~jnp.eye(n, dtype=bool)
    # a double `where` keeps the diagonal's zero distance (and its gradient) finite
    sq = jnp.where(off, jnp.sum(diff * diff, axis=-1), 1.0)
    dist = jnp.where(off, jnp.sqrt(sq), 0.0)
    return dist, jnp.sum(dist, axis=(1, 2)) / (n * (n - 1))


def distance_variance(dist, size):
    """Eq 3.1 from the distances and sizes of `_distances`."""
    return jnp.var(dist / size[:, None, None], axis=0)


@jax.jit
def _distance_variance(shapes):
    return distance_variance(*_distances(shapes))


def distance_variance_matrix(shapes: ArrayIn) -> Float[Array, "N N"]:
    """The normalised distance-variance matrix `D` (Heap 1998, eqs 3.1-3.2).

    `D_ij = Var_e(d_ij,e / S_e)`: the variance over the training set of the distance between
    landmarks `i` and `j`, each example's distances divided by its size `S_e`. A small `D_ij`
    means `i` and `j` move together. The thesis prints `S_e = (1/E) Σ_i Σ_j d_ij,e`, whose
    `1/E` would make `D` scale with the number of examples; we take `S_e` to be the mean
    inter-landmark distance of example `e`, `Σ_{i≠j} d_ij,e / (N (N - 1))`, so `D` is
    dimensionless and its `√D_ij` is the s.d. of a distance as a fraction of the mean one.
    `Var` divides by `E`. Invariant to a similarity transform of each example, so no
    alignment is needed. Jit- and vmap-able.

    **Arguments:**
    - `shapes`: `(E, N, d)` training shapes, `N >= 2`.

    **Returns:** `(N, N)` symmetric, zero on the diagonal.
    """
    shapes = check_points(shapes, "shapes", rank=3)
    if shapes.shape[1] < 2:
        raise ValueError(f"shapes: expected at least 2 landmarks, got shape {shapes.shape}")
    return _distance_variance(shapes)


def _grow(d, members, allowed, threshold):
    """Grow every set (a row of `members`) one landmark per iteration by eq 3.3 until none
    grows. Sets grow independently, so all are grown at once: `inner` is the largest `D`
    within each set and `reach[s, k]` the largest `D` from set `s` to landmark `k`, both
    kept up to date as landmarks join, so `S_k = max(inner, reach)`.

    Once a set's own spread `inner` exceeds some candidates' `reach`, those candidates tie on
    `S_k`; eq 3.3 does not say which to take. We take the one with the smallest mean `D` to
    the set's members (the candidate that moves most like the set as a whole); without it a
    fixed order (the lowest index) would decide, and a set would take whichever part's
    landmarks happen to be numbered first.
    """
    members = members.copy()
    pair = members[:, :, None] & members[:, None, :]
    inner = np.where(pair, d[None], 0.0).max(axis=(1, 2))
    reach = np.where(members[:, :, None], d[None], 0.0).max(axis=1)
    total = members.astype(np.float64) @ d                  # Σ_{i ∈ G} D_ik
    count = members.sum(axis=1).astype(np.float64)
    while True:
        score = np.maximum(inner[:, None], reach)
        score[members | ~allowed[None]] = np.inf
        least = score.min(axis=1)
        tied = score <= least[:, None]
        mean = np.where(tied, total / count[:, None], np.inf)
        k = np.argmin(mean, axis=1)
        grow = np.flatnonzero(least < threshold)
        if grow.size == 0:
            return members
        members[grow, k[grow]] = True
        inner[grow] = least[grow]
        reach[grow] = np.maximum(reach[grow], d[k[grow]])
        total[grow] += d[k[grow]]
        count[grow] += 1.0


def _unique_sets(members):
    """Distinct non-empty rows, the largest first, ties by their lowest landmark."""
    if members.shape[0] == 0:
        return members
    rows = np.unique(members, axis=0)
    rows = rows[rows.any(axis=1)]
    first = np.argmax(rows, axis=1)
    order = np.lexsort((first, -rows.sum(axis=1)))
    return rows[order]


def grow_rigid_sets(
    distance_variance: ArrayIn,
    threshold: float,
    base_set=(),
    min_size: int = 3,
) -> tuple[tuple[int, ...], ...]:
    """Rigid sets of landmarks by set growing (Heap 1998, §3.3.2.1, eq 3.3, three stages).

    Each landmark not in `base_set` starts as a singleton set; a set `G` grows by the
    landmark `k ∉ G` minimising `S_k = max(D_ij | i, j ∈ G ∪ {k})` (eq 3.3) while `S_k` is
    below `threshold`, all sets in step, duplicates merged, until no set grows (stage 2: on
    the landmarks outside the base set only). Then the base set joins as a set of its own and
    every set may grow again over all landmarks (stage 3: "allows overlap between the base
    set and other sets"). Sets of fewer than `min_size` landmarks are discarded (the thesis:
    "two landmarks or less").

    **Arguments:**
    - `distance_variance`: `(N, N)` the matrix `D` of `distance_variance_matrix`.
    - `threshold`: the set-inclusion threshold on `D` (dimensionless).
    - `base_set`: the static landmarks (stage 1 of the thesis's process); empty for plain
      set growing over all landmarks.
    - `min_size`: the smallest set kept.

    **Returns:** the sets as sorted tuples of landmark indices, the largest first.
    """
    d = as_float_array(distance_variance, "distance_variance")
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise ValueError(f"distance_variance: expected a square (N, N) matrix, got shape "
                         f"{tuple(d.shape)}")
    check_finite(d, "distance_variance")
    threshold = check_positive_float(threshold, "threshold")
    d = np.asarray(d, np.float64)
    n = d.shape[0]
    base = np.zeros(n, bool)
    for i in base_set:
        if not 0 <= int(i) < n:
            raise ValueError(f"base_set: landmark {i!r} is out of range [0, {n})")
        base[int(i)] = True
    seeds = np.eye(n, dtype=bool)[~base]
    members = _unique_sets(_grow(d, seeds, ~base, threshold))
    if base.any():
        members = np.concatenate([base[None], members], axis=0)
        members = _unique_sets(_grow(d, members, np.ones(n, bool), threshold))
    members = members[members.sum(axis=1) >= min_size]
    return tuple(tuple(int(i) for i in np.flatnonzero(row)) for row in members)


def rigid_threshold_for_noise(shapes: ArrayIn, sigma_n: float, *, factor: float = 1.5) -> float:
    """A set-inclusion threshold for `grow_rigid_sets` / `annotator` from a known landmark
    noise level, for training sets whose examples share one scale (synthetic data).

    Two landmarks of a rigid part, each displaced by isotropic Gaussian noise of s.d.
    `σ_n` px per coordinate, keep a distance `d` whose variance is `2 σ_n²` (the difference
    of the two displacements along the line joining them). Dividing by the example size
    `S_e` (eq 3.2) adds `(d / S̄)² Var(S_e) / S̄²`, because moving parts change `S_e` even
    when nothing changes scale. So a rigid pair up to twice the mean distance `S̄` long has
    `D_ij ≲ 2 σ_n² / S̄² + 4 Var(S_e) / S̄²`. The threshold is `factor` times the first
    term plus the second. The default `factor = 1.5` is "deliberately quite stringent"
    (§3.3.2.1): a set's largest `D` over its many pairs runs to about twice the typical one,
    so sets come out somewhat smaller than the parts, which the pivot stage tolerates,
    whereas looser thresholds let sets reach across a pivot (chosen on the pivoting arm of
    Fig 3.10 over σ_a 8-32 degrees and σ_n 0.5-3 px: 1 gives more wrong pivots, 2 more
    merged sets). Where the examples differ in scale (zoom), `Var(S_e)` measures
    that and not articulation; give `annotator` a threshold directly instead.

    **Arguments:**
    - `shapes`: `(E, N, d)` the training shapes, px.
    - `sigma_n`: the landmark noise s.d. per coordinate, px (`>= 0`).
    - `factor`: multiple of the rigid-pair noise term.

    **Returns:** the threshold, a Python float (positive whenever the shapes vary at all).
    """
    shapes = check_points(shapes, "shapes", rank=3)
    sigma_n = check_positive_float(sigma_n, "sigma_n", allow_zero=True)
    factor = check_positive_float(factor, "factor")
    x = np.asarray(shapes, np.float64)
    n = x.shape[1]
    if n < 2:
        raise ValueError(f"shapes: expected at least 2 landmarks, got shape {x.shape}")
    dist = np.linalg.norm(x[:, :, None] - x[:, None], axis=-1)
    size = dist.sum(axis=(1, 2)) / (n * (n - 1))
    mean_distance = size.mean()
    threshold = factor * 2.0 * sigma_n**2 / mean_distance**2 + 4.0 * size.var() / mean_distance**2
    return float(max(threshold, 1e-12))
