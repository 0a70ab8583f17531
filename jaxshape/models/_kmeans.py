"""k-means cluster analysis, as the HPDM builds its patches in global PCA space (Heap 1998,
§4.3.1, step 4), with k-means++ seeding and hard / soft assignment to the exemplars.

Lloyd's algorithm runs in one `lax.while_loop` under `jit`; the `n_init` restarts run side by
side under `vmap` and the lowest-inertia one is kept. Distances are one matrix product per
iteration, so the cost is `O(E k D)` per iteration whatever the sizes.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float, Int

from .._validation import (
    ArrayIn,
    as_float_array,
    check_finite,
    check_key,
    check_positive_float,
    check_positive_int,
    is_tracer,
)

_HIGHEST = lax.Precision.HIGHEST


class KMeansResult(eqx.Module):
    """The outcome of `kmeans`.

    - `centres`: `(k, D)` the cluster centres (the thesis's exemplars `e_1 ... e_k`).
    - `labels`: `(E,)` int32, the index of each point's nearest centre.
    - `inertia`: scalar, `Σ_e |x_e - c_{label(e)}|²`.
    - `n_iter`: scalar int32, the Lloyd iterations the kept restart ran.
    """

    centres: Float[Array, "k D"]
    labels: Int[Array, " E"]
    inertia: Float[Array, ""]
    n_iter: Int[Array, ""]


# --------------------------------------------------------------------------- validation


def check_data(data, name: str = "data"):
    """A finite `(E, D)` float array with `E, D >= 1`."""
    x = as_float_array(data, name)
    if x.ndim != 2:
        raise ValueError(f"{name}: expected an array of shape (E, D), got shape {tuple(x.shape)}")
    if x.shape[0] < 1 or x.shape[1] < 1:
        raise ValueError(
            f"{name}: expected at least one point and one dimension, got shape {tuple(x.shape)}"
        )
    check_finite(x, name)
    return x


def check_k(k, e: int, name: str = "k") -> int:
    k = check_positive_int(k, name)
    if k > e:
        raise ValueError(f"{name}: expected an integer in [1, E] = [1, {e}], got {k}")
    return k


def _check_centres(centres, d: int, name: str = "centres"):
    c = as_float_array(centres, name)
    if c.ndim != 2 or c.shape[1] != d or c.shape[0] < 1:
        raise ValueError(f"{name}: expected an array of shape (k, {d}), got {tuple(c.shape)}")
    check_finite(c, name)
    return c


def _default_trials(k: int) -> int:
    # scikit-learn's choice for greedy k-means++ (Arthur & Vassilvitskii 2007, §5).
    return 2 + int(math.log(k))


# --------------------------------------------------------------------------- kernels


def _sq_dists(x, c):
    """`(E, k)` squared distances, one matrix product. Both sides are shifted by the centres'
    mean first, which keeps the `|x|² - 2 x·c + |c|²` expansion accurate in float32."""
    origin = jnp.mean(c, axis=0)
    x = x - origin
    c = c - origin
    x2 = jnp.sum(x * x, axis=1)
    c2 = jnp.sum(c * c, axis=1)
    xc = jnp.matmul(x, c.T, precision=_HIGHEST)
    return jnp.maximum(x2[:, None] - 2.0 * xc + c2[None, :], 0.0)


def _nearest(x, c):
    return jnp.argmin(_sq_dists(x, c), axis=1).astype(jnp.int32)


def _plusplus(key, x, k: int, n_trials: int):
    """Greedy D² seeding: each new centre is the best (lowest resulting potential) of
    `n_trials` points drawn with probability proportional to their squared distance to the
    nearest centre chosen so far. `n_trials = 1` is Arthur & Vassilvitskii's original.

    All uniforms are drawn up front and turned into indices by inverting the cumulative sum
    (as scikit-learn does), which keeps the random-bit generator out of the loop body."""
    e = x.shape[0]
    u = jax.random.uniform(key, (k, n_trials), x.dtype)
    first = jnp.minimum((u[0, 0] * e).astype(jnp.int32), e - 1)
    centres = jnp.zeros((k,) + x.shape[1:], x.dtype).at[0].set(x[first])
    min_d2 = jnp.sum((x - x[first]) ** 2, axis=1)

    def body(i, state):
        centres, min_d2 = state
        cum = jnp.cumsum(min_d2)
        total = cum[-1]
        # 1 - u lies in (0, 1], so a point with D(x) = 0 (a chosen centre) is never drawn...
        drawn = jnp.sum(cum[None, :] < (1.0 - u[i])[:, None] * total, axis=1, dtype=jnp.int32)
        # ...unless every point is a chosen centre (duplicates): then draw uniformly.
        uniform = (u[i] * e).astype(jnp.int32)
        cand = jnp.clip(jnp.where(total > 0, drawn, uniform), 0, e - 1)
        cand_d2 = jnp.sum((x[None, :, :] - x[cand][:, None, :]) ** 2, axis=-1)  # (T, E)
        new_d2 = jnp.minimum(min_d2[None, :], cand_d2)
        best = jnp.argmin(jnp.sum(new_d2, axis=1))
        return centres.at[i].set(x[cand[best]]), new_d2[best]

    centres, _ = lax.fori_loop(1, k, body, (centres, min_d2))
    return centres


def _lloyd(x, centres, max_iter, tol_abs):
    """Lloyd iterations from `centres` until the labels stop changing, the total squared
    centre shift is at most `tol_abs`, or `max_iter` is reached. (The label test matters: with
    `tol_abs = 0` rounding can keep a fixed point's centres wobbling in the last bit.) An empty
    cluster is re-seeded with the point farthest from its own centre (the j-th empty cluster
    gets the j-th farthest point), so no mean divides by zero and the result is deterministic."""
    e = x.shape[0]
    k = centres.shape[0]
    ones = jnp.ones((e,), x.dtype)

    def update(c):
        d2 = _sq_dists(x, c)
        labels = jnp.argmin(d2, axis=1).astype(jnp.int32)
        own = jnp.take_along_axis(d2, labels[:, None], axis=1)[:, 0]
        sums = jax.ops.segment_sum(x, labels, num_segments=k)
        counts = jax.ops.segment_sum(ones, labels, num_segments=k)
        means = sums / jnp.maximum(counts, 1.0)[:, None]
        empty = counts == 0
        farthest = lax.top_k(own, k)[1]
        rank = jnp.clip(jnp.cumsum(empty.astype(jnp.int32)) - 1, 0, k - 1)
        return jnp.where(empty[:, None], x[farthest[rank]], means), labels

    def cond(state):
        _, _, changed, shift, it = state
        return (it < max_iter) & (shift > tol_abs) & changed

    def body(state):
        c, old_labels, _, _, it = state
        new, labels = update(c)
        changed = jnp.any(labels != old_labels)
        return new, labels, changed, jnp.sum((new - c) ** 2), it + 1

    init = (
        centres,
        jnp.full((e,), -1, jnp.int32),
        jnp.asarray(True),
        jnp.asarray(jnp.inf, x.dtype),
        jnp.asarray(0, jnp.int32),
    )
    centres, _, _, _, n_iter = lax.while_loop(cond, body, init)
    labels = _nearest(x, centres)
    inertia = jnp.sum((x - centres[labels]) ** 2)
    return centres, labels, inertia, n_iter


@functools.partial(jax.jit, static_argnames=("k", "n_init", "n_trials"))
def _kmeans(key, data, k: int, n_init: int, n_trials: int, max_iter, tol):
    mean = jnp.mean(data, axis=0)
    x = data - mean
    tol_abs = tol * jnp.mean(jnp.var(x, axis=0))

    def one(key):
        return _lloyd(x, _plusplus(key, x, k, n_trials), max_iter, tol_abs)

    centres, labels, inertia, n_iter = jax.vmap(one)(jax.random.split(key, n_init))
    best = jnp.argmin(inertia)
    return KMeansResult(centres[best] + mean, labels[best], inertia[best], n_iter[best])


_plusplus_jit = jax.jit(_plusplus, static_argnames=("k", "n_trials"))


# --------------------------------------------------------------------------- public


def kmeans_plusplus(
    key, data: ArrayIn, k: int, *, n_local_trials: int | None = None
) -> Float[Array, "k D"]:
    """k-means++ seeding (Arthur & Vassilvitskii, *k-means++: the advantages of careful
    seeding*, SODA 2007): the first centre uniformly at random, each next one drawn with
    probability $\\propto D(x)^2$, the squared distance to the nearest centre so far.

    **Arguments:**
    - `key`: a `jax.random` key.
    - `data`: `(E, D)` points.
    - `k`: number of centres, in `[1, E]`.
    - `n_local_trials`: candidates drawn per step, keeping the one that lowers the potential
      most (greedy k-means++); `None` is `2 + ⌊ln k⌋` as in scikit-learn, `1` the original.

    **Returns:** `(k, D)` centres, each a row of `data`.
    """
    key = check_key(key)
    x = check_data(data)
    k = check_k(k, x.shape[0])
    trials = _default_trials(k) if n_local_trials is None else check_positive_int(
        n_local_trials, "n_local_trials"
    )
    return _plusplus_jit(key, x, k, trials)


def kmeans(
    key,
    data: ArrayIn,
    k: int,
    *,
    n_init: int = 4,
    max_iter: int = 100,
    tol: float = 1e-6,
) -> KMeansResult:
    """k-means cluster analysis by Lloyd's algorithm from k-means++ seeds (Heap 1998, §4.3.1
    step 4: the exemplars of the HPDM's patches).

    Minimises the inertia $\\sum_e \\min_i |x_e - c_i|^2$. Each of `n_init` restarts (run
    together under `vmap`, each from its own split of `key`) iterates until the summed squared
    movement of the centres is at most `tol` times the mean per-dimension variance of `data`
    (scikit-learn's criterion) or `max_iter` iterations have run; the lowest-inertia restart
    is returned. A cluster that empties is re-seeded with the point farthest from its centre.

    **Arguments:**
    - `key`: a `jax.random` key; the same key gives the same result.
    - `data`: `(E, D)` points, finite.
    - `k`: number of clusters, in `[1, E]`.
    - `n_init`: independent restarts.
    - `max_iter`: Lloyd iterations per restart at most.
    - `tol`: relative convergence tolerance (`>= 0`).

    **Returns:** a `KMeansResult` (`centres`, `labels`, `inertia`, `n_iter`).
    """
    key = check_key(key)
    x = check_data(data)
    k = check_k(k, x.shape[0])
    n_init = check_positive_int(n_init, "n_init")
    max_iter = check_positive_int(max_iter, "max_iter")
    tol = check_positive_float(tol, "tol", allow_zero=True)
    return _kmeans(
        key, x, k, n_init, _default_trials(k), jnp.asarray(max_iter, jnp.int32),
        jnp.asarray(tol, x.dtype),
    )


def assign(data: ArrayIn, centres: ArrayIn) -> Int[Array, " E"]:
    """The index of the nearest centre (Euclidean) for each point; ties go to the lower index.

    **Arguments:**
    - `data`: `(E, D)` points.
    - `centres`: `(k, D)` centres.

    **Returns:** `(E,)` int32 labels.
    """
    x = check_data(data)
    c = _check_centres(centres, x.shape[1])
    return _nearest(x, c.astype(x.dtype))


def soft_assign(
    data: ArrayIn, centres: ArrayIn, scale: ArrayIn, *, log: bool = False
) -> Float[Array, "E k"]:
    """Soft membership of each point in each cluster: the posterior of isotropic Gaussians
    $\\mathcal{N}(c_i, \\sigma_i^2 I)$ with equal priors,

    $$w_{ei} = \\frac{\\sigma_i^{-D} \\exp(-|x_e - c_i|^2 / 2\\sigma_i^2)}
    {\\sum_j \\sigma_j^{-D} \\exp(-|x_e - c_j|^2 / 2\\sigma_j^2)},$$

    computed in log space (log-softmax), so points far from every centre still get finite,
    row-normalised weights. With one scalar `scale` the $\\sigma^{-D}$ factors cancel.

    **Arguments:**
    - `data`: `(E, D)` points.
    - `centres`: `(k, D)` centres.
    - `scale`: `σ > 0`, a scalar or one per centre `(k,)`.
    - `log`: return log-weights instead of weights.

    **Returns:** `(E, k)` weights, each row summing to one (or their logs).
    """
    x = check_data(data)
    c = _check_centres(centres, x.shape[1]).astype(x.dtype)
    s = as_float_array(scale, "scale").astype(x.dtype)
    if s.ndim > 1 or (s.ndim == 1 and s.shape[0] != c.shape[0]):
        raise ValueError(
            f"scale: expected a scalar or shape ({c.shape[0]},), got shape {tuple(s.shape)}"
        )
    check_finite(s, "scale")
    if not is_tracer(s) and not bool(jnp.all(s > 0)):
        raise ValueError(f"scale: expected positive values, got minimum {float(jnp.min(s))}")
    return _soft_assign(x, c, s, log)


@functools.partial(jax.jit, static_argnames=("log",))
def _soft_assign(x, c, s, log: bool):
    logits = -0.5 * _sq_dists(x, c) / s**2
    if s.ndim == 1:
        logits = logits - x.shape[1] * jnp.log(s)[None, :]
    logw = jax.nn.log_softmax(logits, axis=1)
    return logw if log else jnp.exp(logw)
