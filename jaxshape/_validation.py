"""Eager checks at the public boundary, before anything is traced.

Every check raises `ValueError` naming the argument, what was expected and what came. Checks
that need concrete values (finiteness) are skipped for JAX tracers, so validated functions
stay usable inside `jit` / `vmap`; shape checks always run.
"""

from __future__ import annotations

from typing import Annotated, Any

import jax
import jax.numpy as jnp
import numpy as np


def is_tracer(x) -> bool:
    return isinstance(x, jax.core.Tracer)


def is_float32(x) -> bool:
    """Whether `x` is a float32 JAX array (or tracer) that is not weakly typed: one that
    `jnp.asarray(x, jnp.float32)` would return unchanged in type, so also in a jitted
    function's cache key (a weakly typed float32, e.g. `jnp.full(3, 0.5)`, compiles anew)."""
    return isinstance(x, (jax.Array, jax.core.Tracer)) and x.dtype == jnp.float32 and not (
        getattr(x, "weak_type", False))


def as_float_array(x, name: str):
    """`x` as a floating JAX array (float32 unless it already is a float of another width)."""
    if is_tracer(x):
        if not jnp.issubdtype(x.dtype, jnp.floating):
            x = x.astype(jnp.float32)
        return x
    if isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jnp.floating):
        return x  # already what we return: no round trip through the host
    try:
        arr = np.asarray(x)
    except Exception as exc:  # ragged lists and the like
        raise ValueError(
            f"{name}: expected a numeric array, got {type(x).__name__} ({exc})"
        ) from None
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.bool_)
    ):
        raise ValueError(f"{name}: expected a numeric array, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.complexfloating):
        raise ValueError(f"{name}: expected a real numeric array, got dtype {arr.dtype}")
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float32)
    return jnp.asarray(arr)


def check_finite(x, name: str) -> np.ndarray | None:
    """Raise unless every entry of `x` is finite; return `x` as read on the host (None for
    a tracer, which cannot be checked) so that callers checking more need not read it again."""
    if is_tracer(x):
        return None
    arr = np.asarray(x)
    if arr.size and not np.isfinite(arr).all():
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"{name}: expected finite values, got {bad} NaN or infinite entries")
    return arr


def check_points(x, name: str, *, rank: int, dims=(2, 3), n_landmarks: int | None = None):
    """Validate a point array of the given rank whose last axis is a spatial dimension.

    `rank=2` is one shape `(N, d)`, `rank=3` a set of shapes `(E, N, d)`. Returns it as a float
    JAX array.
    """
    x = as_float_array(x, name)
    labels = {2: "(N, d)", 3: "(E, N, d)"}.get(rank, f"rank {rank}")
    if x.ndim != rank:
        raise ValueError(f"{name}: expected an array of shape {labels}, got shape {tuple(x.shape)}")
    if x.shape[-1] not in dims:
        raise ValueError(
            f"{name}: expected the last axis to be a spatial dimension in {tuple(dims)}, "
            f"got shape {tuple(x.shape)}"
        )
    if n_landmarks is not None and x.shape[-2] != n_landmarks:
        raise ValueError(
            f"{name}: expected {n_landmarks} landmarks (axis -2), got shape {tuple(x.shape)}"
        )
    check_finite(x, name)
    return x


def check_shape(x, shape: tuple, name: str, what: str = "") -> None:
    """A static shape check (free under `jit`: shapes are known at trace time)."""
    got = tuple(np.shape(x))
    if got != tuple(shape):
        raise ValueError(f"{name}: expected {what}shape {tuple(shape)}, got shape {got}")


def check_weights(w, name: str, n: int):
    """Per-landmark weights: shape `(n,)`, finite, non-negative, not all zero."""
    w = as_float_array(w, name)
    if w.shape != (n,):
        raise ValueError(
            f"{name}: expected shape ({n},), one weight per landmark, got {tuple(w.shape)}"
        )
    check_finite(w, name)
    if not is_tracer(w):
        arr = np.asarray(w)
        if np.any(arr < 0):
            raise ValueError(f"{name}: expected non-negative weights, got minimum {arr.min()}")
        if not np.any(arr > 0):
            raise ValueError(f"{name}: expected at least one positive weight, got all zero")
    return w


def check_positive_int(v, name: str, *, minimum: int = 1) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {v!r}")
    if v < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {v}")
    return int(v)


def check_positive_float(v, name: str, *, allow_zero: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {v!r}") from None
    if not np.isfinite(f) or f < 0 or (f == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: expected a finite number {bound}, got {v!r}")
    return f


def check_key(key, name: str = "key"):
    """A `jax.random` key: a new-style typed key or a legacy uint32 `(2,)` array."""
    if is_tracer(key):
        return key
    try:
        if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
            return key
    except AttributeError:
        pass
    arr = np.asarray(key) if not isinstance(key, (int, float)) else None
    if arr is None or arr.dtype != np.uint32 or arr.shape != (2,):
        got = type(key).__name__ if arr is None else f"dtype {arr.dtype}, shape {arr.shape}"
        raise ValueError(f"{name}: expected a jax.random key (jax.random.key(seed)), got {got}")
    return key


def numpy_generator(key, name: str = "key") -> np.random.Generator:
    """The NumPy generator that code drawing on the host (OpenCV rendering, scripted
    sequences) takes its randomness from: seeded by four 32-bit words drawn from the checked
    `jax.random` key, so the same key gives the same generator."""
    words = np.asarray(jax.random.bits(check_key(key, name), (4,), dtype=jnp.uint32))
    return np.random.default_rng([int(w) for w in words])


# What public entry points accept for arrays they validate themselves (NumPy arrays, JAX
# arrays, nested lists): the checks above, not the annotation, enforce shape and dtype, so a
# bad argument gets a ValueError naming it rather than a type-checker's TypeError.
ArrayIn = Annotated[Any, "array-like, validated eagerly at the boundary"]

# Arguments a function validates itself (a ValueError naming them, not a type-checker's
# error): objects such as a topology, a view, a state or options.
Checked = Annotated[Any, "validated eagerly at the boundary"]
