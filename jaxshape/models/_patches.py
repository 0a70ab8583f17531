"""Linear patches in global PCA space: the stage-two constraints of the hierarchical PDM
(Heap 1998, §4.3.2, eqs 4.3-4.6), and the exact nearest point of a hyperellipsoid.

Patches have different dimensions `t_i`; they are stacked padded to the largest, `s`, with a
mask and zero variance on the padding, so one `vmap` serves all patches (DESIGN.md, "ragged
made regular"). Every function here acts on one point `b` of the global PCA space and is
pure: `jax.vmap` it over a batch.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._rounding import machine_eps

_TINY = 1e-30


class Patches(eqx.Module):
    """A padded stack of `k` local PCAs ("linear patches") in a `t`-dimensional space.

    **Fields:**
    - `origin`: `(k, t)` the patch origins `b̄_i` (the local means).
    - `axes`: `(k, t, s)` the local principal axes `P_i` as columns, zero where masked.
    - `variances`: `(k, s)` the local variances `λ_ij`, zero where masked.
    - `mask`: `(k, s)` which axes a patch has (`t_i = mask[i].sum()`).
    - `exemplar`: `(k, t)` the cluster centres `e_i` the patches grew from.
    - `size`: `(k,)` the number of training points each local PCA used (`n_i`).
    """

    origin: Float[Array, "k t"]
    axes: Float[Array, "k t s"]
    variances: Float[Array, "k s"]
    mask: Bool[Array, "k s"]
    exemplar: Float[Array, "k t"]
    size: Int[Array, " k"]

    def __check_init__(self):
        k, t = self.origin.shape
        s = self.variances.shape[1]
        if self.axes.shape != (k, t, s) or self.mask.shape != (k, s):
            raise ValueError(
                f"patches: inconsistent shapes origin {self.origin.shape}, axes "
                f"{self.axes.shape}, variances {self.variances.shape}, mask {self.mask.shape}"
            )

    @property
    def k(self) -> int:
        return self.origin.shape[0]

    @property
    def dims(self) -> Int[Array, " k"]:
        """`t_i`, each patch's dimension."""
        return jnp.sum(self.mask, axis=1)

    def coordinates(self, b: Float[Array, " t"]) -> Float[Array, "k s"]:
        """`y_i = P_iᵀ (b - b̄_i)` for every patch (zero on padded axes).

        Written as one product with all patches' axes side by side, `b @ [P_1 ... P_k]`,
        minus the origins' coordinates, so that under `vmap` it is a single matrix product
        (an einsum per patch runs at a fraction of the speed on CPU)."""
        k, t, s = self.axes.shape
        flat = jnp.transpose(self.axes, (1, 0, 2)).reshape(t, k * s)
        offset = jnp.einsum("kt,kts->ks", self.origin, self.axes)
        return (b @ flat).reshape(k, s) - offset

    def sq_distances(self, b: Float[Array, " t"]) -> Float[Array, " k"]:
        """`|b - b̄_i|²` for every patch, as `|b|² - 2 b·b̄_i + |b̄_i|²` (one matrix product
        under `vmap`), clamped at zero."""
        o2 = jnp.sum(self.origin * self.origin, axis=1)
        return jnp.maximum(jnp.sum(b * b) - 2.0 * (self.origin @ b) + o2, 0.0)

    def from_coordinates(self, y: Float[Array, "k s"]) -> Float[Array, "k t"]:
        """`P_i y_i + b̄_i` for every patch."""
        return jnp.einsum("kts,ks->kt", self.axes, y) + self.origin

    def distances(self, b: Float[Array, " t"]) -> Float[Array, " k"]:
        """Euclidean distance `|b - b̄_i|` to every patch origin."""
        return jnp.sqrt(self.sq_distances(b))

    def nearest(self, b: Float[Array, " t"]) -> Int[Array, ""]:
        """Hard membership: the patch whose origin is nearest (§4.3.2)."""
        return jnp.argmin(self.sq_distances(b))

    def log_influence(self, b: Float[Array, " t"]) -> Float[Array, " k"]:
        """`log G_i(b) = -|b - b̄_i|² / Σ_j λ_ij` (eq 4.6, with the minus sign the printed
        equation lost; Euclidean distance, scaled by each patch's total variance)."""
        return -self.sq_distances(b) / jnp.maximum(jnp.sum(self.variances, axis=1), _TINY)

    def soft_membership(self, b: Float[Array, " t"]) -> Float[Array, " k"]:
        """Soft membership: the normalised influences `G_i(b) / Σ G` (sum to 1)."""
        return jax.nn.softmax(self.log_influence(b))

    def box_limit(self, b: Float[Array, " t"], radius: float) -> Float[Array, "k t"]:
        """`C_i(b) = P_i L_i[P_iᵀ(b - b̄_i)] + b̄_i` for every patch (eqs 4.3-4.4): projected
        onto each patch and clipped to the hypercuboid `±M√λ_ij`."""
        lim = radius * jnp.sqrt(self.variances)
        return self.from_coordinates(jnp.clip(self.coordinates(b), -lim, lim))

    def ellipsoid_limit(self, b: Float[Array, " t"], radius: float, n_iter: int = 12):
        """The exact nearest point of every patch's hyperellipsoid region
        `{P_i y + b̄_i : Σ_j y_j² / λ_ij <= M²}` to `b` (`(k, t)`).

        Within a patch's subspace the nearest point of the hyperellipsoid to `y` is
        `y'_j = y_j λ_j / (λ_j + μ)`, with `μ = 0` when `y` is inside and otherwise the root
        of the secular equation `φ(μ) = Σ_j λ_j y_j² / (λ_j + μ)² = M²` (the Lagrange
        condition). `φ` falls monotonically on `μ >= 0`, and `1/√φ(μ)` is close to linear in
        `μ`, so Newton's method on `h(μ) = 1/√φ(μ) - 1/M` from `μ = 0` converges fast and
        from one side; a fixed number of steps keeps it branch-free under `vmap`.
        """
        y = self.coordinates(b)
        lam = self.variances
        valid = self.mask & (lam > 0)
        y = jnp.where(valid, y, 0.0)
        phi0 = jnp.sum(jnp.where(valid, y * y / jnp.where(valid, lam, 1.0), 0.0), axis=1)
        outside = phi0 > radius**2

        def phi_and_slope(mu):
            denom = jnp.where(valid, lam + mu[:, None], 1.0)
            terms = jnp.where(valid, lam * y * y / denom**2, 0.0)
            phi = jnp.sum(terms, axis=1)
            dphi = -2.0 * jnp.sum(jnp.where(valid, terms / denom, 0.0), axis=1)
            return phi, dphi

        def step(mu, _):
            phi, dphi = phi_and_slope(mu)
            phi = jnp.maximum(phi, _TINY)
            h = jax.lax.rsqrt(phi) - 1.0 / radius
            dh = -0.5 * dphi * phi ** -1.5
            new = mu - h / jnp.where(dh != 0, dh, 1.0)
            return jnp.where(outside, jnp.maximum(new, 0.0), 0.0), None

        mu, _ = jax.lax.scan(step, jnp.zeros(self.k, b.dtype), None, length=n_iter)
        shrink = jnp.where(valid, lam / jnp.where(valid, lam + mu[:, None], 1.0), 0.0)
        y = y * shrink
        # Newton approaches the root from below, so after a fixed number of steps a point may
        # sit a hair outside; scaling it onto the radius keeps every result in its region
        # (and changes a converged one by rounding only)
        m2 = jnp.sum(jnp.where(valid, y * y / jnp.where(valid, lam, 1.0), 0.0), axis=1)
        pull = jnp.where(m2 > radius**2, radius * jax.lax.rsqrt(jnp.maximum(m2, _TINY)), 1.0)
        return self.from_coordinates(y * pull[:, None])

    def rounding_slack(self, b: Float[Array, " t"]) -> Float[Array, " k"]:
        """`δ_i`: a bound on the error of every computed coordinate `y_ij` and of the norm of
        the computed off-subspace residual (`off_subspace`) of a point `b` that lies in patch
        `i`'s subspace: `4 ((t + s + 2) √t eps + s |P_iᵀP_i - I|) (|b| + |b̄_i|)`.

        A point made as `c = P_i y + b̄_i` and measured again carries the rounding of that
        sum and of products over at most `t` terms, each within `t eps` of the magnitudes it
        adds (`√t` times that for the norm of a vector of them), whatever the order or fusion
        of the additions a compiler chooses; the four is a margin. The second term covers axes
        orthonormal only to a coarser precision than the arithmetic (a float32 model used in
        float64). The inside test allows this much, so it accepts every point the projections
        produce, on every machine; in float32 it is about 2e-5 of `|b| + |b̄_i|` for ten
        modes."""
        eps = machine_eps(b, self.origin)
        t, s = self.axes.shape[1], self.axes.shape[2]
        gram = jnp.einsum("kts,ktr->ksr", self.axes, self.axes)
        pair = self.mask[:, :, None] & self.mask[:, None, :]
        defect = jnp.max(jnp.where(pair, jnp.abs(gram - jnp.eye(s, dtype=gram.dtype)), 0.0),
                         axis=(1, 2))
        size = jnp.sqrt(jnp.sum(b * b)) + jnp.sqrt(jnp.sum(self.origin * self.origin, axis=1))
        return 4.0 * ((t + s + 2) * math.sqrt(t) * eps + s * defect) * size

    def off_subspace(self, b: Float[Array, " t"]) -> Float[Array, "k t"]:
        """`(I - P_i P_iᵀ)(b - b̄_i)` for every patch: `b`'s residual off each patch's
        subspace, formed directly, not as `|b - b̄_i|² - |y_i|²`, whose float32 rounding,
        of order `eps (|b| + |b̄_i|)²`, is far above any tolerance on a point's distance
        from a subspace. Written as one product with the `k` projectors side by side
        (`t x kt`, the same for every point, so under `vmap` a single matrix product: a
        batched `P_i y_i` per patch ran at a third of the speed on CPU)."""
        k, t, _ = self.axes.shape
        proj = jnp.eye(t, dtype=self.axes.dtype) - jnp.einsum("kts,krs->ktr", self.axes,
                                                               self.axes)
        flat = jnp.transpose(proj, (1, 0, 2)).reshape(t, k * t)  # each projector symmetric
        return (b @ flat).reshape(k, t) - jnp.einsum("kt,ktr->kr", self.origin, proj)

    def inside(self, b: Float[Array, " t"], radius: float, shape: str = "box") -> Bool[Array, " k"]:
        """Whether `b` lies in each patch's region: in its subspace and within the hypercuboid
        `|y_j| <= M√λ_ij` (`shape="box"`) or the hyperellipsoid `Σ y_j²/λ_ij <= M²`
        (`shape="ellipsoid"`), each to the rounding slack `δ_i` (`rounding_slack`).

        The tolerance is what makes the constraints idempotent by construction: a point that
        `constrain_nearest` or `constrain_exact` has put on a patch's boundary is, measured
        again with any rounding, inside by this test, so constraining it again leaves it
        where it is. For the hyperellipsoid, coordinates each within `δ_i` of a point on it
        have a Mahalanobis radius within `δ_i √(Σ_j 1/λ_ij)` of `M`."""
        y = self.coordinates(b)
        slack = self.rounding_slack(b)
        resid = self.off_subspace(b)
        in_plane = jnp.sum(resid * resid, axis=1) <= slack**2
        lam = jnp.where(self.mask, self.variances, 1.0)
        if shape == "box":
            within = jnp.all(jnp.abs(y) <= radius * jnp.sqrt(lam) + slack[:, None], axis=1)
        else:
            rel = 4.0 * (self.axes.shape[2] + 4) * machine_eps(b, self.origin)
            spread = jnp.sqrt(jnp.sum(jnp.where(self.mask, 1.0 / lam, 0.0), axis=1))
            m2 = jnp.sum(jnp.where(self.mask, y * y / lam, 0.0), axis=1)
            within = m2 <= (radius * (1.0 + rel) + slack * spread) ** 2
        return within & in_plane

    def constrain_nearest(self, b, radius: float):
        """Nearest patch (by origin), hypercuboid limiter (§4.3.2, eqs 4.3-4.4).

        A point already inside some patch's region is left where it is. The thesis's rule
        alone (always constrain into the nearest-origin patch) would move such a point when
        another patch's origin is nearer, so constraining twice could move a shape twice; with
        this check the valid region is the union of the patches' regions and the constraint
        is idempotent, as §4.3.2 intends ("a concrete divide between valid and invalid")."""
        i = self.nearest(b)
        lim = radius * jnp.sqrt(self.variances[i])
        y = jnp.clip(self.axes[i].T @ (b - self.origin[i]), -lim, lim)
        c = self.axes[i] @ y + self.origin[i]
        return jnp.where(jnp.any(self.inside(b, radius, "box")), b, c)

    def constrain_gaussian(self, b, radius: float, cutoff: float = 0.1):
        """Gaussian combination of every patch's hypercuboid-limited projection (eq 4.5),
        terms whose influence is under `cutoff` of the largest dropped (§4.3.2)."""
        log_g = self.log_influence(b)
        keep = log_g >= jnp.max(log_g) + jnp.log(cutoff)
        w = jnp.where(keep, jnp.exp(log_g - jnp.max(log_g)), 0.0)
        return (w @ self.box_limit(b, radius)) / jnp.sum(w)

    def constrain_exact(self, b, radius: float, n_iter: int = 12):
        """Nearest patch (by origin), exact nearest point of its hyperellipsoid; a point
        already inside some patch's hyperellipsoid is left where it is (see
        `constrain_nearest`)."""
        i = self.nearest(b)
        one = jax.tree.map(lambda leaf: leaf[i][None], self)
        c = one.ellipsoid_limit(b, radius, n_iter)[0]
        return jnp.where(jnp.any(self.inside(b, radius, "ellipsoid")), b, c)

    def constrain_exact_union(self, b, radius: float, n_iter: int = 12):
        """The exact nearest point of the union of all patches' hyperellipsoids (the whole
        valid shape region, not just the nearest patch's): every patch's exact projection,
        the closest kept; a point already inside some patch's hyperellipsoid is left where it
        is. `k` times the work of `constrain_exact`."""
        cand = self.ellipsoid_limit(b, radius, n_iter)
        c = cand[jnp.argmin(jnp.sum((cand - b[None, :]) ** 2, axis=1))]
        return jnp.where(jnp.any(self.inside(b, radius, "ellipsoid")), b, c)
