"""The Polynomial Regression PDM of Sozou et al. (Heap 1998, §2.2.1.2, eq. 2.4)."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_positive_float, check_positive_int, check_shape
from ._base import AbstractShapeModel
from ._pdm import PDM, check_variance_fraction, prepare_shapes


class PolynomialPDM(AbstractShapeModel):
    """Polynomial Regression PDM (PRPDM): Sozou, Cootes, Taylor & Di Mauro, *A non-linear
    generalisation of PDMs using polynomial regression*, Image Vis. Comput. 13(5), 1995.

    Built inside the shape-parameter space `c ∈ R^T` of a linear PDM. At level 1 the
    parameter `s_1` is the first principal component of `c`, and every other direction is a
    polynomial of degree `d` in it (eq. 2.4: `b_j = a_j0 + a_j1 b_1 + ... + a_jd b_1^d`),
    fitted by least squares. The residual deviation from those curves is analysed again in
    the same way (its first principal component `s_2`, polynomials in `s_2`, ...), level after
    level — the "regression" of the name — until the levels hold `variance` of the total.
    An instance is

    `c(s) = Σ_m [ s_m u_m + Σ_k a_mk (s_m / σ_m)^k ]`, `x = x̄ + P c(s)`,

    with `u_m` the unit principal direction of level `m`, `σ_m` the s.d. of its scores and
    `a_mk ∈ R^T` orthogonal to `u_m`. `to_params` finds the nearest point of this surface
    (greedy level-by-level start, then Levenberg-Marquardt with optimistix); `constrain`
    clips each `s_m` to `±n_sd σ_m`.

    **Fields:**
    - `mean`: `(N, d)` mean shape (that of the underlying PDM).
    - `pdm`: the underlying linear PDM.
    - `directions`: `(M, T)` unit vectors `u_m`.
    - `coefficients`: `(M, d + 1, T)` polynomial coefficients `a_mk`.
    - `level_sd`: `(M,)` `σ_m`.
    - `level_variance`: `(M,)` the variance each level removes from the data.
    - `residual_eigenvalues`: the eigenvalues of what the levels leave unexplained (the
      final residual within the PDM's span, then the PDM's discarded modes), descending.
    - `degree`, `n_sd`, `solver_steps`: static settings.
    """

    mean: Float[Array, "N d"]
    pdm: PDM
    directions: Float[Array, "M T"]
    coefficients: Float[Array, "M k T"]
    level_sd: Float[Array, " M"]
    level_variance: Float[Array, " M"]
    residual_eigenvalues: Float[Array, " R"]
    degree: int = eqx.field(static=True, default=2)
    n_sd: float = eqx.field(static=True, default=3.0)
    solver_steps: int = eqx.field(static=True, default=20)

    def __check_init__(self):
        m, t = self.directions.shape
        if self.coefficients.shape != (m, self.degree + 1, t):
            raise ValueError(
                f"coefficients: expected shape {(m, self.degree + 1, t)}, "
                f"got {tuple(self.coefficients.shape)}"
            )
        if t != self.pdm.n_params:
            raise ValueError(f"directions: expected {self.pdm.n_params} columns, got {t}")

    @classmethod
    def fit(
        cls,
        shapes: ArrayIn,
        degree: int = 2,
        variance: float = 0.9,
        *,
        n_levels: int | None = None,
        align: bool = True,
        weights: ArrayIn | None = None,
        pca_variance: float = 0.999,
        n_sd: float = 3.0,
        solver_steps: int = 20,
    ) -> PolynomialPDM:
        """Fit a PRPDM.

        **Arguments:**
        - `shapes`: `(E, N, d)` training shapes.
        - `degree`: polynomial degree `d >= 1` (2 quadratic, 3 cubic).
        - `variance`: add levels until they hold this fraction of the total variance
          (ignored when `n_levels` is given).
        - `n_levels`: exactly this many levels (parameters).
        - `align`, `weights`: as `PDM.fit`.
        - `pca_variance`: variance fraction kept by the underlying linear PDM, whose
          parameter space the regression works in (0.999 keeps all but noise).
        - `n_sd`: each `s_m` is limited to `±n_sd σ_m`.
        - `solver_steps`: Levenberg-Marquardt steps in `to_params`.
        """
        degree = check_positive_int(degree, "degree")
        variance = check_variance_fraction(variance)
        pca_variance = check_variance_fraction(pca_variance, "pca_variance")
        n_sd = check_positive_float(n_sd, "n_sd")
        solver_steps = check_positive_int(solver_steps, "solver_steps")
        aligned, weights = prepare_shapes(shapes, align, weights)
        e = aligned.shape[0]
        pdm = PDM.fit(aligned, pca_variance, align=False, n_sd=n_sd, weights=weights)
        t = pdm.n_params
        if n_levels is not None:
            n_levels = check_positive_int(n_levels, "n_levels")
            if n_levels > t:
                raise ValueError(
                    f"n_levels: expected at most the underlying PDM's {t} modes ({e} examples), "
                    f"got {n_levels}; use fewer levels or more examples"
                )
        if e < degree + 2:
            raise ValueError(
                f"shapes: a degree-{degree} regression needs at least {degree + 2} examples, "
                f"got {e}"
            )
        total = float(np.sum(np.asarray(pdm.eigenvalues, np.float64)))
        resid = np.asarray(jax.vmap(pdm.to_params)(aligned), np.float64)
        dirs, coefs, sds, explained = [], [], [], []
        while len(dirs) < (n_levels or t):
            before = resid.var(axis=0, ddof=1).sum()
            _, _, vt = np.linalg.svd(resid - resid.mean(axis=0), full_matrices=False)
            u = vt[0] * np.sign(vt[0][np.argmax(np.abs(vt[0]))])
            s = resid @ u
            sd = s.std(ddof=1)
            sd = sd if sd > 0 else 1.0
            vander = (s / sd)[:, None] ** np.arange(degree + 1)
            target = resid - s[:, None] * u
            a, *_ = np.linalg.lstsq(vander, target, rcond=None)
            a -= np.outer(a @ u, u)  # exactly orthogonal to u (it is, up to rounding)
            resid = target - vander @ a
            dirs.append(u)
            coefs.append(a)
            sds.append(sd)
            explained.append(before - resid.var(axis=0, ddof=1).sum())
            if n_levels is None and total > 0 and np.sum(explained) / total >= variance - 1e-12:
                break
        resid_eig = np.linalg.eigvalsh(np.cov(resid, rowvar=False).reshape(t, t))[::-1]
        dropped = np.asarray(pdm.eigenvalues, np.float64)[t:]
        residual_eigenvalues = np.sort(np.concatenate([np.clip(resid_eig, 0, None), dropped]))[::-1]
        return cls(
            mean=pdm.mean,
            pdm=pdm,
            directions=jnp.asarray(np.stack(dirs), jnp.float32),
            coefficients=jnp.asarray(np.stack(coefs), jnp.float32),
            level_sd=jnp.asarray(sds, jnp.float32),
            level_variance=jnp.asarray(explained, jnp.float32),
            residual_eigenvalues=jnp.asarray(residual_eigenvalues, jnp.float32),
            degree=degree,
            n_sd=n_sd,
            solver_steps=solver_steps,
        )

    @property
    def n_params(self) -> int:
        return self.directions.shape[0]

    @property
    def alignment_weights(self):
        return self.pdm.weights

    @property
    def linear_space(self):
        return self.pdm

    @property
    def variance_spectrum(self) -> Float[Array, " K"]:
        """The variance each regression level removes, then the residual's eigenvalues."""
        return jnp.concatenate([self.level_variance, self.residual_eigenvalues])

    @property
    def param_sd(self) -> Float[Array, " M"]:
        return self.level_sd

    def pdm_params(self, s: Float[Array, " M"]) -> Float[Array, " T"]:
        """The linear PDM's parameters `c(s)` of PRPDM parameters `s`."""
        powers = (s / self.level_sd)[:, None] ** jnp.arange(self.degree + 1, dtype=s.dtype)
        return s @ self.directions + jnp.einsum("mk,mkt->t", powers, self.coefficients)

    def from_params(self, b: Float[Array, " M"]) -> Float[Array, "N d"]:
        check_shape(b, (self.n_params,), "b", "one parameter vector of ")
        return self.pdm.from_params(self.pdm_params(b))

    def _greedy(self, c):
        def level(resid, m):
            u, a, sd = self.directions[m], self.coefficients[m], self.level_sd[m]
            s = resid @ u
            powers = (s / sd) ** jnp.arange(self.degree + 1, dtype=resid.dtype)
            return resid - s * u - powers @ a, s

        _, s = jax.lax.scan(level, c, jnp.arange(self.n_params))
        return s

    def to_params(self, x: Float[Array, "N d"]) -> Float[Array, " M"]:
        """Nearest-point parameters: minimise `|Pᵀ(x - x̄) - c(s)|²` (equivalently the shape
        distance within the PDM's span) from the greedy level-by-level estimate."""
        c = self.pdm.to_params(x)
        s0 = self._greedy(c)
        solver = optx.LevenbergMarquardt(rtol=1e-6, atol=1e-6)
        sol = optx.least_squares(
            lambda s, _: self.pdm_params(s) - c, solver, s0, max_steps=self.solver_steps,
            throw=False,
        )
        better = jnp.sum((self.pdm_params(sol.value) - c) ** 2) <= jnp.sum(
            (self.pdm_params(s0) - c) ** 2
        )
        return jnp.where(better, sol.value, s0)

    def constrain(self, b: Float[Array, " M"]) -> Float[Array, " M"]:
        lim = self.n_sd * self.level_sd
        return jnp.clip(b, -lim, lim)
