"""Many sequences, trials and settings in one compiled call.

- `run_sequences`: one CONDENSATION tracker over `S` sequences at once (`vmap` over the
  sequences of `Condensation.run`, or `lax.map` over batches of them when memory requires),
  each sequence with its own key and starting population; sequence `i` of the result equals
  `tracker.run(keys[i], frames[i], init[i])`.
- `sweep`: any jit-able experiment `fn(key, setting)` over a grid of settings x trials as a
  single batched computation (`lax.map` in batches of `batch_size` vmapped evaluations).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax

from .._validation import check_positive_int
from ._condensation import Condensation, CondensationTrack, _check_frames, _run_impl
from ._state import Particles


def _key_batch(keys, name: str = "keys"):
    if not (isinstance(keys, jax.Array) and jnp.issubdtype(keys.dtype, jax.dtypes.prng_key)):
        raise ValueError(f"{name}: expected a batch of jax.random keys (jax.random.split(key, "
                         f"n)), got {type(keys).__name__}")
    if keys.ndim != 1 or keys.shape[0] < 1:
        raise ValueError(f"{name}: expected a (n,) batch of keys with n >= 1, got shape "
                         f"{keys.shape}")
    return keys


def run_sequences(
    tracker: Condensation,
    keys,
    frames,
    init: Particles,
    log_weights=None,
    *,
    keep_populations: bool = False,
    batch_size: int | None = None,
) -> CondensationTrack:
    """Track `S` sequences with one tracker in one compiled call.

    **Arguments:**
    - `tracker`: a `Condensation` (any dynamics, likelihood or refiner).
    - `keys`: `(S,)` jax.random keys, one per sequence (`jax.random.split(key, S)`).
    - `frames`: `(S, T, H, W)` grey frames (float in [0, 1] or uint8), all sequences the
      same length and size.
    - `init`: the starting populations, `Particles` with leaves `(S, P, ...)`, or one
      population `(P, ...)` that every sequence starts from.
    - `log_weights`: `(S, P)` or `(P,)` log weights of `init` (default uniform).
    - `keep_populations`: as `Condensation.run` (memory grows with `S x T x P`).
    - `batch_size`: `None` vmaps all `S` sequences at once; an integer runs them
      `batch_size` at a time with `lax.map` (same results, bounded memory).

    **Returns:** a `CondensationTrack` whose every leaf has a leading axis `S`; sequence `i`
    equals `tracker.run(keys[i], frames[i], init_i)` up to float rounding.
    """
    if not isinstance(tracker, Condensation):
        raise ValueError(f"tracker: expected a Condensation, got {type(tracker).__name__}")
    keys = _key_batch(keys)
    s = keys.shape[0]
    frames = jnp.asarray(frames)
    if frames.ndim != 4 or frames.shape[0] != s:
        raise ValueError(f"frames: expected (S, T, H, W) with S = {s} (one sequence per key), "
                         f"got shape {tuple(frames.shape)}")
    frames = _check_frames(frames.reshape((-1,) + frames.shape[2:])).reshape(frames.shape)
    p = tracker.n_particles
    if not isinstance(init, Particles):
        raise ValueError(f"init: expected a jaxshape.track.Particles population, got "
                         f"{type(init).__name__}")
    if jnp.ndim(init.s) == 2:
        tracker._check_population(init, jnp.zeros((p,), jnp.float32), "init")
        init = jax.tree.map(lambda leaf: jnp.broadcast_to(leaf, (s,) + jnp.shape(leaf)), init)
    elif jnp.shape(init.s)[:1] != (s,):
        raise ValueError(f"init: expected populations with a leading axis S = {s}, got "
                         f"init.s of shape {tuple(jnp.shape(init.s))}")
    else:
        tracker._check_population(jax.tree.map(lambda leaf: leaf[0], init),
                                  jnp.zeros((p,), jnp.float32), "init")
    if log_weights is None:
        log_weights = jnp.zeros((s, p), jnp.float32)
    log_weights = jnp.broadcast_to(jnp.asarray(log_weights, jnp.float32), (s, p))
    return _run_sequences_jit(tracker, keys, frames, init, log_weights, bool(keep_populations),
                              batch_size)


@eqx.filter_jit
def _run_sequences_jit(tracker, keys, frames, init, log_weights, keep: bool, batch_size):
    def one(key, f, population, lw):
        # the same key use as Condensation.run: the frames get the second half of a split
        _, k_frames = jax.random.split(key)
        return _run_impl(tracker, k_frames, f, population, lw, keep)

    if batch_size is None:
        return jax.vmap(one)(keys, frames, init, log_weights)
    return lax.map(lambda xs: one(*xs), (keys, frames, init, log_weights),
                   batch_size=batch_size)


def sweep(fn, keys, settings=None, *, batch_size: int | None = None):
    """An experiment over settings x trials as one batched, compiled computation.

    **Arguments:**
    - `fn`: `fn(key, setting) -> pytree of arrays`, pure and jit-able (e.g. render a
      sequence from `key` and track it with the tracker `setting` describes); with
      `settings=None`, `fn(key)`.
    - `keys`: `(R,)` jax.random keys, one per trial (the same trials for every setting).
    - `settings`: a pytree whose leaves share a leading axis `M` (one setting per row), or
      None.
    - `batch_size`: `None` vmaps the whole grid; an integer evaluates it `batch_size` grid
      points at a time (`lax.map`), for bounded memory.

    **Returns:** `fn`'s output with leading axes `(M, R)` (or `(R,)` without settings).
    """
    keys = _key_batch(keys)
    r = keys.shape[0]
    if batch_size is not None:
        batch_size = check_positive_int(batch_size, "batch_size")
    if settings is None:
        return _sweep_jit(lambda k, _: fn(k), keys, jnp.zeros((r,)), batch_size)
    leaves = jax.tree.leaves(settings)
    if not leaves or any(jnp.ndim(x) < 1 for x in leaves):
        raise ValueError("settings: expected a pytree of arrays with a leading axis M (one "
                         "setting per row)")
    m = jnp.shape(leaves[0])[0]
    if any(jnp.shape(x)[0] != m for x in leaves):
        raise ValueError(f"settings: every leaf must have the same leading axis M; got "
                         f"{[tuple(jnp.shape(x)) for x in leaves]}")
    grid_keys = jnp.tile(keys, m)  # setting-major: (M * R,)
    grid_settings = jax.tree.map(lambda x: jnp.repeat(jnp.asarray(x), r, axis=0), settings)
    out = _sweep_jit(fn, grid_keys, grid_settings, batch_size)
    return jax.tree.map(lambda x: x.reshape((m, r) + x.shape[1:]), out)


@eqx.filter_jit
def _sweep_jit(fn, keys, settings, batch_size):
    if batch_size is None:
        return jax.vmap(fn)(keys, settings)
    return lax.map(lambda xs: fn(*xs), (keys, settings), batch_size=batch_size)
