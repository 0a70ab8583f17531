"""The Hierarchical PDM (Heap 1998, Chapter 4): a global PCA, then linear patches bounded by
hyperellipsoids in its space."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_key, check_positive_float, check_positive_int
from ._base import batch_to_params
from ._kmeans import kmeans
from ._patch_model import AbstractPatchModel
from ._patches import Patches
from ._pdm import PDM, check_variance_fraction, prepare_shapes

METHODS = ("nearest", "gaussian", "exact", "exact_union")
PATCH_LEARNERS = ("kmeans", "gmm")


# These are jitted (compiled once per size) rather than run op by op, where every slice and
# reduction would compile and dispatch on its own.
@jax.jit
def _eig_desc(cov):
    """Eigen-decomposition of a batch of symmetric matrices, largest first."""
    vals, vecs = jnp.linalg.eigh(cov)
    return jnp.clip(vals[..., ::-1], 0.0, None), vecs[..., ::-1]


@functools.partial(jax.jit, static_argnames=("fraction",))
def _patch_dims(vals, fraction: float):
    """`t_i`: the fewest local modes holding `fraction` of each patch's variance (>= 1)."""
    total = jnp.maximum(jnp.sum(vals, axis=-1, keepdims=True), 1e-30)
    cum = jnp.cumsum(vals, axis=-1) / total
    return jnp.clip(jnp.sum(cum < fraction - 1e-7, axis=-1) + 1, 1, vals.shape[-1])


@functools.partial(jax.jit, static_argnames=("s",))
def _truncated(vals, vecs, dims, s: int):
    """Each patch's first `dims` modes, zero-padded to `s`: `(axes, variances, mask)`."""
    mask = jnp.arange(s)[None, :] < dims[:, None]
    axes = jnp.where(mask[:, None, :], vecs[:, :, :s], 0.0)
    return axes, jnp.where(mask, vals[:, :s], 0.0), mask


def stack_patches(origin, cov, exemplar, size, fraction: float, max_dim: int | None = None):
    """Patches from local means and covariances `(k, t, t)`: axes and variances from the
    eigen-decomposition, each patch keeping the fewest modes that hold `fraction` of its
    variance, padded to the largest such dimension (or `max_dim`)."""
    vals, vecs = _eig_desc(cov)
    dims = _patch_dims(vals, fraction)
    s = int(jnp.max(dims)) if max_dim is None else int(max_dim)
    axes, variances, mask = _truncated(vals, vecs, dims, s)
    return Patches(
        origin=origin,
        axes=axes,
        variances=variances,
        mask=mask,
        exemplar=exemplar,
        size=jnp.asarray(size, jnp.int32),
    )


@functools.partial(jax.jit, static_argnames=("k",))
def _local_pcas(b, centres, labels, overlap, k: int):
    """For each exemplar `e_i`, the local PCA of its `n_i = O m_i` nearest training points
    (§4.3.1 step 5), all patches at once: the neighbour sets are masks over the training
    set, so the means and covariances are weighted sums and one batched eigh."""
    e = b.shape[0]
    members = jnp.sum(labels[None, :] == jnp.arange(k)[:, None], axis=1).astype(b.dtype)
    n = jnp.clip(jnp.round(overlap * members).astype(jnp.int32), 2, e)
    nf = n.astype(b.dtype)
    d2 = jnp.sum((centres[:, None, :] - b[None, :, :]) ** 2, axis=-1)
    rank = jnp.argsort(jnp.argsort(d2, axis=1), axis=1)
    w = (rank < n[:, None]).astype(b.dtype)
    origin = (w @ b) / nf[:, None]
    dev = b[None, :, :] - origin[:, None, :]
    cov = jnp.einsum("ke,ket,kes->kts", w, dev, dev) / (nf[:, None, None] - 1.0)
    return origin, cov, n


