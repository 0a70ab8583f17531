"""A fixed body with one pivoting arm: the synthetic pivot-finding data of Heap (1998), §3.4.2.

Fig. 3.10 is lost; this is our reading of it. The body is a rigid rectangle 100 wide and 60
tall centred at the origin; the pivot is at the middle of its right edge, `(50, 0)`. The arm
is a rectangle 80 long and 16 wide lying along the direction of the arm angle, its near end
8 px beyond the pivot (so no arm landmark sits on the pivot). `P // 2` landmarks are spaced
evenly by arc length round the body outline and the rest round the arm outline, each set
offset by half a spacing from the point facing the pivot so that no landmark lands on it.
Coordinates are image pixels (y down), so a positive angle turns the arm clockwise on screen.
The thesis's controls were `P = 32`, `E = 20`.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int, Real

from .._validation import check_key, check_positive_float, check_positive_int, is_tracer

BODY_WIDTH = 100.0
BODY_HEIGHT = 60.0
ARM_LENGTH = 80.0
ARM_WIDTH = 16.0
ARM_GAP = 8.0
PIVOT = (BODY_WIDTH / 2, 0.0)


class PivotingArmSet(NamedTuple):
    """A body + pivoting-arm training set with its ground truth (Heap 1998, §3.4.2).

    **Fields:**
    - `shapes`: `(E, P, 2)` landmarks (y down).
    - `pivot`: `(2,)` the true pivot, `(50, 0)`.
    - `body_index`: `(P // 2,)` int32 indices of the body landmarks (the first `P // 2`).
    - `arm_index`: `(P - P // 2,)` int32 indices of the arm landmarks (the rest).
    - `angles`: `(E,)` the arm angle of each example in radians.
    """

    shapes: Float[Array, "E P 2"]
    pivot: Float[Array, "2"]
    body_index: Int[Array, " Pb"]
    arm_index: Int[Array, " Pa"]
    angles: Float[Array, " E"]


def _outline(corners: np.ndarray, n: int) -> np.ndarray:
    """`n` points evenly by arc length round a closed polygon, the first half a step on."""
    edges = np.roll(corners, -1, axis=0) - corners
    lengths = np.linalg.norm(edges, axis=1)
    cumulative = np.concatenate([[0.0], np.cumsum(lengths)])
    s = (np.arange(n) + 0.5) * cumulative[-1] / n
    edge = np.searchsorted(cumulative, s, side="right") - 1
    t = (s - cumulative[edge]) / lengths[edge]
    return corners[edge] + t[:, None] * edges[edge]


def _templates(n_landmarks: int) -> tuple[np.ndarray, np.ndarray]:
    """Body landmarks, and arm landmarks relative to the pivot at angle 0 (both float32)."""
    w, h = BODY_WIDTH / 2, BODY_HEIGHT / 2
    # Start each outline at the point facing the pivot (body: the pivot itself; arm: its near
    # end's centre), so that with the half-step offset the landmarks straddle the pivot.
    body_corners = np.array([[w, 0.0], [w, h], [-w, h], [-w, -h], [w, -h]])
    near, far, half = ARM_GAP, ARM_GAP + ARM_LENGTH, ARM_WIDTH / 2
    arm_corners = np.array([[near, 0.0], [near, -half], [far, -half], [far, half], [near, half]])
    n_body = n_landmarks // 2
    body = _outline(body_corners, n_body)
    arm = _outline(arm_corners, n_landmarks - n_body)
    return body.astype(np.float32), arm.astype(np.float32)


def pivoting_arm(
    key,
    sigma_a: Real[ArrayLike, ""] = 8.0,
    sigma_n: Real[ArrayLike, ""] = 3.0,
    n_examples: int = 20,
    n_landmarks: int = 32,
) -> PivotingArmSet:
    """Training shapes of a fixed body with one pivoting arm (Heap 1998, §3.4.2, Fig. 3.10).

    The arm angle of each example is Gaussian with mean 0 and standard deviation `σ_a` degrees;
    every landmark gets additive Gaussian noise of standard deviation `σ_n` pixels. Jit- and
    vmap-able over keys, with `sigma_a` and `sigma_n` possibly traced; `n_examples` and
    `n_landmarks` are static.

    **Arguments:**
    - `key`: a `jax.random` key.
    - `sigma_a`: standard deviation of the arm angle in degrees (`>= 0`).
    - `sigma_n`: standard deviation of the landmark noise in pixels (`>= 0`).
    - `n_examples`: number of shapes `E`.
    - `n_landmarks`: total landmarks `P >= 4`; `P // 2` on the body, the rest on the arm.

    **Returns:** a `PivotingArmSet(shapes, pivot, body_index, arm_index, angles)`.
    """
    key = check_key(key, "key")
    n_examples = check_positive_int(n_examples, "n_examples")
    n_landmarks = check_positive_int(n_landmarks, "n_landmarks", minimum=4)
    if not is_tracer(sigma_a):
        sigma_a = check_positive_float(sigma_a, "sigma_a", allow_zero=True)
    if not is_tracer(sigma_n):
        sigma_n = check_positive_float(sigma_n, "sigma_n", allow_zero=True)
    sigma_a = jnp.asarray(sigma_a, dtype=jnp.float32)
    sigma_n = jnp.asarray(sigma_n, dtype=jnp.float32)
    return _pivoting_arm(key, sigma_a, sigma_n, n_examples, n_landmarks)


@functools.partial(jax.jit, static_argnames=("n_examples", "n_landmarks"))
def _pivoting_arm(key, sigma_a, sigma_n, n_examples: int, n_landmarks: int) -> PivotingArmSet:
    body, arm = _templates(n_landmarks)
    k_angle, k_noise = jax.random.split(key)
    angles = (math.pi / 180.0) * sigma_a * jax.random.normal(k_angle, (n_examples,))
    pivot = jnp.array(PIVOT, dtype=jnp.float32)

    def place_arm(angle):
        c, s = jnp.cos(angle), jnp.sin(angle)
        rot = jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])
        return jnp.asarray(arm) @ rot.T + pivot

    arms = jax.vmap(place_arm)(angles)
    bodies = jnp.broadcast_to(jnp.asarray(body), (n_examples, *body.shape))
    clean = jnp.concatenate([bodies, arms], axis=1)
    shapes = clean + sigma_n * jax.random.normal(k_noise, clean.shape)
    n_body = body.shape[0]
    return PivotingArmSet(
        shapes=shapes,
        pivot=pivot,
        body_index=jnp.arange(n_body, dtype=jnp.int32),
        arm_index=jnp.arange(n_body, n_landmarks, dtype=jnp.int32),
        angles=angles,
    )
