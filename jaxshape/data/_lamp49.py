"""The 49-landmark synthetic anglepoise lamp of Heap (1998), §4.4.1 and Fig. 4.7.

The thesis gives only the count (49 landmarks) and that the three pivot angles were drawn
uniformly; the outline below is ours. Built in a lamp frame with y UP, then y flipped to
image coordinates (y down); the base is fixed, so the shapes come aligned with no pose.

- Base (landmarks 0-8): the outline of the rectangle `x in [-40, 40]`, `y in [0, 16]`, nine
  points going round, leaving a gap at the top centre where the first pivot
  `P1 = (0, 20)` sits.
- Lower arm (9-20): a 100 x 8 rectangle from `P1` at elevation `a1` (from +x); six points
  evenly along each long side (ends included), up the right side and back down the left.
- Upper arm (21-32): a 90 x 8 rectangle from `P2 = P1 + 100 d(a1)` at angle `a1 + a2`.
- Head (33-48): a shade (trapezoid) from `P3 = P2 + 90 d(a1 + a2)` at angle
  `a1 + a2 + a3`; in head coordinates (`u` forward, `v` to its left) its corners are
  `(6, -6)`, `(46, -24)`, `(46, 24)`, `(6, 6)`: a narrow neck at the pivot, a wide mouth.

Every part's outline goes round in the same direction. Default angle ranges (degrees):
`a1 ~ U(30, 150)`, `a2 ~ U(-150, -30)`, `a3 ~ U(-90, 90)`, each relative to its parent part.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Real

from .._validation import check_key, check_positive_float, check_positive_int, is_tracer

N_LANDMARKS = 49

#: Default `(low, high)` ranges in DEGREES of `[a1, a2, a3]` (Heap 1998, §4.4.1: uniform).
LAMP49_ANGLE_RANGES: tuple[tuple[float, float], ...] = (
    (30.0, 150.0),
    (-150.0, -30.0),
    (-90.0, 90.0),
)

#: Landmark indices of the four rigid parts.
LAMP49_PARTS: dict[str, np.ndarray] = {
    "base": np.arange(0, 9),
    "lower_arm": np.arange(9, 21),
    "upper_arm": np.arange(21, 33),
    "head": np.arange(33, 49),
}
for _index in LAMP49_PARTS.values():
    _index.setflags(write=False)
del _index

#: The three pivots as `(parent part, child part)`; their positions are `lamp49_pivots`.
LAMP49_PIVOTS: tuple[tuple[str, str], ...] = (
    ("base", "lower_arm"),
    ("lower_arm", "upper_arm"),
    ("upper_arm", "head"),
)

LOWER_ARM_LENGTH = 100.0
UPPER_ARM_LENGTH = 90.0
ARM_WIDTH = 8.0
_P1 = (0.0, 20.0)

_BASE = np.array(
    [
        [-40.0, 0.0], [0.0, 0.0], [40.0, 0.0], [40.0, 8.0], [40.0, 16.0],
        [20.0, 16.0], [-20.0, 16.0], [-40.0, 16.0], [-40.0, 8.0],
    ],
    dtype=np.float32,
)  # fmt: skip


def _polygon_outline(vertices, counts) -> np.ndarray:
    """Points round a closed polygon: `counts[i]` on edge i, from vertex i (included) on."""
    vertices = np.asarray(vertices, dtype=np.float64)
    points = []
    for i, count in enumerate(counts):
        start, end = vertices[i], vertices[(i + 1) % len(vertices)]
        for k in range(count):
            points.append(start + (k / count) * (end - start))
    return np.asarray(points, dtype=np.float32)


def _arm_outline(length: float) -> np.ndarray:
    """Arm in its own frame (`u` along the arm from its pivot, `v` to the left): 6 + 6 points."""
    t = np.linspace(0.0, length, 6)
    right = np.stack([t, np.full(6, -ARM_WIDTH / 2)], axis=-1)
    left = np.stack([t[::-1], np.full(6, ARM_WIDTH / 2)], axis=-1)
    return np.concatenate([right, left]).astype(np.float32)


_LOWER_ARM = _arm_outline(LOWER_ARM_LENGTH)
_UPPER_ARM = _arm_outline(UPPER_ARM_LENGTH)
_HEAD = _polygon_outline([[6.0, -6.0], [46.0, -24.0], [46.0, 24.0], [6.0, 6.0]], [5, 4, 5, 2])
assert len(_BASE) + len(_LOWER_ARM) + len(_UPPER_ARM) + len(_HEAD) == N_LANDMARKS


class LampSet(NamedTuple):
    """A synthetic 49-landmark lamp training set with its ground-truth joint angles.

    **Fields:**
    - `shapes`: `(E, 49, 2)` landmarks, y pointing down, base fixed (no pose).
    - `angles`: `(E, 3)` radians `[a1, a2, a3]`, each relative to its parent part (lamp
      frame, y up, counter-clockwise).
    """

    shapes: Float[Array, "E 49 2"]
    angles: Float[Array, "E 3"]


def _place(points, origin, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    rot = jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])
    return jnp.asarray(points) @ rot.T + origin


def _check_angles(angles):
    angles = jnp.asarray(angles, dtype=jnp.float32)
    if angles.shape != (3,):
        raise ValueError(f"angles: expected shape (3,), got {tuple(angles.shape)}")
    return angles


def lamp49_pivots(angles: Real[ArrayLike, "3"]) -> Float[Array, "3 2"]:
    """The three pivot positions `P1, P2, P3` of the 49-landmark lamp (y down).

    **Arguments:**
    - `angles`: `(3,)` radians `[a1, a2, a3]`.

    **Returns:** `(3, 2)` float32 pivot positions in the frame of `lamp49_from_angles`.
    """
    angles = _check_angles(angles)
    phi1 = angles[0]
    phi2 = angles[0] + angles[1]
    p1 = jnp.array(_P1)
    p2 = p1 + LOWER_ARM_LENGTH * jnp.stack([jnp.cos(phi1), jnp.sin(phi1)])
    p3 = p2 + UPPER_ARM_LENGTH * jnp.stack([jnp.cos(phi2), jnp.sin(phi2)])
    return jnp.stack([p1, p2, p3]) * jnp.array([1.0, -1.0])


def lamp49_from_angles(angles: Real[ArrayLike, "3"]) -> Float[Array, "49 2"]:
    """The noise-free 49-landmark lamp for given joint angles (Heap 1998, §4.4.1, Fig. 4.7).

    **Arguments:**
    - `angles`: `(3,)` radians `[a1, a2, a3]` (lamp frame, y up, counter-clockwise, each
      relative to its parent part).

    **Returns:** `(49, 2)` float32 landmarks with y pointing down (see the module docstring).
    """
    angles = _check_angles(angles)
    phi1 = angles[0]
    phi2 = phi1 + angles[1]
    phi3 = phi2 + angles[2]
    pivots_up = lamp49_pivots(angles) * jnp.array([1.0, -1.0])
    lamp_up = jnp.concatenate(
        [
            jnp.asarray(_BASE),
            _place(_LOWER_ARM, pivots_up[0], phi1),
            _place(_UPPER_ARM, pivots_up[1], phi2),
            _place(_HEAD, pivots_up[2], phi3),
        ]
    )
    return lamp_up * jnp.array([1.0, -1.0])


def _check_ranges(angle_ranges) -> np.ndarray:
    try:
        ranges = np.asarray(angle_ranges, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"angle_ranges: expected three (low, high) pairs in degrees, got {angle_ranges!r}"
        ) from None
    if ranges.shape != (3, 2):
        raise ValueError(
            f"angle_ranges: expected three (low, high) pairs, shape (3, 2), got {ranges.shape}"
        )
    if not np.all(np.isfinite(ranges)) or np.any(ranges[:, 0] > ranges[:, 1]):
        raise ValueError(f"angle_ranges: expected finite pairs with low <= high, got {ranges}")
    return ranges


def _range_bounds(ranges: np.ndarray):
    """Degree ranges as float32 radian bounds `(low (3,), high (3,))`."""
    deg = math.pi / 180.0
    low = jnp.asarray(ranges[:, 0] * deg, dtype=jnp.float32)
    high = jnp.asarray(ranges[:, 1] * deg, dtype=jnp.float32)
    return low, high


def lamp49(
    key,
    n_examples: int = 500,
    noise: Real[ArrayLike, ""] = 0.0,
    angle_ranges=LAMP49_ANGLE_RANGES,
) -> LampSet:
    """A synthetic 49-landmark lamp training set, pivot angles uniform (Heap 1998, §4.4.1).

    **Arguments:**
    - `key`: a `jax.random` key.
    - `n_examples`: number of shapes `E` (the thesis used 500).
    - `noise`: standard deviation of Gaussian landmark noise in pixels (`>= 0`; may be traced).
    - `angle_ranges`: three `(low, high)` pairs in DEGREES for `[a1, a2, a3]`.

    **Returns:** a `LampSet(shapes (E, 49, 2), angles (E, 3) radians)`.
    """
    key = check_key(key, "key")
    n_examples = check_positive_int(n_examples, "n_examples")
    if not is_tracer(noise):
        noise = check_positive_float(noise, "noise", allow_zero=True)
    ranges = _check_ranges(angle_ranges)
    low, high = _range_bounds(ranges)
    return _lamp49(key, jnp.asarray(noise, dtype=jnp.float32), low, high, n_examples)


@functools.partial(jax.jit, static_argnames=("n_examples",))
def _lamp49(key, noise, low, high, n_examples: int) -> LampSet:
    k_angles, k_noise = jax.random.split(key)
    angles = low + (high - low) * jax.random.uniform(k_angles, (n_examples, 3))
    clean = jax.vmap(lamp49_from_angles)(angles)
    shapes = clean + noise * jax.random.normal(k_noise, clean.shape)
    return LampSet(shapes, angles)


@functools.partial(jax.jit, static_argnames=("n",))
def _valid_lamp49(key, low, high, n: int):
    angles = low + (high - low) * jax.random.uniform(key, (n, 3))
    return jax.vmap(lamp49_from_angles)(angles)


def sample_valid_lamp49(key, n: int, angle_ranges=LAMP49_ANGLE_RANGES) -> Float[Array, "n 49 2"]:
    """Fresh noise-free valid lamp shapes: the ground truth for specificity (Heap 1998, §4.4.1).

    **Arguments:**
    - `key`: a `jax.random` key.
    - `n`: number of shapes.
    - `angle_ranges`: three `(low, high)` pairs in DEGREES, as for `lamp49`.

    **Returns:** `(n, 49, 2)` float32 shapes.
    """
    key = check_key(key, "key")
    n = check_positive_int(n, "n")
    ranges = _check_ranges(angle_ranges)
    low, high = _range_bounds(ranges)
    return _valid_lamp49(key, low, high, n)