class HPDM(AbstractPatchModel):
    """The Hierarchical Point Distribution Model (Heap 1998, §4.3).

    Two levels: a global PCA, exactly a linear PDM, reduces shapes to `b` in its
    `t`-dimensional space (eq 4.1); there the valid shape region is a union of `k` linear
    patches, local PCAs of overlapping neighbourhoods of the training set, each bounded by the
    hyperellipsoid of Mahalanobis radius `M`. `to_params` and `from_params` are the global
    PDM's; `constrain` applies the stage-two constraint (§4.3.2):

    - `"nearest"`: the nearest patch (by origin) with the hypercuboid limiter, eqs 4.3-4.4;
    - `"gaussian"`: the Gaussian-influence combination of eqs 4.5-4.6, terms under 1/10 of
      the largest dropped; not idempotent (§4.3.2);
    - `"exact"`: the nearest patch, and the exact nearest point of its hyperellipsoid
      (secular equation), which the thesis thought too slow;
    - `"exact_union"`: the exact nearest point of the whole region (every patch's).

    `"nearest"`, `"exact"` and `"exact_union"` leave a point already inside some patch's
    region where it is, and are idempotent by construction: constraining a constrained
    point returns it unchanged, whatever the machine's rounding (`Patches.inside`).

    **Fields:**
    - `mean`: `(N, d)`, the global mean shape.
    - `global_pdm`: the global PCA (a `PDM`).
    - `patches`: the linear patches (`Patches`, padded and masked).
    - `method`, `radius`, `cutoff`: the constraint (static).
    """

    mean: Float[Array, "N d"]
    global_pdm: PDM
    patches: Patches
    method: str = eqx.field(static=True, default="nearest")
    radius: float = eqx.field(static=True, default=2.0)
    cutoff: float = eqx.field(static=True, default=0.1)

    def __check_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"method: expected one of {METHODS}, got {self.method!r}")
        if self.patches.origin.shape[1] != self.global_pdm.n_params:
            raise ValueError(
                f"patches: live in a {self.patches.origin.shape[1]}-dimensional space but the "
                f"global PCA has {self.global_pdm.n_params} modes"
            )

    @classmethod
    def fit(
        cls,
        key,
        shapes: ArrayIn,
        k: int | None = None,
        overlap: float = 1.5,
        *,
        variance: float = 0.9,
        n_modes: int | None = None,
        local_variance: float = 0.9,
        radius: float = 2.0,
        method: str = "nearest",
        patch_learner: str = "kmeans",
        align: bool = True,
        weights: ArrayIn | None = None,
        n_init: int = 4,
    ) -> HPDM:
        """Fit an HPDM (Heap 1998, §4.3.1).

        **Arguments:**
        - `key`: a `jax.random` key (k-means initialisation).
        - `shapes`: `(E, N, d)` training shapes.
        - `k`: the number of patches; default `E / 10`, the thesis's first guess.
        - `overlap`: `O`: each patch's local PCA uses the `O m_i` training points nearest its
          exemplar, `m_i` the exemplar's cluster size (default 1.5).
        - `variance` / `n_modes`: the global PCA's size, as `PDM.fit`. The default 0.9 suits
          noisy real data; a noise-free synthetic set whose valid region has a few exact
          dimensions (the 49-landmark lamp has 6) needs them all (`variance=0.999`), or the
          discarded modes alone cost accuracy before any patch is fitted.
        - `local_variance`: each patch keeps the fewest local modes holding this fraction
          of its variance (at least 90% in the thesis).
        - `radius`: `M`, the patches' Mahalanobis radius (2.0).
        - `method`: the default constraint (see the class docstring).
        - `patch_learner`: `"kmeans"` (the thesis) or `"gmm"`: an EM-fitted Gaussian mixture
          (Cootes & Taylor 1999, named in §4.6) whose components are the patches.
        - `align`, `weights`: as `PDM.fit`.
        - `n_init`: k-means restarts (the lowest inertia kept).
        """
        key = check_key(key)
        if method not in METHODS:
            raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
        if patch_learner not in PATCH_LEARNERS:
            raise ValueError(
                f"patch_learner: expected one of {PATCH_LEARNERS}, got {patch_learner!r}"
            )
        overlap = check_positive_float(overlap, "overlap")
        radius = check_positive_float(radius, "radius")
        local_variance = check_variance_fraction(local_variance, "local_variance")
        aligned, weights = prepare_shapes(shapes, align, weights)
        e = aligned.shape[0]
        k = max(1, e // 10) if k is None else check_positive_int(k, "k")
        if k > e:
            raise ValueError(
                f"k: expected at most one patch per training shape ({e} shapes), got k = {k}"
            )
        global_pdm = PDM.fit(aligned, variance, n_modes=n_modes, align=False, weights=weights)
        b = batch_to_params(global_pdm, aligned)
        if patch_learner == "kmeans":
            clusters = kmeans(key, b, k, n_init=n_init)
            origin, cov, n = _local_pcas(b, clusters.centres, clusters.labels, overlap, k)
            patches = stack_patches(origin, cov, clusters.centres, n, local_variance)
        else:
            from ._gmm import fit_gmm

            mix = fit_gmm(key, b, k)
            size = jnp.round(mix.weights * e).astype(jnp.int32)
            patches = stack_patches(mix.means, mix.covariances, mix.means, size, local_variance)
        return cls(mean=global_pdm.mean, global_pdm=global_pdm, patches=patches, method=method,
                   radius=radius)

    def constrain(self, b: Float[Array, " t"], method: str | None = None) -> Float[Array, " t"]:
        """The stage-two constraint; `method` overrides the model's default."""
        method = self.method if method is None else method
        if method == "nearest":
            return self.patches.constrain_nearest(b, self.radius)
        if method == "gaussian":
            return self.patches.constrain_gaussian(b, self.radius, self.cutoff)
        if method == "exact":
            return self.patches.constrain_exact(b, self.radius)
        if method == "exact_union":
            return self.patches.constrain_exact_union(b, self.radius)
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")

    def with_method(self, method: str) -> HPDM:
        """The same model with another default constraint."""
        if method not in METHODS:
            raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
        return HPDM(self.mean, self.global_pdm, self.patches, method, self.radius, self.cutoff)

    def traverse(self, mode: int, values, n_inner: int = 5) -> Float[Array, "n t"]:
        """A shape-space traversal (§4.4.1, Fig 4.11): global parameter `mode` stepped
        through `values`, the others found by constraining with that parameter held fixed
        (alternating `n_inner` times), each step starting from the last. Returns the `b`."""
        if not 0 <= mode < self.n_params:
            raise ValueError(f"mode: expected an index in [0, {self.n_params}), got {mode}")
        values = jnp.asarray(values, jnp.float32)

        def step(b, v):
            def inner(b, _):
                return self.constrain(b.at[mode].set(v)).at[mode].set(v), None

            b, _ = jax.lax.scan(inner, b.at[mode].set(v), None, length=n_inner)
            return b, b

        start = self.constrain(jnp.zeros(self.n_params).at[mode].set(values[0]))
        _, path = jax.lax.scan(step, start, values)
        return path

