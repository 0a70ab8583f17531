"""Two-dimensional 'shape spaces' of Heap (1998), §4.4.2, Fig. 4.15: a thick circle and a thick U.

Each generator returns training points drawn uniformly (by area) from a band of finite
thickness, and test points drawn uniformly from a box round it, to be constrained by a model
(HPDM or constraint surface). Each band comes with its exact signed distance (negative
inside), so a benchmark can score where the constrained test points land. These are abstract
2D parameter spaces, not images: the U opens towards +y as plotted with y up.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Real

from .._validation import as_float_array, check_key, check_positive_float, check_positive_int


class PointSet(NamedTuple):
    """Training and test points of a 2D shape space (Heap 1998, §4.4.2).

    **Fields:**
    - `train`: `(n, 2)` points uniform in the band.
    - `test`: `(m, 2)` points uniform in a box round it.
    """

    train: Float[Array, "n 2"]
    test: Float[Array, "m 2"]


def _check_band(radius, thickness) -> tuple[float, float]:
    radius = check_positive_float(radius, "radius")
    thickness = check_positive_float(thickness, "thickness")
    if thickness >= 2.0 * radius:
        raise ValueError(
            f"thickness: expected less than 2 * radius = {2.0 * radius}, got {thickness}"
        )
    return radius, thickness


def _f32(value: float):
    return jnp.asarray(value, dtype=jnp.float32)


def _check_set(key, n_train, n_test, radius, thickness):
    """The arguments `thick_circle` and `thick_u` share, checked; the band as float32."""
    key = check_key(key, "key")
    n_train = check_positive_int(n_train, "n_train")
    n_test = check_positive_int(n_test, "n_test")
    radius, thickness = _check_band(radius, thickness)
    return key, n_train, n_test, _f32(radius), _f32(thickness)


def _uniform_box(key, n: int, low, high):
    low = jnp.asarray(low, dtype=jnp.float32)
    high = jnp.asarray(high, dtype=jnp.float32)
    return jax.random.uniform(key, (n, 2), minval=low, maxval=high)


def _annulus_sector(u, r_in, r_out, theta_low, theta_high):
    """Map uniforms `u (n, 2)` in [0, 1) to points uniform by area in an annular sector."""
    r = jnp.sqrt(r_in**2 + (r_out**2 - r_in**2) * u[:, 0])
    theta = theta_low + (theta_high - theta_low) * u[:, 1]
    return jnp.stack([r * jnp.cos(theta), r * jnp.sin(theta)], axis=-1)


def thick_circle(
    key,
    n_train: int = 500,
    n_test: int = 500,
    radius: Real[ArrayLike, ""] = 1.0,
    thickness: Real[ArrayLike, ""] = 0.3,
) -> PointSet:
    """A circle of finite thickness as a 2D shape space (Heap 1998, §4.4.2, Fig. 4.15).

    Training points are uniform by area in the annulus `|‖p‖ - radius| <= thickness / 2`;
    test points are uniform in the square of half-side `1.5 * radius` centred at the origin.

    **Arguments:**
    - `key`: a `jax.random` key.
    - `n_train`, `n_test`: numbers of training and test points.
    - `radius`: radius of the circle's centre line (`> 0`).
    - `thickness`: width of the band (`0 < thickness < 2 * radius`).

    **Returns:** a `PointSet(train (n_train, 2), test (n_test, 2))`.
    """
    key, n_train, n_test, radius, thickness = _check_set(key, n_train, n_test, radius,
                                                         thickness)
    return _thick_circle(key, n_train, n_test, radius, thickness)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _thick_circle(key, n_train: int, n_test: int, radius, thickness) -> PointSet:
    k_train, k_test = jax.random.split(key)
    half = thickness / 2
    u = jax.random.uniform(k_train, (n_train, 2))
    train = _annulus_sector(u, radius - half, radius + half, 0.0, 2 * math.pi)
    test = _uniform_box(k_test, n_test, -1.5 * radius, 1.5 * radius)
    return PointSet(train, test)


def thick_circle_distance(
    points: Real[ArrayLike, "*batch 2"],
    radius: Real[ArrayLike, ""] = 1.0,
    thickness: Real[ArrayLike, ""] = 0.3,
) -> Float[Array, "*batch"]:
    """Signed distance from points to the thick circle of `thick_circle` (negative inside).

    `d(p) = |‖p‖ - radius| - thickness / 2`, exact. Pure and jit-able.

    **Arguments:**
    - `points`: `(..., 2)` points.
    - `radius`, `thickness`: the band, as for `thick_circle`.

    **Returns:** `(...)` signed distances.
    """
    points = as_float_array(points, "points")
    return jnp.abs(jnp.linalg.norm(points, axis=-1) - radius) - thickness / 2


def thick_u(
    key,
    n_train: int = 500,
    n_test: int = 500,
    radius: Real[ArrayLike, ""] = 1.0,
    thickness: Real[ArrayLike, ""] = 0.3,
    arm_length: Real[ArrayLike, ""] = 1.5,
) -> PointSet:
    """A 'U' of finite thickness as a 2D shape space (Heap 1998, §4.4.2, Fig. 4.15).

    The U's centre line is the lower half of the circle of `radius` about the origin joined to
    two parallel arms `x = ±radius`, `0 <= y <= arm_length`; the band is every point within
    `thickness / 2` of it (so the arm ends are round caps). Training points are uniform by
    area in the band (a mixture of its half-annulus, two arm strips and two caps, weighted by
    area); test points are uniform in the band's bounding box enlarged 1.5 times about its
    centre.

    **Arguments:**
    - `key`: a `jax.random` key.
    - `n_train`, `n_test`: numbers of training and test points.
    - `radius`: half the distance between the arms' centre lines (`> 0`).
    - `thickness`: width of the band (`0 < thickness < 2 * radius`).
    - `arm_length`: length of each straight arm (`>= 0`).

    **Returns:** a `PointSet(train (n_train, 2), test (n_test, 2))`.
    """
    key, n_train, n_test, radius, thickness = _check_set(key, n_train, n_test, radius,
                                                         thickness)
    arm_length = check_positive_float(arm_length, "arm_length", allow_zero=True)
    return _thick_u(key, n_train, n_test, radius, thickness, _f32(arm_length))


@functools.partial(jax.jit, static_argnums=(1, 2))
def _thick_u(key, n_train: int, n_test: int, radius, thickness, arm_length) -> PointSet:
    half = thickness / 2
    k_train, k_test = jax.random.split(key)
    # One uniform picks the piece, two place the point in it (few random calls: each is a
    # sizeable piece of compiled code on CPU).
    u = jax.random.uniform(k_train, (n_train, 3))

    # Disjoint pieces: half-annulus (y < 0), left/right strips (0 <= y <= L), caps (y > L).
    strip_area = thickness * arm_length
    cap_area = math.pi * half**2 / 2
    areas = jnp.stack([math.pi * radius * thickness, strip_area, strip_area, cap_area, cap_area])
    edges = jnp.cumsum(areas) / jnp.sum(areas)
    part = jnp.minimum(jnp.searchsorted(edges, u[:, 0], side="right"), 4)

    zero = jnp.zeros_like(radius)
    uv = u[:, 1:]
    bend = _annulus_sector(uv, radius - half, radius + half, math.pi, 2 * math.pi)
    strip = jnp.stack([(2.0 * uv[:, 0] - 1.0) * half, uv[:, 1] * arm_length], axis=-1)
    cap = _annulus_sector(uv, zero, half, 0.0, math.pi) + jnp.stack([zero, arm_length])
    left = jnp.stack([-radius, zero])
    right = jnp.stack([radius, zero])
    candidates = jnp.stack([bend, strip + left, strip + right, cap + left, cap + right])
    train = jnp.take_along_axis(candidates, part[None, :, None], axis=0)[0]

    # The band's bounding box, enlarged 1.5 times about its centre.
    low = jnp.stack([-radius - half, -radius - half])
    high = jnp.stack([radius + half, arm_length + half])
    centre = (low + high) / 2
    test = _uniform_box(
        k_test, n_test, centre + 1.5 * (low - centre), centre + 1.5 * (high - centre)
    )
    return PointSet(train, test)


def thick_u_distance(
    points: Real[ArrayLike, "*batch 2"],
    radius: Real[ArrayLike, ""] = 1.0,
    thickness: Real[ArrayLike, ""] = 0.3,
    arm_length: Real[ArrayLike, ""] = 1.5,
) -> Float[Array, "*batch"]:
    """Signed distance from points to the thick U of `thick_u` (negative inside).

    `d(p) = dist(p, C) - thickness / 2` with `C` the U's centre line: exact, since the band is
    the set of points within `thickness / 2` of `C`. Pure and jit-able.

    **Arguments:**
    - `points`: `(..., 2)` points.
    - `radius`, `thickness`, `arm_length`: the band, as for `thick_u`.

    **Returns:** `(...)` signed distances.
    """
    points = as_float_array(points, "points")
    x, y = points[..., 0], points[..., 1]
    along = y - jnp.clip(y, 0.0, arm_length)
    to_left = jnp.hypot(x + radius, along)
    to_right = jnp.hypot(x - radius, along)
    # Below y = 0 the nearest point of the lower half-circle is the radial projection; above
    # it the nearest arc points are its ends, which belong to the arms already.
    to_bend = jnp.where(y <= 0, jnp.abs(jnp.hypot(x, y) - radius), jnp.inf)
    return jnp.minimum(jnp.minimum(to_left, to_right), to_bend) - thickness / 2
