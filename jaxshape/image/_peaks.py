"""The strongest intensity change along 1D profiles, to sub-sample accuracy: the one rule
behind the 2D ASM evidence (`strongest_edges`) and the 3D one (`profile_edges`).

Profiles are laid out `(K, N)`: sample `k` of profile `n` at `[k, n]`, so every reduction
runs down the columns, vectorised across the profiles. The peak is found with two plain
reductions (the largest change, then the first index holding it) and its neighbours are read
by masked sums, not with `argmax` and index lookups, which XLA CPU emits as scalar code along
the short profile axis (`benchmarks/perf_fitness.py` times this step, "strongest edge", inside
a compiled loop). A producer writing `(N, K)` and transposing loses the layout: XLA folds the
transpose away and the reductions run along the short axis again. Both rules give the same
index, ties to the first.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float


class ProfileEdges(eqx.Module):
    """The strongest edge along each of `N` intensity profiles.

    - `distance`: `(N,)` signed distance from the profile's centre to the edge, along the
      profile (in the unit of `spacing`); zero where no edge was found.
    - `strength`: `(N,)` the edge's intensity change (>= 0 where found); zero where not.
    - `found`: `(N,)` whether the peak change exceeds `min_strength`.
    """

    distance: Float[Array, " N"]
    strength: Float[Array, " N"]
    found: Bool[Array, " N"]


def check_polarity(polarity) -> int:
    """`polarity` as a Python int in {-1, 0, +1}, or a `ValueError` naming it."""
    if isinstance(polarity, bool) or polarity not in (-1, 0, 1):
        raise ValueError(f"polarity: expected -1, 0 or +1, got {polarity!r}")
    return int(polarity)


def _max_and_add(a, b):
    return jnp.maximum(a[0], b[0]), a[1] + b[1]


def _add_pair(a, b):
    return a[0] + b[0], a[1] + b[1]


def peak_changes(profiles, spacing, min_strength, polarity: int) -> ProfileEdges:
    """Pure core of `profile_edges` for `(K, N)` profiles, `K` samples down each of `N`
    columns (`polarity` a Python int).

    Changes `c_j = p_{j+1} - p_j` sit half-way between samples; the edge is the first
    largest `|c_j|` (or `±c_j` for a polarity), refined by the vertex of the parabola
    through it and its two neighbours where it is interior and a strict maximum. A profile
    holding a NaN change finds none."""
    change = profiles[1:] - profiles[:-1]  # (K-1, N)
    strength = jnp.abs(change) if polarity == 0 else polarity * change
    n_changes = strength.shape[0]
    k = jnp.arange(n_changes)[:, None]
    zero = jnp.zeros((), strength.dtype)
    # Reductions over the same axis at the same step are computed together, each pair by one
    # variadic `reduce` (one kernel on XLA CPU, not two): the peak with the total (whose NaN
    # marks a profile holding one), then the peak's two neighbours.
    peak, total = lax.reduce((strength, strength), (jnp.array(-jnp.inf, strength.dtype), zero),
                             _max_and_add, (0,))
    # The first index of the peak (n_changes where none matches).
    j = jnp.min(jnp.where(strength == peak, k, n_changes), axis=0)
    left, right = lax.reduce((jnp.where(k == j - 1, strength, 0.0),
                              jnp.where(k == j + 1, strength, 0.0)), (zero, zero), _add_pair, (0,))
    curvature = left - 2.0 * peak + right
    interior = (j > 0) & (j < n_changes - 1) & (curvature < 0)
    delta = jnp.where(interior, 0.5 * (left - right) / jnp.where(interior, curvature, -1.0), 0.0)
    position = j.astype(profiles.dtype) + 0.5 + jnp.clip(delta, -0.5, 0.5)
    # A profile with a NaN change finds no edge (as `argmax`, which takes NaN for the peak;
    # whether `max` skips or propagates NaN differs between backends).
    found = (peak > min_strength) & ~jnp.isnan(total)
    distance = (position - n_changes / 2) * spacing
    return ProfileEdges(jnp.where(found, distance, 0.0), jnp.where(found, peak, 0.0), found)
