"""Nearest-neighbour distances between two point sets, chunked so memory stays bounded."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int


def nearest_neighbours(
    queries: Float[Array, "L D"], references: Float[Array, "K D"], chunk_size: int = 1024
) -> tuple[Float[Array, " L"], Int[Array, " L"]]:
    """For each query row, the Euclidean distance to and index of its nearest reference row.

    All `L x K` distances are computed in one vectorised pass, `chunk_size` queries at a time
    (`lax.map` over chunks), so memory is `O(chunk_size x K)` whatever `L` is. Distances use
    `|q|² + |r|² - 2 q·r`, clamped at zero, then the winner's distance is recomputed directly
    so it is exact to rounding.
    """
    l, d = queries.shape
    chunk = max(1, min(int(chunk_size), l))
    n_chunks = -(-l // chunk)
    pad = n_chunks * chunk - l
    q = jnp.concatenate([queries, jnp.zeros((pad, d), queries.dtype)]).reshape(n_chunks, chunk, d)
    r2 = jnp.sum(references * references, axis=1)

    def one_chunk(qc):
        d2 = jnp.sum(qc * qc, axis=1)[:, None] + r2[None, :] - 2.0 * qc @ references.T
        idx = jnp.argmin(d2, axis=1)
        exact = jnp.linalg.norm(qc - references[idx], axis=1)
        return exact, idx

    dist, idx = jax.lax.map(one_chunk, q)
    return dist.reshape(-1)[:l], idx.reshape(-1)[:l]
