"""Principal component analysis shared by the models (PDM, PRPDM, later HPDM patches)."""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_finite


class PCA(NamedTuple):
    """A PCA of rows of `data`.

    - `mean`: `(D,)`.
    - `components`: `(K, D)` orthonormal principal directions, largest variance first, each
      signed so that its largest-magnitude entry is positive (deterministic up to ties).
    - `variances`: `(K,)` eigenvalues of the sample covariance (divisor `E - 1`), descending.
    """

    mean: Float[Array, " D"]
    components: Float[Array, "K D"]
    variances: Float[Array, " K"]


def pca(data: ArrayIn) -> PCA:
    """PCA by SVD of the centred data, in float64 NumPy (fitting is offline; the fitted
    arrays come back as float32 JAX arrays). Keeps `min(E - 1, D)` components."""
    try:
        x = np.asarray(data, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"data: expected a numeric (E, D) array, got {type(data).__name__}") \
            from None
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"data: expected an array of shape (E, D) with E >= 1, got {x.shape}")
    check_finite(x, "data")
    e, d = x.shape
    mean = x.mean(axis=0)
    _, sing, vt = np.linalg.svd(x - mean, full_matrices=False)
    k = max(min(e - 1, d), 0)
    vt = vt[:k]
    variances = sing[:k] ** 2 / max(e - 1, 1)
    flip = np.sign(vt[np.arange(k), np.argmax(np.abs(vt), axis=1)])
    vt = vt * np.where(flip == 0, 1.0, flip)[:, None]
    return PCA(
        jnp.asarray(mean, jnp.float32),
        jnp.asarray(vt, jnp.float32),
        jnp.asarray(variances, jnp.float32),
    )


def n_modes_for_variance(variances, fraction: float) -> int:
    """The smallest `t` whose leading `t` eigenvalues hold at least `fraction` of the total."""
    v = np.asarray(variances, dtype=np.float64)
    total = v.sum()
    if fraction >= 1.0:
        return len(v)
    if total <= 0:
        return 1
    cum = np.cumsum(v) / total
    return int(min(np.searchsorted(cum, fraction - 1e-12) + 1, len(v)))
