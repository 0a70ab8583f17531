"""Pruning rigid sets of landmarks that do not move with them: our addition to the
'annotator' (Heap 1998, §3.3.2.1).

Set growing (eq 3.3) looks only at distances, and some landmarks keep their distances to a
moving part without moving with it: one on the far side of a pivot, in line with an arm,
changes its distances to the arm only to second order in the angle, and in 3D one near a
hinge's axis not at all to first order. Such an intruder ruins the least-squares frame of the
set it joins (eq 3.4), and with it every pivot found from that set; the thesis warns that
"one set which should ideally be two can give poor results at the pivot-finding stage". So
after growing we drop, one at a time, the member of each set that least follows the set's
similarity motion, while it strays by more than the tolerance the growing allowed.

The test is each member's *deleted* residual: its RMS distance from its place in the set's
mean shape once each example is aligned onto the mean by the other members alone. A plain
residual would not do: a far-off intruder has so much leverage that the frame follows it and
the true members take the residual.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ...geometry import procrustes
from ._pair_pivots import GPA_MAX_ITER, GPA_TOL


def deleted_residuals(x, w, mean):
    """`(N,)` each landmark's RMS deleted residual: its distance from `mean[i]` once each
    example is aligned onto `mean` by the least-squares similarity of the *other* weighted
    landmarks, for every `i` at once. The weighted sums of `estimate_similarity` are
    down-dated by landmark `i`'s term, so no fit is repeated."""
    d = x.shape[-1]
    big_w = jnp.sum(w)
    w_rest = jnp.maximum(big_w - w, 1e-12)                                  # (N,)
    sum_x = jnp.einsum("n,end->ed", w, x)
    sum_t = w @ mean
    sum_xx = jnp.einsum("n,end->e", w, x * x)
    cross = jnp.einsum("n,nj,enk->ejk", w, mean, x)                         # Σ w t xᵀ
    mu_s = (sum_x[:, None] - w[None, :, None] * x) / w_rest[None, :, None]  # (E, N, d)
    mu_t = (sum_t[None] - w[:, None] * mean) / w_rest[:, None]              # (N, d)
    cov = (cross[:, None] - w[None, :, None, None] * mean[None, :, :, None] * x[:, :, None, :]
           - w_rest[None, :, None, None] * mu_t[None, :, :, None] * mu_s[:, :, None, :])
    var_s = sum_xx[:, None] - w[None] * jnp.sum(x * x, -1) - w_rest[None] * jnp.sum(mu_s**2, -1)
    var_s = jnp.maximum(var_s, 1e-12)
    if d == 2:
        a = (cov[..., 0, 0] + cov[..., 1, 1]) / var_s
        b = (cov[..., 1, 0] - cov[..., 0, 1]) / var_s
        lin = jnp.stack([jnp.stack([a, -b], -1), jnp.stack([b, a], -1)], -2)
    else:
        u, sing, vt = jnp.linalg.svd(cov)
        sign = jnp.sign(jnp.linalg.det(u) * jnp.linalg.det(vt))
        fix = jnp.concatenate([jnp.ones(sign.shape + (2,)),
                               jnp.where(sign == 0, 1.0, sign)[..., None]], axis=-1)
        scale = jnp.sum(sing * fix, -1) / var_s
        lin = scale[..., None, None] * ((u * fix[..., None, :]) @ vt)
    pred = jnp.einsum("enij,enj->eni", lin, x - mu_s) + mu_t[None]
    return jnp.sqrt(jnp.mean(jnp.sum((pred - mean[None]) ** 2, axis=-1), axis=0))


@jax.jit
def _prune_step(shapes, masks, bound):
    """One pruning step for every set of every trial: the member whose *deleted* residual
    (`deleted_residuals`) is largest is dropped if it exceeds `bound` px and the set has
    more than three members; `bound` is `(T, G)`, one per set."""

    def one_trial(x, m, b):
        def one_set(w):
            mean = procrustes(x, w, tangent=False, tol=GPA_TOL, max_iter=GPA_MAX_ITER).mean
            return deleted_residuals(x, w, mean)

        residual = jax.vmap(one_set)(m.astype(x.dtype))              # (G, N)
        residual = jnp.where(m, residual, -1.0)
        worst = jnp.argmax(residual, axis=1)
        drop = (jnp.max(residual, axis=1) > b) & (jnp.sum(m, axis=1) > 3)
        return m & ~(drop[:, None] & (jnp.arange(m.shape[1]) == worst[:, None]))

    return jax.vmap(one_trial)(shapes, masks, bound)


def prune_sets(shapes, masks, bound):
    """Prune every set of every trial until no member strays (see the module docstring).

    **Arguments:**
    - `shapes`: `(T, E, N, d)` the trials' training shapes.
    - `masks`: `(T, G, N)` bool, the sets.
    - `bound`: `(T, G)` the largest deleted residual kept in each set, px.

    **Returns:** the pruned masks, `(T, G, N)` NumPy bool.
    """
    masks = jnp.asarray(masks)
    for _ in range(masks.shape[-1]):
        pruned = _prune_step(shapes, masks, bound)
        if bool(jnp.all(pruned == masks)):
            break
        masks = pruned
    return np.asarray(masks)
