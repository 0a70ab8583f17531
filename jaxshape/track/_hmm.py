r"""Baum-Welch re-estimation of a Gaussian-emission hidden Markov model's transitions
(Heap 1998, §5.6: "it is likely that techniques used in the HMM literature will also be
applicable to our model"; Rabiner, *A tutorial on hidden Markov models*, Proc. IEEE 1989).

The Markov dynamics of §5.2 are an HMM whose states are the HPDM's patches, each emitting
a Gaussian in global PCA space; the thesis counts transitions between nearest patches
(eqs 5.1-5.2). Baum-Welch instead maximises the likelihood of the training sequences over
the transition matrix and start probabilities, the emissions held fixed. The forward and
backward passes run in log space (`lax.scan`, `logsumexp`), the sequences padded to one
length and masked so one compiled program serves them all.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp
from jaxtyping import Array, Float, Int

from .._validation import ArrayIn, as_float_array, check_finite, check_positive_int, is_tracer
from ._sequences import check_sequences


def gaussian_log_density(
    x: Float[Array, "n t"], means: Float[Array, "k t"], covariances: Float[Array, "k t t"]
) -> Float[Array, "n k"]:
    """`log N(x_n; μ_k, Σ_k)` for every point and state (through each `Σ_k`'s Cholesky
    factor)."""
    t = means.shape[1]
    chol = jnp.linalg.cholesky(covariances)

    def one(mu, lower):
        z = jax.scipy.linalg.solve_triangular(lower, (x - mu).T, lower=True)  # (t, n)
        logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(lower)))
        return -0.5 * (jnp.sum(z * z, axis=0) + logdet + t * math.log(2.0 * math.pi))

    return jax.vmap(one, out_axes=1)(means, chol)


def forward_backward(
    log_start: Float[Array, " k"],
    log_a: Float[Array, "k k"],
    log_b: Float[Array, "L k"],
    length: Int[Array, ""],
):
    """The forward-backward pass of one sequence in log space, frames from `length` on
    being padding. Returns `(log_gamma (L, k), log_xi_sum (k, k), log_likelihood)`: the
    log posteriors of the states (`-inf` on padding), the log of the summed posterior
    transition probabilities, and `log p(sequence)`."""
    n = log_b.shape[0]
    idx = jnp.arange(n, dtype=length.dtype)
    neg_inf = jnp.asarray(-jnp.inf, log_b.dtype)
    alpha0 = log_start + log_b[0]

    def fwd(alpha, inp):
        lb, t = inp
        new = logsumexp(alpha[:, None] + log_a, axis=0) + lb
        new = jnp.where(t < length, new, alpha)
        return new, new

    alpha_last, alphas = jax.lax.scan(fwd, alpha0, (log_b[1:], idx[1:]))
    alphas = jnp.concatenate([alpha0[None], alphas], axis=0)
    log_lik = logsumexp(alpha_last)

    def bwd(beta_next, inp):
        lb_next, t = inp
        new = logsumexp(log_a + (lb_next + beta_next)[None, :], axis=1)
        new = jnp.where(t + 1 < length, new, jnp.zeros_like(new))
        return new, new

    beta_last = jnp.zeros_like(alpha0)
    _, betas = jax.lax.scan(bwd, beta_last, (log_b[1:], idx[:-1]), reverse=True)
    betas = jnp.concatenate([betas, beta_last[None]], axis=0)

    log_gamma = jnp.where((idx < length)[:, None], alphas + betas - log_lik, neg_inf)
    log_xi = (alphas[:-1, :, None] + log_a[None] + (log_b[1:] + betas[1:])[:, None, :]
              - log_lik)
    log_xi = jnp.where((idx[1:] < length)[:, None, None], log_xi, neg_inf)
    return log_gamma, logsumexp(log_xi, axis=0), log_lik


def _normalise_rows(log_counts, fallback):
    """Rows of `exp(log_counts)` normalised to sum to 1; a row with no mass keeps
    `fallback`'s."""
    total = logsumexp(log_counts, axis=-1, keepdims=True)
    has_mass = jnp.isfinite(total)
    safe = jnp.where(has_mass, total, jnp.zeros_like(total))
    return jnp.where(has_mass, jnp.exp(log_counts - safe), fallback)


