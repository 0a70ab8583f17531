"""The shared base of the models built on a global PCA with patches in its space: the HPDM
(§4.3) and the Bregler-Omohundro constraint surface (§2.2.2). Both map shapes to `b` with
their global PDM (eqs 4.1-4.2) and differ only in `constrain`; the rest of the protocol is
the global PDM's, forwarded here once."""

from __future__ import annotations

import equinox as eqx
from jaxtyping import Array, Float, Int

from ._base import AbstractShapeModel
from ._patches import Patches
from ._pdm import PDM


class AbstractPatchModel(AbstractShapeModel):
    """A global `PDM` and `Patches` in its space. Subclasses define the fields `mean`,
    `global_pdm`, `patches` and the method `constrain`."""

    global_pdm: eqx.AbstractVar[PDM]
    patches: eqx.AbstractVar[Patches]

    @property
    def k(self) -> int:
        """The number of patches."""
        return self.patches.k

    @property
    def n_params(self) -> int:
        return self.global_pdm.n_params

    @property
    def param_sd(self) -> Float[Array, " t"]:
        return self.global_pdm.sd

    @property
    def alignment_weights(self):
        return self.global_pdm.weights

    @property
    def eigenvalues(self) -> Float[Array, " K"]:
        """The global PCA's whole spectrum."""
        return self.global_pdm.eigenvalues

    @property
    def linear_space(self) -> PDM:
        return self.global_pdm

    @property
    def variance_spectrum(self):
        return self.global_pdm.eigenvalues

    def to_params(self, x: Float[Array, "N d"]) -> Float[Array, " t"]:
        """`b = Pᵀ(x - x̄)` (eq 4.2)."""
        return self.global_pdm.to_params(x)

    def from_params(self, b: Float[Array, " t"]) -> Float[Array, "N d"]:
        """`x = P b + x̄` (eq 4.7)."""
        return self.global_pdm.from_params(b)

    def residual_to_params(self, x, dx):
        return self.global_pdm.residual_to_params(x, dx)

    def membership(self, b: Float[Array, " t"],
                   soft: bool = False) -> Int[Array, ""] | Float[Array, " k"]:
        """The patch a point belongs to (hard: the nearest origin, §4.3.2) or its soft
        membership `(k,)` (normalised Gaussian influences), for the Markov dynamics of
        Chapter 5."""
        return self.patches.soft_membership(b) if soft else self.patches.nearest(b)
