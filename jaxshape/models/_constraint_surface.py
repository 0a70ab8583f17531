"""Bregler & Omohundro's shape-space constraint surfaces (Heap 1998, §2.2.2, eq 2.5), the
baseline the hierarchical PDM improves on."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_key, check_positive_float, check_positive_int
from ._base import batch_to_params
from ._hpdm import _eig_desc, _local_pcas
from ._kmeans import kmeans
from ._patch_model import AbstractPatchModel
from ._patches import Patches
from ._pdm import PDM, check_variance_fraction, prepare_shapes

SPACES = ("shape", "pca")


class ConstraintSurface(AbstractPatchModel):
    """A constraint surface: C. Bregler & S. Omohundro, *Surface learning with applications
    to lip-reading*, NIPS 6 (1994), as Heap (1998) §2.2.2 describes it.

    k-means prototypes `e_i`; for each, a local PCA of its nearest training neighbours;
    each patch an *unbounded* hyperplane of the dimension the cut-off ratio gives (axes whose
    eigenvalue is at least `cutoff_ratio` of the patch's largest); a shape is constrained to

    `C(x) = Σ_i G_i(x) P_i(x) / Σ_i G_i(x)` (eq 2.5),

    `P_i(x)` its projection onto hyperplane `i` and `G_i` a Gaussian centred on the prototype
    whose width "is determined by the local sample density" — the paper gives no formula;
    our rule: `G_i(x) = exp(-|x - e_i|² / (2 σ_i²))` with `σ_i²` the mean squared distance
    from `e_i` to the training points of its neighbourhood (denser samples, narrower
    influence).

    `space="shape"` works in the full shape space as published: internally the PCA with every
    mode, an isometry of the training data's span, so projections and distances are exactly
    those of the `2N`-dimensional space. `space="pca"` works in a global PCA space of `t`
    modes, as the thesis's HPDM does (§4.4.1 compares the two there).

    **Fields:** `mean`, `global_pdm` (the space), `patches` (`Patches`: hyperplane origins and
    axes; `variances` holds the kept eigenvalues, unused by the unbounded projection),
    `width2` (`(k,)` the influence widths `σ_i²`), `space` (static).
    """

    mean: Float[Array, "N d"]
    global_pdm: PDM
    patches: Patches
    width2: Float[Array, " k"]
    space: str = eqx.field(static=True, default="shape")

    @classmethod
    def fit(
        cls,
        key,
        shapes: ArrayIn,
        k: int | None = None,
        overlap: float = 1.5,
        *,
        cutoff_ratio: float = 0.1,
        space: str = "shape",
        variance: float = 0.9,
        align: bool = True,
        weights: ArrayIn | None = None,
        n_init: int = 4,
    ) -> ConstraintSurface:
        """Fit a constraint surface.

        **Arguments:**
        - `key`: a `jax.random` key (k-means).
        - `shapes`: `(E, N, d)` training shapes.
        - `k`: number of prototypes / patches (default `E / 10`).
        - `overlap`: each local PCA uses the `overlap x m_i` training points nearest its
          prototype (`m_i` its cluster size), as for the HPDM, so the two compare like for like.
        - `cutoff_ratio`: a patch keeps the axes whose eigenvalue is at least this fraction
          of its largest (the "arbitrary cut-off point").
        - `space`: `"shape"` (as published) or `"pca"` (a global PCA of `variance`).
        """
        key = check_key(key)
        if space not in SPACES:
            raise ValueError(f"space: expected one of {SPACES}, got {space!r}")
        overlap = check_positive_float(overlap, "overlap")
        cutoff_ratio = check_variance_fraction(cutoff_ratio, "cutoff_ratio")
        aligned, weights = prepare_shapes(shapes, align, weights)
        e = aligned.shape[0]
        k = max(1, e // 10) if k is None else check_positive_int(k, "k")
        if k > e:
            raise ValueError(
                f"k: expected at most one patch per training shape ({e} shapes), got k = {k}"
            )
        frac = 1.0 if space == "shape" else variance
        global_pdm = PDM.fit(aligned, frac, align=False, weights=weights)
        b = batch_to_params(global_pdm, aligned)
        clusters = kmeans(key, b, k, n_init=n_init)
        origin, cov, n = _local_pcas(b, clusters.centres, clusters.labels, overlap, k)
        vals, vecs = _eig_desc(cov)
        mask = vals >= cutoff_ratio * vals[:, :1]
        s = int(jnp.max(jnp.sum(mask, axis=1)))
        mask = mask[:, :s]
        patches = Patches(
            origin=origin,
            axes=jnp.where(mask[:, None, :], vecs[:, :, :s], 0.0),
            variances=jnp.where(mask, vals[:, :s], 0.0),
            mask=mask,
            exemplar=clusters.centres,
            size=n,
        )
        d2 = jnp.sum((clusters.centres[:, None, :] - b[None, :, :]) ** 2, axis=-1)
        rank = jnp.argsort(jnp.argsort(d2, axis=1), axis=1)
        near = rank < n[:, None]
        width2 = jnp.sum(jnp.where(near, d2, 0.0), axis=1) / n.astype(d2.dtype)
        return cls(mean=global_pdm.mean, global_pdm=global_pdm, patches=patches,
                   width2=jnp.maximum(width2, 1e-12), space=space)

    def log_influence(self, b: Float[Array, " t"]) -> Float[Array, " k"]:
        d2 = jnp.sum((b[None, :] - self.patches.exemplar) ** 2, axis=1)
        return -0.5 * d2 / self.width2

    def constrain(self, b: Float[Array, " t"]) -> Float[Array, " t"]:
        """Eq 2.5: the influence-weighted mean of the projections onto every hyperplane."""
        proj = self.patches.from_coordinates(self.patches.coordinates(b))
        w = jax.nn.softmax(self.log_influence(b))
        return w @ proj