@functools.partial(jax.jit, static_argnames=("n_iter",))
def _baum_welch(transition, start, means, covariances, padded, lengths, n_iter: int):
    n_seq, longest, t = padded.shape
    log_b = gaussian_log_density(padded.reshape(-1, t), means, covariances)
    log_b = log_b.reshape(n_seq, longest, means.shape[0])

    def e_step(a, pi):
        gammas, xis, lls = jax.vmap(forward_backward, in_axes=(None, None, 0, 0))(
            jnp.log(pi), jnp.log(a), log_b, lengths)
        return gammas, xis, jnp.sum(lls)

    def step(carry, _):
        a, pi = carry
        gammas, xis, ll = e_step(a, pi)
        new_a = _normalise_rows(logsumexp(xis, axis=0), a)
        new_pi = _normalise_rows(logsumexp(gammas[:, 0], axis=0), pi)
        return (new_a, new_pi), ll

    (a, pi), history = jax.lax.scan(step, (transition, start), None, length=n_iter)
    return a, pi, history


def _check_stochastic(x, name: str, shape: tuple[int, ...]):
    x = as_float_array(x, name)
    if x.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {tuple(x.shape)}")
    check_finite(x, name)
    if not is_tracer(x):
        arr = np.asarray(x, np.float64)
        if np.any(arr < 0) or not np.allclose(arr.sum(axis=-1), 1.0, atol=1e-4):
            raise ValueError(
                f"{name}: expected non-negative probabilities summing to 1 along the last axis"
            )
    return x


def baum_welch(
    transition: ArrayIn,
    start: ArrayIn,
    means: ArrayIn,
    covariances: ArrayIn,
    sequences,
    n_iter: int = 10,
) -> tuple[Float[Array, "k k"], Float[Array, " k"], Float[Array, " n_iter"]]:
    """Baum-Welch (EM) re-estimation of an HMM's transition matrix and start probabilities,
    the Gaussian emissions fixed.

    Each iteration runs forward-backward on every sequence under the current parameters
    (log space), then sets `T_ij ∝ Σ_t ξ_t(i, j)` and `π_i ∝ Σ_sequences γ_0(i)`. The
    likelihood never decreases. A state with no posterior mass keeps its row (the
    maximum is not unique there). Transitions of probability zero stay zero. The
    arithmetic is in the inputs' precision: float32, or float64 with `jax_enable_x64` and
    float64 inputs.

    **Arguments:**
    - `transition`: `(k, k)` the starting transition matrix (rows sum to 1).
    - `start`: `(k,)` the starting initial-state probabilities.
    - `means`: `(k, t)` the emission means.
    - `covariances`: `(k, t, t)` the emission covariances (positive definite).
    - `sequences`: a list of `(T_i, t)` observation sequences, `T_i >= 2` (or one array).
    - `n_iter`: the number of EM iterations.

    **Returns:** `(transition, start, log_likelihood)`: the re-estimated parameters, and
    `(n_iter,)` the total log-likelihood of the sequences under the parameters each
    iteration started from (entry 0 under the inputs; as hmmlearn's monitor records it).
    """
    n_iter = check_positive_int(n_iter, "n_iter")
    means = as_float_array(means, "means")
    if means.ndim != 2:
        raise ValueError(f"means: expected shape (k, t), got {tuple(means.shape)}")
    check_finite(means, "means")
    k, t = means.shape
    transition = _check_stochastic(transition, "transition", (k, k))
    start = _check_stochastic(start, "start", (k,))
    covariances = as_float_array(covariances, "covariances")
    if covariances.shape != (k, t, t):
        raise ValueError(
            f"covariances: expected shape {(k, t, t)}, got {tuple(covariances.shape)}"
        )
    check_finite(covariances, "covariances")
    if not is_tracer(covariances):
        try:
            np.linalg.cholesky(np.asarray(covariances, np.float64))
        except np.linalg.LinAlgError:
            raise ValueError("covariances: expected positive-definite matrices") from None
    seqs = check_sequences(sequences, "sequences", min_length=2, width=t)
    arrays = [transition, start, means, covariances, *seqs]
    dtype = jnp.float64 if any(a.dtype == jnp.float64 for a in arrays) else jnp.float32
    seqs = [s.astype(dtype) for s in seqs]
    longest = max(int(s.shape[0]) for s in seqs)
    padded = jnp.stack([jnp.pad(s, ((0, longest - s.shape[0]), (0, 0))) for s in seqs])
    lengths = jnp.asarray([s.shape[0] for s in seqs], jnp.int32)
    return _baum_welch(transition.astype(dtype), start.astype(dtype), means.astype(dtype),
                       covariances.astype(dtype), padded, lengths, n_iter)
