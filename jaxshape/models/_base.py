"""The one protocol every shape model follows (DESIGN.md, "One protocol for shape models").

A model maps shapes in its own frame (aligned, `(N, d)`) to a parameter vector `b` and back,
and constrains `b` to its valid shape region. Everything downstream (ASM, CONDENSATION, the
metrics, the figures) talks to models only through this protocol, so a new model needs no
change elsewhere. All methods act on one shape; `jax.vmap` them for batches.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from .._validation import as_float_array, check_finite, is_float32
from ..geometry import AbstractSimilarity, align_shapes, estimate_similarity


def check_model(model, n_dims: int, what: str):
    """`model` as a jaxshape shape model of `n_dims`-dimensional landmarks, or a `ValueError`
    naming `model` (`what`: what it is for, e.g. "image search")."""
    if not isinstance(model, AbstractShapeModel):
        raise ValueError(f"model: expected a jaxshape shape model, got {type(model).__name__}")
    if model.n_dims != n_dims:
        raise ValueError(f"model: expected a {n_dims}D model for {what}, got a "
                         f"{model.n_dims}D one")
    return model


def check_params(model, b, name: str = "b", batch_shape: tuple = ()):
    """Shape parameters `b` for `model` checked at an entry point: shape
    `batch_shape + (model.n_params,)`, finite, as strongly typed float32 (passed through when
    already so: no copy, and one compilation of the caller's jitted search whatever the
    input's dtype); zeros when `b` is None. Errors name `name`."""
    if b is None:
        return jnp.zeros(batch_shape + (model.n_params,), jnp.float32)
    b = as_float_array(b, name)
    if b.shape != batch_shape + (model.n_params,):
        raise ValueError(f"{name}: expected shape {batch_shape + (model.n_params,)} (the model "
                         f"has {model.n_params} parameters), got {tuple(b.shape)}")
    check_finite(b, name)
    return b if is_float32(b) else jnp.asarray(b, jnp.float32)


@eqx.filter_jit
def batch_to_params(model, shapes):
    """`model.to_params` over a batch of model-frame shapes, compiled once per model type and
    size (a `jax.jit` of a bound method would compile anew for every fitted model)."""
    return jax.vmap(model.to_params)(shapes)


class AbstractShapeModel(eqx.Module):
    """Base of every shape model.

    Subclasses define `mean`, `n_params`, `param_sd`, `to_params`, `from_params` and
    `constrain`; they inherit `project`, `instance` and `residual_to_params`, and may
    override the latter with something better than the generic version (hybrid models use
    Heap 1998, eq. 3.10). What downstream code may ask a model besides, with the defaults of
    a model that has none: `alignment_weights` (None: uniform), `linear_space` (None),
    `variance_spectrum` (None) and `membership` (`-1`: no patches).
    """

    mean: eqx.AbstractVar[Float[Array, "N d"]]

    @property
    def n_landmarks(self) -> int:
        return self.mean.shape[0]

    @property
    def n_dims(self) -> int:
        return self.mean.shape[1]

    @property
    def alignment_weights(self) -> Float[Array, " N"] | None:
        """The landmark weights that put shapes into this model's frame (None: uniform)."""
        return None

    @property
    def linear_space(self):
        """The global linear PDM (shape space, `x = P b + x̄`) the model is built on, or
        None: what specificity is measured in (`eval.global_space`)."""
        return None

    @property
    def variance_spectrum(self) -> Float[Array, " K"] | None:
        """The variance each parameter explains, largest first (`eval.deviation_spectrum`),
        or None for a model without one."""
        return None

    def membership(self, b: Float[Array, " t"]) -> Int[Array, ""]:
        """The patch `b` belongs to, for patch-to-patch dynamics: `-1` for a model without
        patches (`AbstractPatchModel` overrides it)."""
        del b
        return jnp.int32(-1)

    def align(self, points: Float[Array, "N d"]) -> tuple[Float[Array, "N d"], AbstractSimilarity]:
        """Put an image-frame shape into the model frame as the training shapes were put:
        aligned onto the mean with the model's weights, in the mean's tangent space.
        Returns `(aligned, pose)` with `aligned = pose.apply(points)`."""
        aligned, poses = align_shapes(points[None], self.mean, self.alignment_weights, True)
        return aligned[0], jax.tree.map(lambda leaf: leaf[0], poses)

    @property
    @abc.abstractmethod
    def n_params(self) -> int:
        """The number of shape parameters, `len(b)`."""

    @property
    @abc.abstractmethod
    def param_sd(self) -> Float[Array, " t"]:
        """The training-set standard deviation of each parameter (its natural scale)."""

    @abc.abstractmethod
    def to_params(self, x: Float[Array, "N d"]) -> Float[Array, " t"]:
        """Shape parameters `b` of a shape given in the model frame (nearest point of the
        model's parameterisation)."""

    @abc.abstractmethod
    def from_params(self, b: Float[Array, " t"]) -> Float[Array, "N d"]:
        """The shape (model frame) of parameters `b`."""

    @abc.abstractmethod
    def constrain(self, b: Float[Array, " t"]) -> Float[Array, " t"]:
        """Move `b` into the model's valid shape region."""

    def constrain_many(self, b: Float[Array, "n t"], chunk_size: int = 2048):
        """`constrain` over a batch, `chunk_size` points at a time (`lax.map` with
        `batch_size`): for large batches this keeps the intermediates in cache and runs
        about twice as fast on CPU as one `vmap` over everything."""
        return jax.lax.map(self.constrain, b, batch_size=min(chunk_size, b.shape[0]))

    def project_many(self, x: Float[Array, "n N d"], chunk_size: int = 2048):
        """`project` over a batch of model-frame shapes, in chunks (see `constrain_many`)."""
        return jax.lax.map(self.project, x, batch_size=min(chunk_size, x.shape[0]))

    def project(self, x: Float[Array, "N d"]) -> Float[Array, "N d"]:
        """The nearest valid shape: `from_params(constrain(to_params(x)))`."""
        return self.from_params(self.constrain(self.to_params(x)))

    def instance(self, b: Float[Array, " t"], pose: AbstractSimilarity) -> Float[Array, "N d"]:
        """A model instance in the image frame, Heap (1998) eq. 2.3: `X = M(s, θ)[x(b)] + X_c`."""
        return pose.apply(self.from_params(b))

    def fit_points(
        self, points: Float[Array, "N d"], n_iter: int = 5
    ) -> tuple[Float[Array, " t"], AbstractSimilarity]:
        """Pose and constrained parameters that best fit image-frame points.

        Cootes et al. (1995) §4: from `b = 0`, repeat `n_iter` times: align the model shape
        `x(b)` to `points` (weighted least-squares similarity), map `points` into the model
        frame with the inverse pose, project there and constrain. Returns `(b, pose)` with
        `points ≈ pose.apply(from_params(b))`.
        """

        def step(b, _):
            pose = estimate_similarity(self.from_params(b), points, self.alignment_weights)
            y = pose.inverse().apply(points)
            return self.constrain(self.to_params(y)), None

        b0 = self.constrain(self.to_params(self.mean))
        b, _ = jax.lax.scan(step, b0, None, length=n_iter)
        return b, estimate_similarity(self.from_params(b), points, self.alignment_weights)

    def residual_to_params(
        self, x: Float[Array, "N d"], dx: Float[Array, "N d"]
    ) -> Float[Array, " t"]:
        """The parameter change `db` that best explains a movement `dx` of the landmarks of
        shape `x` (model frame). Generic: the derivative of `to_params` at `x` applied to
        `dx`, `db = (∂b/∂x) dx`, exact for linear models."""
        _, jvp = jax.linearize(self.to_params, x)
        return jvp(dx)

    def mode_shapes(self, mode: int, n_sd_values=(-2.0, -1.0, 0.0, 1.0, 2.0)):
        """Shapes along one parameter at the given multiples of its s.d., the others zero:
        `(len(n_sd_values), N, d)`, as the thesis draws modes of variation (Figs 3.3-3.5)."""
        if not 0 <= mode < self.n_params:
            raise ValueError(f"mode: expected an index in [0, {self.n_params}), got {mode}")
        k = jnp.asarray(n_sd_values, dtype=jnp.float32)
        b = jnp.zeros((k.shape[0], self.n_params), jnp.float32)
        b = b.at[:, mode].set(k * self.param_sd[mode])
        return jax.vmap(self.from_params)(b)
