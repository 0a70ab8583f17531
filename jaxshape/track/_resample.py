r"""Resampling for CONDENSATION's factored sampling (Heap 1998, §2.2.4 step 2(b)i), in log space.

Each resampler draws `n` indices into a population with probability proportional to
`exp(log_weights)`, the thesis's "probability of selecting shape j being equal to
f_j / Σ_i f_i" when the log weights are log fitnesses. All share one signature,
`(key, log_weights, n) -> int32 indices (n,)`:

- `multinomial`: `n` independent draws, `u_i ~ U[0, 1)`.
- `systematic`: one offset, `u_i = (i + U) / n` (each particle is chosen `⌊n w_j⌋` or
  `⌈n w_j⌉` times; the lowest-variance of the three).
- `stratified`: one offset per stratum, `u_i = (i + U_i) / n`.

The uniforms are `jax.random.uniform(key, shape, float32)` with `shape` `(n,)` (multinomial,
stratified) or `()` (systematic), so a reference can draw the very same ones. Index `i` is
the smallest `j` whose cumulative weight `c_j = Σ_{k<=j} w_k` exceeds `u_i`
(`numpy.searchsorted(c, u, side="right")`, as filterpy's resamplers choose).

Conventions for awkward weights: a `-inf` (or NaN) log weight is a zero weight and is never
chosen, whatever the uniforms (even a draw of exactly 0); when every log weight is `-inf`
(or NaN) the weights are taken as uniform; when some are `+inf`, those share all the weight
equally. Weights below float32's range relative to the largest (`log w` more than about 87
below the maximum) count as zero.

Precision. A float32 cumulative sum is not exact enough for large populations: near `c = 1`
float32 resolves `6e-8`, while 10^6 particles' boundaries are `1e-6` apart, so a plain
float32 `cumsum` + `searchsorted` picks a different particle than float64 does for a large
fraction of draws (most of 10^6 in `tests/test_condensation.py`). Here the weights
`exp(log w - max)` are scaled to sum to the comparison's total (1 for multinomial; `n` for the
others, whose pointers are then `i + U_i`) and accumulated as double-float pairs `(hi, lo)`
by a blocked scan: in blocks of 32, each weight is split into a part on a grid of `2^-22` of
the total, whose partial sums float32 holds exactly (a triangular matmul computes them, in
any order), and a remainder below `2^-23` of the total, summed in float32; block totals are
scanned the same way, and the offsets added back in double-float (TwoSum). The prefix's
error is about `1e-13` of the total (against `6e-8` for float32), and it is corrected to end
at the total. It is then compared with the pointers in that precision: by integer counting
for the sorted pointers (`⌊c_j⌋` and the fraction against `U`, then an exact cumulative sum
of the histogram), by a lexicographic binary search from a guide table for the
multinomial's. What remains is float32's rounding of each weight itself: against a float64
NumPy reference with the same uniforms, about 99.99% of the indices agree for 10^6 random
weights (measured in `tests/test_condensation.py`). A zero weight that rounding lets a
pointer fall into (a `1e-13`-wide gap) is replaced by the next positive one, so zero weights
are never chosen. Populations and `n` up to `2^24`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, Int

from .._validation import ArrayIn, as_float_array, check_key, check_positive_int, is_tracer

# ---------------------------------------------------------------------------------------
# Double-float arithmetic: a value is an unevaluated sum hi + lo with |lo| <= ulp(hi) / 2.


def _two_sum(a, b):
    """`(s, e)` with `s = fl(a + b)` and `a + b = s + e` exactly (Knuth's TwoSum)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _fast_two_sum(a, b):
    """TwoSum for `|a| >= |b|` (renormalises a pair)."""
    s = a + b
    return s, b - (s - a)


def _df_add(x, y):
    """The sum of two double-floats (associative to ~2^-48, so usable in a scan)."""
    s, e = _two_sum(x[0], y[0])
    return _fast_two_sum(s, e + (x[1] + y[1]))


def _df_add_float(hi, lo, c):
    s, e = _two_sum(hi, c)
    return _fast_two_sum(s, e + lo)


# ---------------------------------------------------------------------------------------
# Blocked scans built from triangular matmuls (one fused kernel per level; a lax.cumsum or
# lax.associative_scan of 10^6 elements costs 10-40 ms and seconds of compile time here).

_BLOCK = 32
MAX_SIZE = 1 << 24
"""The largest population and sample count (float32 holds the counts exactly)."""


def _triangle(m: int):
    return jnp.triu(jnp.ones((m, m), jnp.float32))


def _exact_prefix(x):
    """Inclusive prefix sums of float32 integers whose total is below 2^24 (exact: every
    partial sum is an integer float32 represents, in whatever order the matmul adds)."""
    n = x.shape[0]
    if n <= _BLOCK:
        return jnp.matmul(x[None], _triangle(n), precision=lax.Precision.HIGHEST)[0]
    rows = -(-n // _BLOCK)
    within = jnp.matmul(jnp.pad(x, (0, rows * _BLOCK - n)).reshape(rows, _BLOCK),
                        _triangle(_BLOCK), precision=lax.Precision.HIGHEST)
    totals = within[:, -1]
    offsets = _exact_prefix(totals) - totals
    return (within + offsets[:, None]).reshape(-1)[:n]


def _rows_prefix(h, l, grid: float):
    """Double-float inclusive prefix along the last axis of `(rows, m)` pairs: `h` split into
    a part on `grid` (a power of two; its partial sums are exact while below `2^24 grid`)
    and a remainder, summed in float32, that joins `l`."""
    coarse = jnp.round(h * (1.0 / grid)) * grid
    rest = (h - coarse) + l
    sums = jnp.matmul(jnp.stack([coarse, rest]), _triangle(h.shape[-1]),
                      precision=lax.Precision.HIGHEST)
    return _two_sum(sums[0], sums[1])


def _df_prefix(h, l, total: float):
    """Inclusive prefix sums of double-floats `(h, l)`, 1D, `0 <= h`, `Σ h <= total` (about),
    as normalised pairs, and their total `(hi, lo)`. The grid is `2^-22` of `total` rounded
    up to a power of two, the same at every level (block totals stay below `total` too), so
    the exact parts of a block sum to below `2^23 grid` and each remainder is below
    `2^-23 total`; the remainders' float32 sums err by about `1e-12 total`."""
    grid = float(2.0 ** (int(np.ceil(np.log2(max(total, 1e-30)))) - 22))
    n = h.shape[0]
    if n <= _BLOCK:
        hi, lo = _rows_prefix(h[None], l[None], grid)
        return hi[0], lo[0], hi[0, -1], lo[0, -1]
    rows = -(-n // _BLOCK)
    pad = rows * _BLOCK - n
    wh, wl = _rows_prefix(jnp.pad(h, (0, pad)).reshape(rows, _BLOCK),
                          jnp.pad(l, (0, pad)).reshape(rows, _BLOCK), grid)
    ih, il, th, tl = _df_prefix(wh[:, -1], wl[:, -1], total)
    zero = jnp.zeros((1,), h.dtype)
    eh, el = jnp.concatenate([zero, ih[:-1]]), jnp.concatenate([zero, il[:-1]])
    oh, ol = _df_add((eh[:, None], el[:, None]), (wh, wl))
    return oh.reshape(-1)[:n], ol.reshape(-1)[:n], th, tl


# ---------------------------------------------------------------------------------------


def _clean(log_weights):
    """Float32 log weights with the conventions of the module docstring applied, and their
    (finite) maximum."""
    lw = log_weights.astype(jnp.float32)
    lw = jnp.where(jnp.isnan(lw), -jnp.inf, lw)
    m = jnp.max(lw)
    lw = jnp.where(m == jnp.inf, jnp.where(lw == jnp.inf, 0.0, -jnp.inf), lw)
    lw = jnp.where(m == -jnp.inf, 0.0, lw)
    return lw, jnp.max(lw)


def _normalise(log_weights):
    lw, m = _clean(log_weights)
    return lw - (m + jnp.log(jnp.sum(jnp.exp(lw - m))))


def _scaled_prefix(log_weights, total: float):
    """The cumulative weights scaled to end at `total`, as double-floats `(hi, lo)`, and which
    weights are positive."""
    lw, m = _clean(log_weights)
    e = jnp.exp(lw - m)  # in [0, 1], the largest exactly 1
    e = e * (jnp.float32(total) / jnp.sum(e))
    hi, lo, end_hi, end_lo = _df_prefix(e, jnp.zeros_like(e), total)
    # The sum ends within ~1e-6 of `total` (the float32 scale factor): scale it onto `total`,
    # c <- c - c * excess / total, a small correction float32 carries to ~1e-7 of itself.
    excess = (end_hi - jnp.float32(total)) + end_lo
    hi, lo = _df_add_float(hi, lo, -(hi * (excess / jnp.float32(total))))
    return hi, lo, e > 0


def _to_positive(index, positive):
    """`index` with any zero-weight entry moved to the next positive weight (the previous one
    past the last). Only rounding at the `1e-13` level can call for it, so it runs only then."""
    n_w = positive.shape[0]

    def fix(index):
        flags = positive.astype(jnp.float32)
        before = (_exact_prefix(flags) - flags).astype(jnp.int32)  # positives before j
        count = before[-1] + positive[-1].astype(jnp.int32)
        order = jnp.where(positive, before, n_w)
        where = jnp.zeros((n_w,), jnp.int32).at[order].set(
            jnp.arange(n_w, dtype=jnp.int32), mode="drop")
        return where[jnp.minimum(before[index], count - 1)]

    return lax.cond(jnp.all(positive[index]), lambda i: i, fix, index)


def _sorted_pointers(log_weights, offsets, n: int):
    """Indices for the sorted pointers `u_i = (i + U_i) / n`, `U_i = offsets[i]` (one offset
    broadcast for systematic): counting, not searching. With `c_j` scaled to end at `n`,
    the pointers below `c_j` number `N_j = ⌊c_j⌋ + [U_{⌊c_j⌋} < frac(c_j)]` (capped at `n`),
    and pointer `i` picks the first `j` with `N_j > i`: `#{j : N_j <= i}`, an exact
    cumulative sum of the histogram of `N`."""
    hi, lo, positive = _scaled_prefix(log_weights, float(n))
    n_w = hi.shape[0]
    k = jnp.floor(hi)
    k = jnp.where((hi == k) & (lo < 0), k - 1.0, k)
    frac = (hi - k) + lo
    k = jnp.clip(k, 0.0, float(n)).astype(jnp.int32)
    u = jnp.broadcast_to(offsets, (n,))[jnp.minimum(k, n - 1)]
    below = jnp.minimum(k + ((k < n) & (u < frac)).astype(jnp.int32), n)
    below = below.at[n_w - 1].set(n)
    histogram = jnp.zeros((n + 1,), jnp.float32).at[below].add(1.0)
    index = jnp.minimum(_exact_prefix(histogram[:n]).astype(jnp.int32), n_w - 1)
    return _to_positive(index, positive)


def _search(hi, lo, u):
    """`#{j : c_j <= u}` for each pointer `u` in `[0, 1)`, `c = hi + lo` (ending at 1)
    compared exactly (lexicographically), by binary search from a guide table: with
    `m = 2^⌈log2 P⌉` buckets, `T_q = #{j : c_j <= q / m}` (counted like the sorted pointers,
    `c_j m` being exact), and a pointer in bucket `q` has its answer in `[T_q, T_{q+1}]`,
    usually a range of a few particles, so the search takes a few steps, not `log2 P`."""
    n_w = hi.shape[0]
    m = 1 << max(0, int(np.ceil(np.log2(n_w))))
    scaled_hi, scaled_lo = hi * float(m), lo * float(m)
    ceil = jnp.ceil(scaled_hi)
    ceil = jnp.where((scaled_hi == ceil) & (scaled_lo > 0), ceil + 1.0, ceil)
    above = jnp.clip(ceil, 0.0, float(m + 1)).astype(jnp.int32)  # #{q : q / m < c_j}
    histogram = jnp.zeros((m + 2,), jnp.float32).at[above].add(1.0)
    table = _exact_prefix(histogram[: m + 1]).astype(jnp.int32)  # T_q = #{j : N_j <= q}
    bucket = jnp.minimum(jnp.floor(u * float(m)).astype(jnp.int32), m - 1)

    def cond(state):
        a, b = state
        return jnp.any(a < b)

    pairs = jnp.stack([hi, lo], axis=-1)  # one 8-byte gather per step, not two

    def body(state):
        a, b = state
        mid = (a + b) // 2
        c = pairs[jnp.minimum(mid, n_w - 1)]
        ch, cl = c[..., 0], c[..., 1]
        le = (ch < u) | ((ch == u) & (cl <= 0))
        active = a < b
        return jnp.where(active & le, mid + 1, a), jnp.where(active & ~le, mid, b)

    a, _ = lax.while_loop(cond, body, (table[bucket], table[bucket + 1]))
    return a


@functools.partial(jax.jit, static_argnums=2)
def _multinomial(key, log_weights, n: int):
    hi, lo, positive = _scaled_prefix(log_weights, 1.0)
    u = jax.random.uniform(key, (n,), jnp.float32)
    index = jnp.minimum(_search(hi, lo, u), hi.shape[0] - 1).astype(jnp.int32)
    return _to_positive(index, positive)


@functools.partial(jax.jit, static_argnums=2)
def _systematic(key, log_weights, n: int):
    return _sorted_pointers(log_weights, jax.random.uniform(key, (), jnp.float32), n)


@functools.partial(jax.jit, static_argnums=2)
def _stratified(key, log_weights, n: int):
    return _sorted_pointers(log_weights, jax.random.uniform(key, (n,), jnp.float32), n)


def check_log_weights(log_weights, name: str = "log_weights"):
    """A non-empty 1D float array of log weights (any values: see the module docstring)."""
    lw = as_float_array(log_weights, name)
    if lw.ndim != 1 or lw.shape[0] < 1:
        raise ValueError(f"{name}: expected a non-empty 1D array of log weights (P,), got "
                         f"shape {tuple(lw.shape)}")
    return lw


def _checked(impl, key, log_weights, n):
    key = check_key(key)
    lw = check_log_weights(log_weights)
    if is_tracer(n):
        raise ValueError("n: expected a Python int (it sets the output's size), got a tracer")
    n = check_positive_int(n, "n")
    if n > MAX_SIZE:
        raise ValueError(f"n: expected at most {MAX_SIZE} samples, got {n}")
    if lw.shape[0] > MAX_SIZE:
        raise ValueError(f"log_weights: expected at most {MAX_SIZE} weights, got {lw.shape[0]}")
    return impl(key, lw, n)


def multinomial(key, log_weights: ArrayIn, n: int) -> Int[Array, " n"]:
    """Multinomial resampling: `n` independent draws with probabilities `softmax(log_weights)`.

    **Arguments:**
    - `key`: a `jax.random` key; the draws are `jax.random.uniform(key, (n,))`.
    - `log_weights`: `(P,)` unnormalised log weights (`-inf`: never chosen).
    - `n`: how many indices to draw (static under `jit`).

    **Returns:** `(n,)` int32 indices into the population. Jit-able with `n` static.
    """
    return _checked(_multinomial, key, log_weights, n)


def systematic(key, log_weights: ArrayIn, n: int) -> Int[Array, " n"]:
    """Systematic resampling: pointers `(i + U) / n`, `U = jax.random.uniform(key, ())`; each
    particle is chosen `⌊n w_j⌋` or `⌈n w_j⌉` times. Indices come out sorted. Arguments and
    result as `multinomial`."""
    return _checked(_systematic, key, log_weights, n)


def stratified(key, log_weights: ArrayIn, n: int) -> Int[Array, " n"]:
    """Stratified resampling: pointers `(i + U_i) / n`, `U = jax.random.uniform(key, (n,))`.
    Indices come out sorted. Arguments and result as `multinomial`."""
    return _checked(_stratified, key, log_weights, n)


RESAMPLERS = {"multinomial": multinomial, "systematic": systematic, "stratified": stratified}
"""The resamplers by name (the `resampling` option of `Condensation`)."""

_IMPLS = {"multinomial": _multinomial, "systematic": _systematic, "stratified": _stratified}


def normalise(log_weights: ArrayIn) -> Float[Array, " P"]:
    """Log weights normalised in log space: `log w - logsumexp(log w)`, so `exp` of the result
    sums to 1 (the conventions of the module docstring for `-inf`, NaN and `+inf`; all
    `-inf` gives `-log P` everywhere). Jit-able."""
    return _normalise_jit(check_log_weights(log_weights))


def effective_sample_size(log_weights: ArrayIn) -> Float[Array, ""]:
    """The effective sample size `1 / Σ_i w_i²` of the normalised weights: `P` for uniform
    weights, 1 when one particle holds them all. Computed in log space,
    `exp(-logsumexp(2 log w))`. Jit-able."""
    return _ess_jit(check_log_weights(log_weights))


def _ess(log_weights):
    lw = 2.0 * _normalise(log_weights)
    m = jnp.max(lw)
    return jnp.exp(-(m + jnp.log(jnp.sum(jnp.exp(lw - m)))))


_normalise_jit = jax.jit(_normalise)
_ess_jit = jax.jit(_ess)
