"""The nearest-training-example baseline (Heap 1998, §4.4.1, Fig 4.13)."""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_shape
from ._base import AbstractShapeModel
from ._pdm import prepare_shapes


class NearestExample(AbstractShapeModel):
    """A 'model' that constrains a shape by moving it to the nearest training example.

    The thesis's accuracy baseline (§4.4.1): a model that has memorised the training set but
    learned nothing from it. Its parameters are the interleaved coordinates' deviation from
    the mean, `b = (x - x̄).reshape(-1)`; `constrain` replaces `b` by the nearest (Euclidean)
    training example's.

    **Fields:**
    - `mean`: `(N, d)` mean of the (aligned) training shapes.
    - `examples`: `(E, N*d)` the training examples as parameter vectors.
    - `weights`: the alignment weights of the training shapes, or None.
    """

    mean: Float[Array, "N d"]
    examples: Float[Array, "E D"]
    weights: Float[Array, " N"] | None = None

    def __check_init__(self):
        n, d = self.mean.shape
        if self.examples.ndim != 2 or self.examples.shape[1] != n * d:
            raise ValueError(
                f"examples: expected shape (E, {n * d}), got {tuple(self.examples.shape)}"
            )

    @classmethod
    def fit(cls, shapes: ArrayIn, *, align: bool = True, weights: ArrayIn | None = None):
        """Memorise a training set (aligned by generalised Procrustes unless `align=False`)."""
        aligned, weights = prepare_shapes(shapes, align, weights)
        e, n, d = aligned.shape
        mean = jnp.mean(aligned, axis=0)
        return cls(mean=mean, examples=(aligned - mean).reshape(e, n * d), weights=weights)

    @property
    def n_params(self) -> int:
        return self.examples.shape[1]

    @property
    def param_sd(self) -> Float[Array, " D"]:
        return jnp.std(self.examples, axis=0)

    @property
    def alignment_weights(self):
        return self.weights

    def to_params(self, x: Float[Array, "N d"]) -> Float[Array, " D"]:
        check_shape(x, self.mean.shape, "x", "one model-frame shape of ")
        return (x - self.mean).reshape(-1)

    def from_params(self, b: Float[Array, " D"]) -> Float[Array, "N d"]:
        check_shape(b, (self.n_params,), "b", "one parameter vector of ")
        return self.mean + b.reshape(self.mean.shape)

    def constrain(self, b: Float[Array, " D"]) -> Float[Array, " D"]:
        d2 = jnp.sum((self.examples - b) ** 2, axis=1)
        return self.examples[jnp.argmin(d2)]
