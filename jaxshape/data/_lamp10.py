"""The 10-landmark anglepoise lamp of Heap (1998), §3.4.1 and Fig. 3.1, synthesised.

The thesis captured 30 images of a real lamp and marked 10 landmarks "as defined in Figure
3.1"; the figure is lost, so the labelling below is our reading of it. The lamp is built in a
lamp frame with y pointing UP, then y is flipped to image coordinates (y down) and a random
image pose is applied.

- Base: `0 = (-30, 0)`, `1 = (30, 0)`, `2 = P1 = (0, 20)`.
- Lower arm, length 100 at elevation `a1 ~ U(45°, 135°)` from +x: `4 = P2 = P1 + 100 d(a1)`;
  `3` = the arm's midpoint offset 8 px to the left of the arm direction (a rigid triangle).
- Upper arm, length 90 at relative angle `a2 ~ U(-135°, -45°)`: `6 = P3 = P2 + 90 d(a1 + a2)`;
  `5` = its midpoint offset 8 px to the left.
- Head: a rigid shade whose absolute direction is `β ~ N(-90°, 20°)` (the head "generally remains
  facing in the same direction as the lamp body is moved", §3.4.1); in head coordinates
  (`u` along `β`, `v` to its left) `7 = (15, 10)`, `8 = (40, 20)`, `9 = (40, -20)`. The
  relative head angle is `a3 = β - (a1 + a2)`, wrapped to `[-π, π)`.

The hand-made Cartesian-polar mapping of §3.1 (Fig. 3.1) is `LAMP10_MAPPING`: landmarks 0, 1
and 2 are Cartesian, every other landmark is polar about the pivot that carries it, with the
axis measured from a landmark on the parent part.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float, Real

from .._validation import check_key, check_positive_float, check_positive_int, is_tracer
from ..geometry import Similarity2D

N_LANDMARKS = 10

#: `{landmark: (centre, axis_reference)}` for the polar-mapped landmarks (Heap 1998, §3.1,
#: Fig. 3.1); landmarks 0, 1 and 2 (the base) are Cartesian.
LAMP10_MAPPING: dict[int, tuple[int, int]] = {
    3: (2, 0),
    4: (2, 0),
    5: (4, 2),
    6: (4, 2),
    7: (6, 4),
    8: (6, 4),
    9: (6, 4),
}

#: Landmark pairs to draw as lines: base triangle, the two arm triangles, the shade outline.
LAMP10_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (0, 2), (1, 2),
    (2, 3), (3, 4), (2, 4),
    (4, 5), (5, 6), (4, 6),
    (6, 7), (7, 8), (8, 9), (9, 6),
)  # fmt: skip

_PARTS = ((0, 1, 2), (2, 3, 4), (4, 5, 6), (6, 7, 8, 9))

#: Pairs whose distance is fixed by construction: within the base, within each arm (its two
#: pivots included) and within the head (P3 included).
LAMP10_RIGID_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (p[i], p[j]) for p in _PARTS for i in range(len(p)) for j in range(i + 1, len(p))
)

LOWER_ARM_LENGTH = 100.0
UPPER_ARM_LENGTH = 90.0
SPRING_OFFSET = 8.0
_HEAD_UV = ((15.0, 10.0), (40.0, 20.0), (40.0, -20.0))
_IMAGE_CENTRE = (160.0, 200.0)


class Lamp10Set(NamedTuple):
    """A synthetic 10-landmark lamp training set with its ground truth.

    **Fields:**
    - `shapes`: `(E, 10, 2)` landmarks in image pixels (y down).
    - `angles`: `(E, 3)` radians `[a1, a2, a3]`: lower-arm elevation, upper-arm angle relative
      to the lower arm, head angle relative to the upper arm (all measured in the y-up lamp
      frame, counter-clockwise).
    - `poses`: a `Similarity2D` with a leading `E` axis mapping the flipped lamp frame
      (`lamp10_from_angles`) to the image, before landmark noise.
    """

    shapes: Float[Array, "E 10 2"]
    angles: Float[Array, "E 3"]
    poses: Similarity2D


def _direction(angle):
    return jnp.stack([jnp.cos(angle), jnp.sin(angle)])


def _left(direction):
    return jnp.stack([-direction[1], direction[0]])


def _wrap(angle):
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def lamp10_from_angles(angles: Real[ArrayLike, "3"]) -> Float[Array, "10 2"]:
    """The noise-free 10-landmark lamp for given joint angles, y flipped to point down, no pose.

    Follows our reading of Heap (1998), Fig. 3.1 (see the module docstring).

    **Arguments:**
    - `angles`: `(3,)` radians `[a1, a2, a3]` (lamp frame, y up, counter-clockwise).

    **Returns:** `(10, 2)` float32 landmarks in the lamp frame with y pointing down.
    """
    angles = jnp.asarray(angles, dtype=jnp.float32)
    if angles.shape != (3,):
        raise ValueError(f"angles: expected shape (3,), got {tuple(angles.shape)}")
    a1, a2, a3 = angles[0], angles[1], angles[2]
    p1 = jnp.array([0.0, 20.0])
    d1 = _direction(a1)
    p2 = p1 + LOWER_ARM_LENGTH * d1
    spring1 = p1 + 0.5 * LOWER_ARM_LENGTH * d1 + SPRING_OFFSET * _left(d1)
    d2 = _direction(a1 + a2)
    p3 = p2 + UPPER_ARM_LENGTH * d2
    spring2 = p2 + 0.5 * UPPER_ARM_LENGTH * d2 + SPRING_OFFSET * _left(d2)
    u = _direction(a1 + a2 + a3)
    v = _left(u)
    head = [p3 + hu * u + hv * v for hu, hv in _HEAD_UV]
    lamp_up = jnp.stack(
        [jnp.array([-30.0, 0.0]), jnp.array([30.0, 0.0]), p1, spring1, p2, spring2, p3, *head]
    )
    return lamp_up * jnp.array([1.0, -1.0])


def lamp10(
    key,
    n_examples: int = 30,
    noise: Real[ArrayLike, ""] = 1.0,
    pose_jitter: bool = True,
) -> Lamp10Set:
    """A synthetic training set of the 10-landmark anglepoise lamp (Heap 1998, §3.4.1).

    Joint angles: `a1 ~ U(45°, 135°)`, `a2 ~ U(-135°, -45°)`, absolute head direction
    `β ~ N(-90°, 20°)`. Per example an image pose: translation `(160, 200) + N(0, 10)` px,
    rotation `N(0, 5°)`, scale `1 + N(0, 0.05)`; then Gaussian noise on every landmark.

    **Arguments:**
    - `key`: a `jax.random` key.
    - `n_examples`: number of shapes `E` (the thesis used 30).
    - `noise`: standard deviation of the landmark noise in pixels (`>= 0`; may be traced).
    - `pose_jitter`: if False every pose is the fixed translation `(160, 200)`, scale 1,
      angle 0.

    **Returns:** a `Lamp10Set(shapes, angles, poses)`.
    """
    key = check_key(key, "key")
    n_examples = check_positive_int(n_examples, "n_examples")
    if not is_tracer(noise):
        noise = check_positive_float(noise, "noise", allow_zero=True)
    if not isinstance(pose_jitter, bool):
        raise ValueError(f"pose_jitter: expected True or False, got {pose_jitter!r}")
    return _lamp10(key, jnp.asarray(noise, dtype=jnp.float32), n_examples, pose_jitter)


@functools.partial(jax.jit, static_argnames=("n_examples", "pose_jitter"))
def _lamp10(key, noise, n_examples: int, pose_jitter: bool) -> Lamp10Set:
    # Few, batched draws: each random call is a sizeable piece of compiled code on CPU.
    k_uniform, k_normal, k_noise = jax.random.split(key, 3)
    deg = math.pi / 180.0
    u = jax.random.uniform(k_uniform, (n_examples, 2))
    z = jax.random.normal(k_normal, (n_examples, 5))
    a1 = (45.0 + 90.0 * u[:, 0]) * deg
    a2 = (-135.0 + 90.0 * u[:, 1]) * deg
    beta = (-90.0 + 20.0 * z[:, 0]) * deg
    angles = jnp.stack([a1, a2, _wrap(beta - (a1 + a2))], axis=-1)

    translation = jnp.broadcast_to(jnp.array(_IMAGE_CENTRE), (n_examples, 2))
    scale = jnp.ones(n_examples)
    rotation = jnp.zeros(n_examples)
    if pose_jitter:
        translation = translation + 10.0 * z[:, 1:3]
        rotation = 5.0 * deg * z[:, 3]
        scale = scale + 0.05 * z[:, 4]
    # Built under vmap: Similarity2D's fields are one pose's, the batch axis is added outside.
    poses = jax.vmap(Similarity2D)(translation, scale, rotation)

    def one(pose, ang):
        return pose.apply(lamp10_from_angles(ang))

    clean = jax.vmap(one)(poses, angles)
    shapes = clean + noise * jax.random.normal(k_noise, clean.shape)
    return Lamp10Set(shapes, angles, poses)
