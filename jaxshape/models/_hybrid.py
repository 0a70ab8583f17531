"""The Cartesian-Polar Hybrid PDM (Heap 1998, Chapter 3)."""

from __future__ import annotations

import equinox as eqx
import jax
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_points, check_shape
from ._base import AbstractShapeModel
from ._mapping import CARTESIAN, HybridMapping
from ._pdm import PDM, prepare_shapes


@eqx.filter_jit
def _batch_forward(mapping, shapes):
    return jax.vmap(mapping.forward)(shapes)


@eqx.filter_jit
def _inverse(mapping, q):
    """`mapping.inverse` compiled (once per mapping and size): run op by op, its per-level
    gathers and scatters each compile and dispatch on their own."""
    return mapping.inverse(q)


class HybridPDM(AbstractShapeModel):
    """A PDM in Cartesian-polar hybrid coordinates (Heap 1998, §3.2).

    Every training shape is reparameterised by a `HybridMapping` `q = P(x)` (polar
    landmarks as `(r, R_p θ)` about their centre, angles from their axis reference, arc-length
    scaled so PCA sees comparable units, §3.2.1), and a linear PDM is fitted to the `q`.
    An instance is generated in two stages: `q = q̄ + P b` (eq 2.2), then `x = P⁻¹(q)`,
    landmarks placed in dependency order. Pivoting parts therefore move on arcs: along every
    mode a polar landmark keeps its distance from its pivot (up to the linear model's change
    in `r`).

    **Fields:**
    - `mean`: `(N, d)` the Cartesian shape of `b = 0`, `P⁻¹(q̄)`.
    - `mapping`: the calibrated `HybridMapping`.
    - `linear`: the linear PDM in `q` space (its `mean` is `q̄`, its modes act on `q`).
    - `weights`: the alignment weights of the training shapes (see `fit`), or None.
    - `residual_method`: how `residual_to_params` maps landmark movements into `q` (static):
      `"exact"` (the linearisation of the map, references' movements included) or
      `"thesis"` (eq 3.10 as printed: each landmark's own movement about its centre, 2D
      only). ASM search is more stable with `"thesis"` when polar parts hang off each other
      (a small movement of a reference landmark turns every landmark measured from it).
    """

    mean: Float[Array, "N d"]
    mapping: HybridMapping
    linear: PDM
    weights: Float[Array, " N"] | None = None
    residual_method: str = eqx.field(static=True, default="exact")

    def __check_init__(self):
        if self.residual_method not in ("exact", "thesis"):
            raise ValueError(f"residual_method: expected 'exact' or 'thesis', got "
                             f"{self.residual_method!r}")
        if self.residual_method == "thesis" and self.mapping.dim != 2:
            raise ValueError("residual_method: 'thesis' is the 2D eq 3.10; use 'exact' in 3D")

    @classmethod
    def fit(
        cls,
        shapes: ArrayIn,
        mapping,
        variance: float = 0.9,
        *,
        n_modes: int | None = None,
        align: bool = True,
        weights: ArrayIn | str | None = "cartesian",
        limit: str = "box",
        n_sd: float = 3.0,
        residual_method: str = "exact",
    ) -> HybridPDM:
        """Fit a hybrid PDM.

        **Arguments:**
        - `shapes`: `(E, N, d)` training shapes.
        - `mapping`: a `HybridMapping` for `N` landmarks in `d` dimensions (by hand with
          `HybridMapping.create`, or from `models.pivots.compacter` / `annotator`); it is
          calibrated here (`R_p`, angle ranges) on the aligned training set.
        - `weights`: alignment weights. `"cartesian"` (default) aligns on the mapping's
          Cartesian landmarks alone (the rigid root the polar parts hang from): the polar
          parameters do not depend on the alignment's rotation or translation, so this
          minimises what the PCA sees and keeps each example's scale, and so every arm's
          length, consistent; it falls back to uniform weights when fewer than `d`
          landmarks are Cartesian. `None` is uniform; or give `(N,)` weights.
        - `variance`, `n_modes`, `align`, `limit`, `n_sd`: as `PDM.fit`.
        - `residual_method`: `"exact"` or `"thesis"` (see the class docstring).
        """
        if not isinstance(mapping, HybridMapping):
            raise ValueError(f"mapping: expected a HybridMapping, got {type(mapping).__name__}")
        shapes = check_points(shapes, "shapes", rank=3)
        e, n, d = shapes.shape
        if (n, d) != (mapping.n_landmarks, mapping.dim):
            raise ValueError(
                f"mapping: expected a mapping for the shapes' {n} landmarks in {d}D, got one "
                f"built for {mapping.n_landmarks} landmarks in {mapping.dim}D"
            )
        if isinstance(weights, str):
            if weights != "cartesian":
                raise ValueError(
                    f"weights: expected 'cartesian', None or an array, got {weights!r}"
                )
            cart = np.asarray(mapping.kind) == CARTESIAN
            weights = cart.astype(np.float32) if cart.sum() >= d else None
        aligned, weights = prepare_shapes(shapes, align, weights)
        mapping = mapping.calibrate(aligned)
        q = _batch_forward(mapping, aligned)
        linear = PDM.fit(q, variance, n_modes=n_modes, align=False, limit=limit, n_sd=n_sd)
        return cls(mean=_inverse(mapping, linear.mean), mapping=mapping, linear=linear,
                   weights=weights, residual_method=residual_method)

    @property
    def n_params(self) -> int:
        return self.linear.n_params

    @property
    def param_sd(self) -> Float[Array, " t"]:
        return self.linear.sd

    @property
    def eigenvalues(self) -> Float[Array, " K"]:
        """The spectrum of the `q`-space PCA; its sum against the Cartesian PDM's is the share
        of deviation the reparameterisation removes (§3.4.1, Fig 3.6)."""
        return self.linear.eigenvalues

    @property
    def variance_spectrum(self) -> Float[Array, " K"]:
        return self.linear.eigenvalues

    @property
    def alignment_weights(self):
        return self.weights

    def to_params(self, x: Float[Array, "N d"]) -> Float[Array, " t"]:
        check_shape(x, self.mean.shape, "x", "one model-frame shape of ")
        return self.linear.to_params(self.mapping.forward(x))

    def from_params(self, b: Float[Array, " t"]) -> Float[Array, "N d"]:
        return self.mapping.inverse(self.linear.from_params(b))

    def constrain(self, b: Float[Array, " t"]) -> Float[Array, " t"]:
        return self.linear.constrain(b)

    def residual_to_params(self, x: Float[Array, "N d"], dx: Float[Array, "N d"]):
        """`db = Pᵀ M(dx, x)`: landmark movements mapped into the hybrid frame by eq 3.10
        (`HybridMapping.residual`), then projected onto the modes (§3.5)."""
        dq = self.mapping.residual(x, dx, method=self.residual_method)
        return self.linear.residual_to_params(None, dq)
