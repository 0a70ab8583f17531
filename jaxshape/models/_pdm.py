"""The linear Point Distribution Model (Cootes et al. 1995; Heap 1998, §2.2.1)."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._validation import (
    ArrayIn,
    check_points,
    check_positive_float,
    check_positive_int,
    check_shape,
    check_weights,
)
from ..geometry import procrustes
from ._base import AbstractShapeModel
from ._pca import n_modes_for_variance, pca
from ._rounding import machine_eps

LIMITS = ("box", "mahalanobis")


def check_variance_fraction(variance, name: str = "variance") -> float:
    try:
        v = float(variance)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a fraction in (0, 1], got {variance!r}") from None
    if not (0.0 < v <= 1.0):
        raise ValueError(f"{name}: expected a fraction in (0, 1], got {variance!r}")
    return v


def prepare_shapes(shapes, align: bool, weights):
    """Validate a training set and its alignment weights, and align it (generalised
    Procrustes) unless told it is aligned. Returns `(aligned, weights)`, the weights as a
    float32 array or None."""
    shapes = check_points(shapes, "shapes", rank=3)
    if shapes.shape[0] < 2:
        raise ValueError(f"shapes: expected at least 2 examples, got {shapes.shape[0]}")
    if weights is not None:
        weights = check_weights(weights, "weights", shapes.shape[1]).astype(jnp.float32)
    if align:
        return procrustes(shapes, weights).aligned, weights
    return shapes, weights


class PDM(AbstractShapeModel):
    """A Point Distribution Model: `x = x̄ + P b` (Heap 1998, eq. 2.2).

    Cootes, Taylor, Cooper & Graham, *Active Shape Models - their training and application*,
    CVIU 61 (1995). The training shapes are aligned by generalised Procrustes, the modes are
    the principal components of their deviations from the mean, and `b_j` is limited to
    `±n_sd √λ_j` (`limit="box"`, the default, 3 s.d.) or to a Mahalanobis radius
    (`limit="mahalanobis"`: `Σ b_j² / λ_j <= n_sd²`, scaled back onto it when outside).

    **Fields:**
    - `mean`: `(N, d)` mean shape (model frame).
    - `modes`: `(N*d, t)` orthonormal variation vectors `p_j` as columns, acting on the
      interleaved vector `x.reshape(-1)` = `(x1, y1, ..., xN, yN)`.
    - `variances`: `(t,)` eigenvalues `λ_j` of the retained modes.
    - `eigenvalues`: `(K,)` the whole spectrum, `K = min(E - 1, N*d)`, for variance curves.
    - `limit`, `n_sd`: the constraint (static).
    - `weights`: `(N,)` the landmark weights the training shapes were aligned with, or None
      (uniform); shapes entering the model frame are aligned the same way.
    """

    mean: Float[Array, "N d"]
    modes: Float[Array, "D t"]
    variances: Float[Array, " t"]
    eigenvalues: Float[Array, " K"]
    limit: str = eqx.field(static=True, default="box")
    n_sd: float = eqx.field(static=True, default=3.0)
    weights: Float[Array, " N"] | None = None

    def __check_init__(self):
        n, d = self.mean.shape
        if self.modes.ndim != 2 or self.modes.shape[0] != n * d:
            raise ValueError(
                f"modes: expected shape ({n * d}, t) for a mean of shape {(n, d)}, "
                f"got {tuple(self.modes.shape)}"
            )
        if self.variances.shape != (self.modes.shape[1],):
            raise ValueError(
                f"variances: expected shape ({self.modes.shape[1]},), "
                f"got {tuple(self.variances.shape)}"
            )
        if self.limit not in LIMITS:
            raise ValueError(f"limit: expected one of {LIMITS}, got {self.limit!r}")

    @classmethod
    def fit(
        cls,
        shapes: ArrayIn,
        variance: float = 0.9,
        *,
        n_modes: int | None = None,
        align: bool = True,
        weights: ArrayIn | None = None,
        limit: str = "box",
        n_sd: float = 3.0,
    ) -> PDM:
        """Fit a PDM to a training set.

        **Arguments:**
        - `shapes`: `(E, N, d)` training shapes, `d` in {2, 3}.
        - `variance`: the fraction in (0, 1] of the total variance the retained modes keep
          (default 0.9); ignored when `n_modes` is given.
        - `n_modes`: keep exactly this many modes, `1 <= n_modes <= min(E - 1, N*d)`.
        - `align`: align the shapes by generalised Procrustes first (default); `False` takes
          them as already aligned.
        - `weights`: optional per-landmark alignment weights (`geometry.landmark_weights`).
        - `limit`, `n_sd`: the constraint on `b` (see the class docstring).

        **Returns:** the fitted `PDM`.
        """
        if limit not in LIMITS:
            raise ValueError(f"limit: expected one of {LIMITS}, got {limit!r}")
        n_sd = check_positive_float(n_sd, "n_sd")
        variance = check_variance_fraction(variance)
        aligned, weights = prepare_shapes(shapes, align, weights)
        e, n, d = aligned.shape
        max_modes = min(e - 1, n * d)
        if n_modes is not None:
            n_modes = check_positive_int(n_modes, "n_modes")
            if n_modes > max_modes:
                raise ValueError(
                    f"n_modes: expected at most {max_modes} modes ({e} examples of {n}x{d} "
                    f"coordinates), got {n_modes}; use fewer modes or more examples"
                )
        result = pca(aligned.reshape(e, n * d))
        t = n_modes if n_modes is not None else n_modes_for_variance(result.variances, variance)
        return cls(
            mean=result.mean.reshape(n, d),
            modes=result.components[:t].T,
            variances=result.variances[:t],
            eigenvalues=result.variances,
            limit=limit,
            n_sd=n_sd,
            weights=weights,
        )

    @property
    def n_params(self) -> int:
        return self.modes.shape[1]

    @property
    def sd(self) -> Float[Array, " t"]:
        """The standard deviation `√λ_j` of each retained mode."""
        return jnp.sqrt(self.variances)

    @property
    def param_sd(self) -> Float[Array, " t"]:
        return self.sd

    @property
    def alignment_weights(self):
        return self.weights

    @property
    def linear_space(self) -> PDM:
        return self

    @property
    def variance_spectrum(self) -> Float[Array, " K"]:
        return self.eigenvalues

    def to_params(self, x: Float[Array, "N d"]) -> Float[Array, " t"]:
        """`b = Pᵀ (x - x̄)`: the least-squares parameters of a model-frame shape."""
        check_shape(x, self.mean.shape, "x", "one model-frame shape of ")
        return self.modes.T @ (x - self.mean).reshape(-1)

    def from_params(self, b: Float[Array, " t"]) -> Float[Array, "N d"]:
        """`x = x̄ + P b` (eq. 2.2)."""
        check_shape(b, (self.n_params,), "b", "one parameter vector of ")
        return self.mean + (self.modes @ b).reshape(self.mean.shape)

    def constrain(self, b: Float[Array, " t"]) -> Float[Array, " t"]:
        """Clip each `b_j` to `±n_sd √λ_j` (box), or scale `b` onto the Mahalanobis radius
        `n_sd` when it lies outside.

        Both are idempotent by construction: a clipped `b` is inside the box exactly, and a
        scaled one is measured again at `n_sd` to within the rounding of `t` squares and a
        sum, which the inside test accepts (`n_sd² (1 + 4 (t + 4) eps)`), so it is not
        scaled twice."""
        if self.limit == "box":
            lim = self.n_sd * self.sd
            return jnp.clip(b, -lim, lim)
        m2 = jnp.sum(b * b / jnp.where(self.variances > 0, self.variances, 1.0))
        rel = 4.0 * (self.n_params + 4) * machine_eps(b, self.variances)
        outside = m2 > self.n_sd**2 * (1.0 + rel)
        factor = jnp.where(outside, self.n_sd / jnp.sqrt(jnp.maximum(m2, 1e-30)), 1.0)
        return b * factor

    def residual_to_params(self, x, dx):
        """`db = Pᵀ dx` (Cootes et al. 1995; Heap 1998, eq. 2.12)."""
        # `dxᵀ P` rather than `Pᵀ dx`: the same product without a transposed copy of `P`,
        # which XLA would otherwise make in every iteration of a compiled ASM loop.
        return dx.reshape(-1) @ self.modes

    def mahalanobis(self, b: Float[Array, " t"]) -> Float[Array, ""]:
        """`√(Σ b_j² / λ_j)`."""
        return jnp.sqrt(jnp.sum(b * b / jnp.where(self.variances > 0, self.variances, 1.0)))
