"""Gaussian mixtures with full covariances fitted by Expectation-Maximisation (Dempster, Laird
& Rubin 1977): the alternative to k-means for the HPDM's patches that Heap (1998, §4.6) names,
taken by Cootes & Taylor (*A mixture model for representing shape variation*, IVC 17, 1999).

EM runs in one `lax.while_loop` under `jit`. Every density is a log density, every sum over
components a log-sum-exp; each covariance carries `reg_covar * I`, its Cholesky factor is
checked, and a component whose weight collapses keeps its last mean and covariance, so the
fitted arrays stay finite.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jax import lax
from jax.scipy.linalg import solve_triangular
from jax.scipy.special import logsumexp
from jaxtyping import Array, Float, Int

from .._validation import (
    ArrayIn,
    as_float_array,
    check_finite,
    check_key,
    check_positive_float,
    check_positive_int,
)
from ._kmeans import _default_trials, _kmeans, _nearest, _plusplus, check_data, check_k

INITS = ("kmeans", "kmeans++", "random")
_HIGHEST = lax.Precision.HIGHEST


def _component_log_prob(x, log_w, means, chol):
    """`(E, k)`: `log π_i + log N(x_e | μ_i, L_i L_iᵀ)`."""
    d = x.shape[-1]

    def one(mu, L):
        z = solve_triangular(L, (x - mu).T, lower=True)  # (D, E)
        half_logdet = jnp.sum(jnp.log(jnp.diagonal(L)))
        return -0.5 * (d * math.log(2 * math.pi) + jnp.sum(z * z, axis=0)) - half_logdet

    return jax.vmap(one, out_axes=1)(means, chol) + log_w[None, :]


class GaussianMixture(eqx.Module):
    """A Gaussian mixture $p(x) = \\sum_i \\pi_i \\mathcal{N}(x \\mid \\mu_i, \\Sigma_i)$ with
    full covariances, as `fit_gmm` returns it (or built directly from its parameters).

    **Fields:**
    - `weights`: `(k,)` mixing proportions `π_i`, summing to one.
    - `means`: `(k, D)` component means `μ_i`.
    - `covariances`: `(k, D, D)` symmetric positive-definite `Σ_i`.
    - `log_likelihood`: scalar, the total log-likelihood `Σ_e log p(x_e)` of the data it was
      fitted to (NaN when built by hand).
    - `n_iter`: scalar int32, the EM iterations run (0 when built by hand).
    """

    weights: Float[Array, " k"]
    means: Float[Array, "k D"]
    covariances: Float[Array, "k D D"]
    log_likelihood: Float[Array, ""]
    n_iter: Int[Array, ""]

    def __init__(
        self,
        weights: ArrayIn,
        means: ArrayIn,
        covariances: ArrayIn,
        log_likelihood: ArrayIn = float("nan"),
        n_iter: ArrayIn = 0,
    ):
        means = as_float_array(means, "means")
        if means.ndim != 2:
            raise ValueError(f"means: expected shape (k, D), got {tuple(means.shape)}")
        k, d = means.shape
        weights = as_float_array(weights, "weights").astype(means.dtype)
        if weights.shape != (k,):
            raise ValueError(f"weights: expected shape ({k},), got {tuple(weights.shape)}")
        covariances = as_float_array(covariances, "covariances").astype(means.dtype)
        if covariances.shape != (k, d, d):
            raise ValueError(
                f"covariances: expected shape ({k}, {d}, {d}), got {tuple(covariances.shape)}"
            )
        self.weights = weights
        self.means = means
        self.covariances = covariances
        self.log_likelihood = jnp.asarray(log_likelihood, means.dtype)
        self.n_iter = jnp.asarray(n_iter, jnp.int32)

    @property
    def n_components(self) -> int:
        return self.means.shape[0]

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    @property
    def n_free_parameters(self) -> int:
        """`k - 1 + kD + kD(D+1)/2`: weights, means and covariances."""
        k, d = self.means.shape
        return k - 1 + k * d + k * d * (d + 1) // 2

    def _points(self, x, name: str):
        x = as_float_array(x, name).astype(self.means.dtype)
        if x.ndim not in (1, 2) or x.shape[-1] != self.dim:
            raise ValueError(
                f"{name}: expected shape ({self.dim},) or (M, {self.dim}), got {tuple(x.shape)}"
            )
        return x

    def log_prob(self, x: ArrayIn) -> Float[Array, "*M"]:
        """Log density $\\log p(x)$ of each point: `(M, D) -> (M,)`, or `(D,) -> ()`."""
        x = self._points(x, "x")
        return _log_prob(self.weights, self.means, self.covariances, jnp.atleast_2d(x)).reshape(
            x.shape[:-1]
        )

    def responsibilities(self, x: ArrayIn) -> Float[Array, "*M k"]:
        """Posterior component probabilities $p(i \\mid x)$: `(M, D) -> (M, k)`, rows summing
        to one, or `(D,) -> (k,)`."""
        x = self._points(x, "x")
        r = _responsibilities(self.weights, self.means, self.covariances, jnp.atleast_2d(x))
        return r.reshape(x.shape[:-1] + (self.n_components,))

    def bic(self, data: ArrayIn) -> Float[Array, ""]:
        """Bayesian information criterion (Schwarz 1978) on `data` `(E, D)`:
        $-2 \\log L + p \\log E$ with $p = k - 1 + kD + kD(D+1)/2$. Lower is better."""
        x = check_data(data)
        if x.shape[1] != self.dim:
            raise ValueError(f"data: expected shape (E, {self.dim}), got {tuple(x.shape)}")
        log_l = jnp.sum(_log_prob(self.weights, self.means, self.covariances,
                                  x.astype(self.means.dtype)))
        return -2.0 * log_l + self.n_free_parameters * math.log(x.shape[0])

    def sample(self, key, n: int) -> Float[Array, "n D"]:
        """`n` independent draws `(n, D)`: a component by its weight, then `μ_i + L_i z`."""
        key = check_key(key)
        n = check_positive_int(n, "n")
        return _sample(key, self.weights, self.means, self.covariances, n)


def _safe_log_weights(weights):
    return jnp.log(jnp.maximum(weights, jnp.finfo(weights.dtype).tiny))


@jax.jit
def _log_prob(weights, means, covs, x):
    lp = _component_log_prob(x, _safe_log_weights(weights), means, jnp.linalg.cholesky(covs))
    return logsumexp(lp, axis=1)


@jax.jit
def _responsibilities(weights, means, covs, x):
    lp = _component_log_prob(x, _safe_log_weights(weights), means, jnp.linalg.cholesky(covs))
    return jnp.exp(lp - logsumexp(lp, axis=1, keepdims=True))


@functools.partial(jax.jit, static_argnames=("n",))
def _sample(key, weights, means, covs, n: int):
    kc, kz = jax.random.split(key)
    comp = jax.random.categorical(kc, _safe_log_weights(weights), shape=(n,))
    z = jax.random.normal(kz, (n, means.shape[1]), means.dtype)
    chol = jnp.linalg.cholesky(covs)
    return means[comp] + jnp.einsum("nij,nj->ni", chol[comp], z, precision=_HIGHEST)


# --------------------------------------------------------------------------- EM


def _m_step(x, resp, prev_means, prev_covs, prev_chol, reg_covar):
    """Weights, means and regularised covariances from responsibilities `(E, k)`. A component
    with (next to) no responsibility, or whose covariance has no finite Cholesky factor, keeps
    its previous mean / covariance; its weight is floored so its log stays finite."""
    d = x.shape[1]
    eps = 10 * jnp.finfo(x.dtype).eps
    nk = jnp.sum(resp, axis=0)
    alive = nk > eps
    nk_safe = jnp.maximum(nk, eps)
    means = jnp.matmul(resp.T, x, precision=_HIGHEST) / nk_safe[:, None]
    diff = x[None, :, :] - means[:, None, :]  # (k, E, D)
    covs = jnp.einsum("ked,kef->kdf", diff * resp.T[:, :, None], diff, precision=_HIGHEST)
    covs = covs / nk_safe[:, None, None] + reg_covar * jnp.eye(d, dtype=x.dtype)
    covs = 0.5 * (covs + jnp.swapaxes(covs, 1, 2))
    chol = jnp.linalg.cholesky(covs)
    ok = alive & jnp.all(jnp.isfinite(chol), axis=(1, 2))
    means = jnp.where(alive[:, None], means, prev_means)
    covs = jnp.where(ok[:, None, None], covs, prev_covs)
    chol = jnp.where(ok[:, None, None], chol, prev_chol)
    log_w = jnp.log(nk_safe) - jnp.log(jnp.sum(nk_safe))
    return log_w, means, covs, chol


@functools.partial(jax.jit, static_argnames=("k", "init"))
def _fit_gmm(key, data, init_means, k: int, init: str, n_iter, tol, reg_covar):
    centre = jnp.mean(data, axis=0)
    x = data - centre
    e, d = x.shape
    # Fallback for components that never get a covariance of their own: the data's spread.
    spread = jnp.mean(jnp.var(x, axis=0))
    spread = jnp.where(spread > 0, spread, 1.0) + reg_covar
    covs0 = jnp.broadcast_to(spread * jnp.eye(d, dtype=x.dtype), (k, d, d))
    chol0 = jnp.sqrt(spread) * jnp.broadcast_to(jnp.eye(d, dtype=x.dtype), (k, d, d))

    if init == "random":
        resp = jax.random.uniform(key, (e, k), x.dtype)
        resp = resp / jnp.sum(resp, axis=1, keepdims=True)
        means0 = jnp.zeros((k, d), x.dtype)
    else:
        if init == "kmeans":
            means0 = _kmeans(key, x, k, 1, _default_trials(k), 100, 1e-4).centres
        elif init == "kmeans++":
            means0 = _plusplus(key, x, k, _default_trials(k))
        else:  # "means": given initial means
            means0 = init_means - centre
        resp = jax.nn.one_hot(_nearest(x, means0), k, dtype=x.dtype)
    # Each pass is an M-step from the current responsibilities and the E-step that scores the
    # new parameters, so the loop carries the log-likelihood of exactly the parameters it
    # returns and the graph holds one copy of each step. Pass 0 is the initialisation.
    def cond(state):
        *_, ll_prev, ll, it = state
        return (it <= n_iter) & ((it < 2) | (jnp.abs(ll - ll_prev) >= tol))

    def body(state):
        (_, means, covs, chol), resp, _, _, ll, it = state
        params = _m_step(x, resp, means, covs, chol, reg_covar)
        lp = _component_log_prob(x, params[0], params[1], params[3])
        lse = logsumexp(lp, axis=1, keepdims=True)
        return params, jnp.exp(lp - lse), jnp.sum(lse), ll, jnp.mean(lse), it + 1

    minus_inf = jnp.asarray(-jnp.inf, x.dtype)
    log_w0 = jnp.full((k,), -math.log(k), x.dtype)
    state = ((log_w0, means0, covs0, chol0), resp, minus_inf, minus_inf, minus_inf,
             jnp.asarray(0, jnp.int32))
    (log_w, means, covs, _), _, total, _, _, it = lax.while_loop(cond, body, state)
    return jnp.exp(log_w), means + centre, covs, total, it - 1


def fit_gmm(
    key,
    data: ArrayIn,
    k: int,
    *,
    n_iter: int = 100,
    tol: float = 1e-5,
    reg_covar: float = 1e-6,
    init: str | ArrayIn = "kmeans",
) -> GaussianMixture:
    """Fit a `k`-component full-covariance Gaussian mixture to `data` by EM (Heap 1998, §4.6;
    Cootes & Taylor 1999).

    E-step: responsibilities $r_{ei} \\propto \\pi_i \\mathcal{N}(x_e \\mid \\mu_i, \\Sigma_i)$ in
    log space. M-step: $\\pi_i = N_i / E$, $\\mu_i = \\sum_e r_{ei} x_e / N_i$,
    $\\Sigma_i = \\sum_e r_{ei} (x_e - \\mu_i)(x_e - \\mu_i)^T / N_i + \\text{reg\\_covar}\\, I$.
    Iterates until the mean per-point log-likelihood changes by less than `tol` (as
    scikit-learn) or `n_iter` iterations have run.

    **Arguments:**
    - `key`: a `jax.random` key (used by the initialisation).
    - `data`: `(E, D)` points, finite.
    - `k`: number of components, in `[1, E]`.
    - `n_iter`: EM iterations at most.
    - `tol`: convergence tolerance on the mean log-likelihood (`>= 0`).
    - `reg_covar`: added to every covariance's diagonal, in data units squared (`>= 0`).
    - `init`: responsibilities to start from: `"kmeans"` (hard labels of a k-means
      clustering), `"kmeans++"` (nearest of k-means++ seeds), `"random"` (uniform random
      rows, normalised), or a `(k, D)` array of initial means (nearest-mean labels).

    **Returns:** a `GaussianMixture`, with the total log-likelihood of `data` under it.
    """
    key = check_key(key)
    x = check_data(data)
    e, d = x.shape
    k = check_k(k, e)
    n_iter = check_positive_int(n_iter, "n_iter")
    tol = check_positive_float(tol, "tol", allow_zero=True)
    reg_covar = check_positive_float(reg_covar, "reg_covar", allow_zero=True)
    init_means = jnp.zeros((k, d), x.dtype)
    if isinstance(init, str):
        if init not in INITS:
            raise ValueError(f"init: expected one of {INITS} or a (k, D) array, got {init!r}")
        mode = init
    else:
        init_means = as_float_array(init, "init").astype(x.dtype)
        if init_means.shape != (k, d):
            raise ValueError(
                f"init: expected initial means of shape ({k}, {d}), got {tuple(init_means.shape)}"
            )
        check_finite(init_means, "init")
        mode = "means"
    weights, means, covs, total, it = _fit_gmm(
        key, x, init_means, k, mode, jnp.asarray(n_iter, jnp.int32), jnp.asarray(tol, x.dtype),
        jnp.asarray(reg_covar, x.dtype),
    )
    return GaussianMixture(weights, means, covs, total, it)


def select_k_bic(key, data: ArrayIn, ks, **fit_kwargs) -> tuple[int, Float[Array, " n"]]:
    """Choose the number of mixture components by the Bayesian information criterion: fit one
    mixture per candidate `k` (each with `fold_in(key, k)`) and keep the lowest BIC.

    **Arguments:**
    - `key`: a `jax.random` key.
    - `data`: `(E, D)` points.
    - `ks`: candidate component counts, each in `[1, E]`.
    - `**fit_kwargs`: passed to `fit_gmm`.

    **Returns:** `(best_k, bics)`, `bics` one per candidate in the order given.
    """
    key = check_key(key)
    x = check_data(data)
    try:
        ks = list(ks)
    except TypeError:
        raise ValueError(f"ks: expected a sequence of integers, got {ks!r}") from None
    if not ks:
        raise ValueError("ks: expected at least one candidate k, got none")
    ks = [check_k(k, x.shape[0], "ks") for k in ks]
    bics = jnp.stack(
        [fit_gmm(jax.random.fold_in(key, k), x, k, **fit_kwargs).bic(x) for k in ks]
    )
    return ks[int(jnp.argmin(bics))], bics
