r"""The tracker's state: particles as one pytree with a leading axis (Heap 1998, §2.2.4, §5.3).

A particle's state is a flat vector `s = (t_x, t_y, log s, θ, b_1 ... b_t)`: the pose of the
model instance in the image (`jaxshape.geometry.Similarity2D`, its scale as a logarithm so
that additive noise keeps it positive) followed by the shape model's parameters `b`. The
second-order (auto-regressive) dynamics of Blake and Isard need the previous frame's state as
well, so a particle carries `s_prev`; the Markov dynamics of §5.2 carry the patch the shape is
in as an integer leaf.

`Particles` holds one particle (`s` of shape `(d,)`) or a population (`(P, d)`); the dynamics
propagate one particle and are `vmap`-ed over the population.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from .._validation import as_float_array, check_finite, check_shape
from ..geometry import Similarity2D

POSE_DIM = 4
"""The pose part of the state vector: `(t_x, t_y, log s, θ)`."""


class Particles(eqx.Module):
    """One particle, or a population with a leading axis `P` on every leaf.

    **Fields:**
    - `s`: `(..., d)` the state vector `(t_x, t_y, log s, θ, b)`, `d = 4 + t`.
    - `s_prev`: `(..., d)` the previous frame's state (for second-order dynamics; equal to
      `s` when a population is initialised).
    - `patch`: `(...)` int32, the HPDM patch of the shape (`-1` where a model has none).
    """

    s: Float[Array, "*P d"]
    s_prev: Float[Array, "*P d"]
    patch: Int[Array, "*P"]

    @property
    def b(self) -> Float[Array, "*P t"]:
        return self.s[..., POSE_DIM:]

    @property
    def pose(self) -> Similarity2D:
        return pose_of(self.s)


def state_vector(pose: Similarity2D, b: Float[Array, "*P t"]) -> Float[Array, "*P d"]:
    """`(t_x, t_y, log s, θ, b)` from a pose and shape parameters (batched alike)."""
    t = jnp.asarray(pose.translation, jnp.float32)
    scale = jnp.asarray(pose.scale, jnp.float32)
    angle = jnp.asarray(pose.angle, jnp.float32)
    b = jnp.asarray(b, jnp.float32)
    return jnp.concatenate(
        [t, jnp.log(scale)[..., None], angle[..., None], b], axis=-1
    )


def pose_of(s: Float[Array, "*P d"]) -> Similarity2D:
    """The pose part of state vectors, as a `Similarity2D` (with batched leaves for a
    batch of states, as `vmap` would give; `shapes_of` poses a batch without building one)."""
    return Similarity2D(s[..., 0:2], jnp.exp(s[..., 2]), s[..., 3])


def shapes_of(model, s: Float[Array, "*P d"]) -> Float[Array, "*P N 2"]:
    """The model instances in the image, `pose.apply(model.from_params(b))`, for state
    vectors of any batch shape (the model through the shape-model protocol)."""
    flat = s.reshape(-1, s.shape[-1])
    x = eqx.filter_vmap(model.from_params)(flat[:, POSE_DIM:])  # (B, N, 2)
    scale, angle = jnp.exp(flat[:, 2:3]), flat[:, 3:4]
    c, sn = jnp.cos(angle), jnp.sin(angle)
    xs = scale * (c * x[..., 0] - sn * x[..., 1])
    ys = scale * (sn * x[..., 0] + c * x[..., 1])
    out = jnp.stack([xs + flat[:, 0:1], ys + flat[:, 1:2]], axis=-1)
    return out.reshape(s.shape[:-1] + out.shape[1:])


def particles(s: Float[Array, "*P d"], patch: Int[Array, "*P"] | None = None) -> Particles:
    """A population at rest (`s_prev = s`), with `patch` (default `-1`: none).

    `s` must be finite and at least 1-D (its last axis is the state); `patch`, when given,
    has `s`'s shape without that axis."""
    s = as_float_array(s, "s")
    if s.ndim < 1 or s.shape[-1] < 1:
        raise ValueError(f"s: expected states of shape (..., d) with d >= 1, got {s.shape}")
    check_finite(s, "s")
    if patch is None:
        patch = jnp.full(s.shape[:-1], -1, jnp.int32)
    check_shape(patch, s.shape[:-1], "patch", "one patch index per state, ")
    return Particles(s, s, jnp.asarray(patch, jnp.int32))


class AbstractDynamics(eqx.Module):
    """A model of how the state moves from one frame to the next: the propagation function
    `P(s)` of CONDENSATION (Heap 1998, §2.2.4 step 2(b)ii), a sample from
    `p(s_{t+1} | s_t, s_{t-1})`.

    Subclasses implement `propagate(key, particle) -> particle` for ONE particle (`s` of
    shape `(d,)`): the new particle has `s_prev` = the old `s`, its new `s`, and its new
    `patch`. Pure and jit-able; CONDENSATION `vmap`s it over the population with one key
    per particle. `dim` is `d = 4 + t`."""

    @property
    @abc.abstractmethod
    def dim(self) -> int:
        """`d = 4 + t`, the dimension of the state this dynamics moves."""

    @abc.abstractmethod
    def propagate(self, key, particle: Particles) -> Particles:
        """One draw of the next state of ONE particle (see the class docstring)."""

    def propagate_many(self, key, population: Particles) -> Particles:
        """`propagate` over a population `(P, d)`, one key per particle."""
        keys = jax.random.split(key, population.s.shape[0])
        return eqx.filter_vmap(self.propagate)(keys, population)
