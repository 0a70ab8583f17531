"""Similarity transforms in 2D and 3D, and their closed-form weighted estimation.

A similarity maps a point `x` to `s R x + t` (scale `s > 0`, rotation `R`, translation `t`);
reflections are excluded. Transforms are small pytrees (equinox Modules), so a population of
poses is the same Module with a leading batch axis on every leaf.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, as_float_array, check_finite, check_shape, is_float32


class AbstractSimilarity(eqx.Module):
    """What every similarity transform offers: its matrix `s R`, `apply`, `inverse`, `compose`."""

    translation: eqx.AbstractVar[Array]
    scale: eqx.AbstractVar[Array]

    @property
    @abc.abstractmethod
    def matrix(self) -> Array:
        """The linear part `s R`."""

    def apply(self, points: Float[Array, "*batch d"]) -> Float[Array, "*batch d"]:
        """Map points (any leading axes, last axis spatial): `s R x + t`."""
        return points @ self.matrix.T + self.translation

    def apply_vectors(self, vectors: Float[Array, "*batch d"]) -> Float[Array, "*batch d"]:
        """Map displacements (no translation): `s R v`."""
        return vectors @ self.matrix.T


class Similarity2D(AbstractSimilarity):
    """A 2D similarity `x -> s R(angle) x + t` (Heap 1998, eq. 2.3: `M(s, θ)[x] + X_c`).

    **Fields:**
    - `translation`: `(2,)`, the image position of the model frame's origin.
    - `scale`: scalar `s > 0`.
    - `angle`: scalar rotation θ in radians, counter-clockwise in the (x, y) axes as given
      (with image y pointing down this turns clockwise on screen).
    """

    translation: Float[Array, "2"]
    scale: Float[Array, ""]
    angle: Float[Array, ""]

    @classmethod
    def identity(cls) -> Similarity2D:
        return cls(jnp.zeros(2), jnp.asarray(1.0), jnp.asarray(0.0))

    @classmethod
    def create(cls, translation=(0.0, 0.0), scale=1.0, angle=0.0) -> Similarity2D:
        """Build from plain numbers (float32 arrays)."""
        return cls(
            jnp.asarray(translation, dtype=jnp.float32),
            jnp.asarray(scale, dtype=jnp.float32),
            jnp.asarray(angle, dtype=jnp.float32),
        )

    @property
    def rotation(self) -> Float[Array, "2 2"]:
        c, s = jnp.cos(self.angle), jnp.sin(self.angle)
        return jnp.stack([jnp.stack([c, -s]), jnp.stack([s, c])])

    @property
    def matrix(self) -> Float[Array, "2 2"]:
        return self.scale * self.rotation

    def apply_vectors(self, vectors: Float[Array, "*batch 2"]) -> Float[Array, "*batch 2"]:
        """`s R v`, written out elementwise rather than as a product with the 2x2 matrix: XLA
        on CPU runs even a `(N, 2) x (2, 2)` product as a kernel of its own, while these
        multiply-adds fuse with their neighbours. A single-shape ASM search iteration went
        from 43 kernels to 35 (`benchmarks/perf_fitness.py` counts them) and the search ran
        about 15% faster (a one-off comparison with the matrix form, in one process)."""
        a, b = self.scale * jnp.cos(self.angle), self.scale * jnp.sin(self.angle)
        x, y = vectors[..., 0], vectors[..., 1]
        return jnp.stack([a * x - b * y, b * x + a * y], axis=-1)

    def apply(self, points: Float[Array, "*batch 2"]) -> Float[Array, "*batch 2"]:
        """`s R x + t` (elementwise, as `apply_vectors`)."""
        return self.apply_vectors(points) + self.translation

    def inverse(self) -> Similarity2D:
        inv_scale = 1.0 / self.scale
        inv = Similarity2D(jnp.zeros_like(self.translation), inv_scale, -self.angle)
        return Similarity2D(-inv.apply_vectors(self.translation), inv_scale, -self.angle)

    def compose(self, other: Similarity2D) -> Similarity2D:
        """`self ∘ other`: apply `other` first, then `self`."""
        return Similarity2D(
            self.apply(other.translation), self.scale * other.scale, self.angle + other.angle
        )


def check_similarity2d(pose, name: str = "pose", *, batch: bool = False) -> Similarity2D:
    """`pose` checked at an entry point: a `Similarity2D` whose translation is `(2,)` and
    whose scale and angle are scalars (with `batch`, every leaf has one more leading axis
    `P`), finite, with scale > 0. Returns it with strongly typed float32 leaves (through the
    pytree, so a batched pose skips `__init__`; one compilation of the caller's jitted search
    whatever the input's dtypes). Each leaf is read on the host once, and a pose whose leaves
    are float32 already is returned as it is: the checks cost a fraction of a single-shape
    search. Errors name `name` and the leaf."""
    if not isinstance(pose, Similarity2D):
        raise ValueError(f"{name}: expected a jaxshape.geometry.Similarity2D, got "
                         f"{type(pose).__name__}")
    fields = ("translation", "scale", "angle")
    leaves = [as_float_array(getattr(pose, f), f"{name}.{f}") for f in fields]
    lead = leaves[1].shape if batch else ()
    if batch and len(lead) != 1:
        raise ValueError(f"{name}: expected poses with one leading axis, got scale of shape "
                         f"{tuple(lead)}")
    for leaf, want, f in zip(leaves, (lead + (2,), lead, lead), fields):
        if leaf.shape != want:
            raise ValueError(f"{name}.{f}: expected shape {want}, got {tuple(leaf.shape)}")
    host = [check_finite(leaf, f"{name}.{f}") for leaf, f in zip(leaves, fields)]
    if host[1] is not None and not (host[1] > 0).all():
        raise ValueError(f"{name}.scale: expected > 0, got {host[1]}")
    leaves = [v if is_float32(v) else jnp.asarray(v, jnp.float32) for v in leaves]
    if all(v is getattr(pose, f) for v, f in zip(leaves, fields)):
        return pose
    return jax.tree.unflatten(jax.tree.structure(pose), leaves)


class Similarity3D(AbstractSimilarity):
    """A 3D similarity `x -> s R x + t` with `R` a proper rotation matrix (det R = +1).

    **Fields:**
    - `translation`: `(3,)`.
    - `scale`: scalar `s > 0`.
    - `rotation`: `(3, 3)` rotation matrix.
    """

    translation: Float[Array, "3"]
    scale: Float[Array, ""]
    rotation: Float[Array, "3 3"]

    @classmethod
    def identity(cls) -> Similarity3D:
        return cls(jnp.zeros(3), jnp.asarray(1.0), jnp.eye(3))

    @classmethod
    def create(cls, translation=(0.0, 0.0, 0.0), scale=1.0, rotation=None) -> Similarity3D:
        rot = jnp.eye(3) if rotation is None else jnp.asarray(rotation, dtype=jnp.float32)
        return cls(
            jnp.asarray(translation, dtype=jnp.float32), jnp.asarray(scale, dtype=jnp.float32), rot
        )

    @property
    def matrix(self) -> Float[Array, "3 3"]:
        return self.scale * self.rotation

    def inverse(self) -> Similarity3D:
        rot_t = self.rotation.T
        inv_scale = 1.0 / self.scale
        return Similarity3D(-inv_scale * (rot_t @ self.translation), inv_scale, rot_t)

    def compose(self, other: Similarity3D) -> Similarity3D:
        """`self ∘ other`: apply `other` first, then `self`."""
        return Similarity3D(
            self.apply(other.translation), self.scale * other.scale, self.rotation @ other.rotation
        )


def rotation_matrix_3d(axis, angle) -> Float[Array, "3 3"]:
    """Rodrigues' rotation by `angle` radians about `axis` (normalised here)."""
    axis = jnp.asarray(axis, dtype=jnp.float32)
    axis = axis / jnp.linalg.norm(axis)
    x, y, z = axis
    k = jnp.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def _weighted_centroid(points, w):
    return jnp.sum(points * w[:, None], axis=0) / jnp.sum(w)


def estimate_similarity(
    source: ArrayIn,
    target: ArrayIn,
    weights: ArrayIn | None = None,
) -> Similarity2D | Similarity3D:
    """The similarity `T` minimising `Σ_i w_i |T(source_i) - target_i|²` in closed form.

    Umeyama (1991) / Arun et al. (1987) with a weight per landmark, reflections excluded. In 2D
    the optimum is the Cootes & Taylor formula `a = Σ w x·y / Σ w |x|²`,
    `b = Σ w (x × y) / Σ w |x|²` on centred points, giving `s = |(a, b)|`, `θ = atan2(b, a)`.
    In 3D the rotation comes from the SVD of the weighted cross-covariance, with the sign of
    the last singular direction fixed so that `det R = +1`. Pure and jit-able; not validated
    (use it under `vmap`). A degenerate source (all landmarks at one point) gives scale 0.

    **Arguments:**
    - `source`, `target`: corresponding points, `(N, 2)` or `(N, 3)`.
    - `weights`: optional non-negative weight per landmark, `(N,)`.

    **Returns:** a `Similarity2D` or `Similarity3D`.
    """
    if np.ndim(source) != 2 or np.shape(source)[1] not in (2, 3):
        raise ValueError(f"source: expected points of shape (N, 2) or (N, 3), got shape "
                         f"{np.shape(source)}")
    check_shape(target, np.shape(source), "target", "the source's ")
    if weights is not None:
        check_shape(weights, np.shape(source)[:1], "weights", "one weight per landmark, ")
    n, d = source.shape
    w = jnp.ones(n, dtype=source.dtype) if weights is None else weights.astype(source.dtype)
    mu_s = _weighted_centroid(source, w)
    mu_t = _weighted_centroid(target, w)
    xs = source - mu_s
    xt = target - mu_t
    var_s = jnp.sum(w * jnp.sum(xs * xs, axis=-1))
    safe_var = jnp.where(var_s > 0, var_s, 1.0)
    if d == 2:
        a = jnp.sum(w * jnp.sum(xs * xt, axis=-1)) / safe_var
        b = jnp.sum(w * (xs[:, 0] * xt[:, 1] - xs[:, 1] * xt[:, 0])) / safe_var
        scale = jnp.where(var_s > 0, jnp.hypot(a, b), 0.0)
        angle = jnp.arctan2(b, a)
        pose = Similarity2D(jnp.zeros(2, source.dtype), scale, angle)
        return Similarity2D(mu_t - pose.apply_vectors(mu_s), scale, angle)
    if d == 3:
        cov = (xt * w[:, None]).T @ xs
        u, sing, vt = jnp.linalg.svd(cov)
        sign = jnp.sign(jnp.linalg.det(u) * jnp.linalg.det(vt))
        sign = jnp.where(sign == 0, 1.0, sign)
        fix = jnp.concatenate([jnp.ones(2, source.dtype), sign[None].astype(source.dtype)])
        rot = (u * fix) @ vt
        scale = jnp.where(var_s > 0, jnp.sum(sing * fix) / safe_var, 0.0)
        pose = Similarity3D(jnp.zeros(3, source.dtype), scale, rot)
        return Similarity3D(mu_t - pose.apply_vectors(mu_s), scale, rot)
    raise ValueError(f"source: expected points of dimension 2 or 3, got shape {source.shape}")
