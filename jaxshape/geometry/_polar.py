"""Polar, cylindrical and spherical coordinates relative to reference landmarks
(Heap 1998, §3.2 and §3.6, Fig 3.12).

2D: a point relative to a centre `C`, with angles measured from the direction of an axis
reference `A`. 3D: a local right-handed frame at `C` from a primary axis reference `A` and a
secondary one `B`: `e1 = (A - C)/|A - C|`, `e3 = e1 × (B - C)` normalised (the normal of the
plane C-A-B), `e2 = e3 × e1`. Cylindrical `(ρ, θ, z)` turn about `e3` (a landmark swinging in
the C-A-B plane); spherical `(r, θ, φ)` have azimuth `θ` from `e1` in that plane and
elevation `φ` out of it. Angles are in radians.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

_EPS = 1e-12


def wrap_angle(theta, centre=0.0):
    """`theta` wrapped into `[centre - π, centre + π)`."""
    return jnp.mod(theta - centre + jnp.pi, 2 * jnp.pi) - jnp.pi + centre


def _unit(v):
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v / jnp.maximum(n, _EPS)


def local_frame_3d(
    c: Float[Array, "*b 3"], a: Float[Array, "*b 3"], b: Float[Array, "*b 3"]
) -> Float[Array, "*b 3 3"]:
    """Rows `(e1, e2, e3)` of the local frame at `c` (see the module docstring)."""
    e1 = _unit(a - c)
    e3 = _unit(jnp.cross(e1, b - c))
    e2 = jnp.cross(e3, e1)
    return jnp.stack([e1, e2, e3], axis=-2)


def to_polar(rel: Float[Array, "*b 2"], axis: Float[Array, "*b 2"]) -> Float[Array, "*b 2"]:
    """`(r, θ)` of `rel` (a point minus the centre), `θ` measured from the direction `axis`,
    in `[-π, π)`."""
    r = jnp.linalg.norm(rel, axis=-1)
    theta = jnp.arctan2(rel[..., 1], rel[..., 0]) - jnp.arctan2(axis[..., 1], axis[..., 0])
    return jnp.stack([r, wrap_angle(theta)], axis=-1)


def from_polar(rtheta: Float[Array, "*b 2"], axis: Float[Array, "*b 2"]) -> Float[Array, "*b 2"]:
    """The offset from the centre of polar coordinates `(r, θ)` about the direction `axis`."""
    psi = jnp.arctan2(axis[..., 1], axis[..., 0])
    ang = rtheta[..., 1] + psi
    return rtheta[..., :1] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], axis=-1)


def to_cylindrical(rel: Float[Array, "*b 3"], frame: Float[Array, "*b 3 3"]):
    """`(ρ, θ, z)` of `rel` in the local frame: `ρ` the distance from the `e3` axis, `θ` the
    angle from `e1` about `e3`, `z` the height along `e3`."""
    loc = jnp.einsum("...ij,...j->...i", frame, rel)
    rho = jnp.hypot(loc[..., 0], loc[..., 1])
    theta = jnp.arctan2(loc[..., 1], loc[..., 0])
    return jnp.stack([rho, theta, loc[..., 2]], axis=-1)


def from_cylindrical(q: Float[Array, "*b 3"], frame: Float[Array, "*b 3 3"]):
    """The offset whose cylindrical coordinates `(ρ, θ, z)` in the local frame are `q`: the
    inverse of `to_cylindrical`."""
    loc = jnp.stack([q[..., 0] * jnp.cos(q[..., 1]), q[..., 0] * jnp.sin(q[..., 1]), q[..., 2]],
                    axis=-1)
    return jnp.einsum("...ji,...j->...i", frame, loc)


def to_spherical(rel: Float[Array, "*b 3"], frame: Float[Array, "*b 3 3"]):
    """`(r, θ, φ)`: distance, azimuth from `e1` in the `e1`-`e2` plane, elevation toward `e3`
    in `[-π/2, π/2]`."""
    loc = jnp.einsum("...ij,...j->...i", frame, rel)
    r = jnp.linalg.norm(loc, axis=-1)
    theta = jnp.arctan2(loc[..., 1], loc[..., 0])
    phi = jnp.arctan2(loc[..., 2], jnp.hypot(loc[..., 0], loc[..., 1]))
    return jnp.stack([r, theta, phi], axis=-1)


def from_spherical(q: Float[Array, "*b 3"], frame: Float[Array, "*b 3 3"]):
    """The offset whose spherical coordinates `(r, θ, φ)` in the local frame are `q`: the
    inverse of `to_spherical`."""
    r, theta, phi = q[..., 0], q[..., 1], q[..., 2]
    loc = jnp.stack([r * jnp.cos(phi) * jnp.cos(theta), r * jnp.cos(phi) * jnp.sin(theta),
                     r * jnp.sin(phi)], axis=-1)
    return jnp.einsum("...ji,...j->...i", frame, loc)
