r"""Fokker-Planck ("drift and diffuse") dynamics: a second-order auto-regressive process
(Heap 1998, eq 2.13 and §5.4; Blake & Isard, *Active Contours*, 1998, ch. 9-11).

`s' = A_1 s + A_2 s_prev + c + B ω`, `ω` standard normal: the deterministic part drifts
the state, the stochastic part spreads it. Learned by maximum likelihood from training
sequences (least squares for Gaussian noise), or "untrained", the thesis's comparison in
§5.4: zero velocity and a Gaussian spread.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_positive_float, is_tracer
from ._sequences import check_sequences
from ._state import POSE_DIM, AbstractDynamics, Particles

ORDERS = (1, 2)


class FokkerPlanck(AbstractDynamics):
    """Second-order auto-regressive dynamics, `s' = A_1 s + A_2 s_prev + c + B ω`
    (eq 2.13 with the previous state added, as Blake & Isard learn it).

    The particle's `patch` passes through unchanged.

    **Fields:**
    - `A1`: `(d, d)` the drift on the current state.
    - `A2`: `(d, d)` the drift on the previous state (zero for a first-order process).
    - `offset`: `(d,)` the constant `c`.
    - `B`: `(d, d)` the noise's square root: the step's covariance is `B Bᵀ`.
    """

    A1: Float[Array, "d d"]
    A2: Float[Array, "d d"]
    offset: Float[Array, " d"]
    B: Float[Array, "d d"]

    def __check_init__(self):
        d = self.offset.shape[0]
        for name in ("A1", "A2", "B"):
            shape = getattr(self, name).shape
            if shape != (d, d):
                raise ValueError(f"{name}: expected shape ({d}, {d}), got {tuple(shape)}")

    @property
    def dim(self) -> int:
        return self.offset.shape[0]

    @classmethod
    def untrained(
        cls,
        model,
        pose_sd=(2.0, 2.0, 0.02, 0.03),
        shape_sd: float = 0.3,
    ) -> FokkerPlanck:
        """The untrained propagation of §5.4: "a zero-velocity assumption ... and a simple
        Gaussian spread": `A_1 = I`, `A_2 = 0`, `c = 0`, `B = diag(pose_sd, shape_sd σ_b)`.

        **Arguments:**
        - `model`: the shape model (its `param_sd`, `σ_b`, scales the shape noise).
        - `pose_sd`: the per-frame standard deviations of `(t_x, t_y, log s, θ)`, in
          pixels, pixels, log-scale and radians.
        - `shape_sd`: the shape noise as a fraction of each parameter's training s.d.
        """
        pose_sd = check_pose_sd(pose_sd)
        shape_sd = check_positive_float(shape_sd, "shape_sd", allow_zero=True)
        sd = jnp.concatenate([pose_sd, shape_sd * jnp.asarray(model.param_sd, jnp.float32)])
        d = sd.shape[0]
        return cls(
            A1=jnp.eye(d, dtype=jnp.float32),
            A2=jnp.zeros((d, d), jnp.float32),
            offset=jnp.zeros(d, jnp.float32),
            B=jnp.diag(sd),
        )

    @classmethod
    def fit(cls, sequences: ArrayIn, order: int = 2, ridge: float = 1e-6) -> FokkerPlanck:
        """Maximum-likelihood learning of the auto-regressive process from training
        sequences (Blake & Isard's method; Heap 1998 §2.2.4: "learned from training
        sequences of characteristic movements").

        For Gaussian noise the likelihood is maximal at the least-squares regression of
        `s_t` on `(s_{t-1}, s_{t-2}, 1)` (on `(s_{t-1}, 1)` for `order=1`), pooled over the
        sequences; no regression row crosses from one sequence into the next. `B` is the
        lower Cholesky factor of the residuals' ML covariance (divided by the number of
        rows), with `ridge` times its mean diagonal added to the diagonal so that it stays
        positive definite when a component never moves. Computed in float64.

        **Arguments:**
        - `sequences`: a list of `(T_i, d)` state-vector sequences (`state_sequence`), each
          `T_i >= order + 2`; or one such array.
        - `order`: 2 (the default) or 1 (`A_2 = 0`).
        - `ridge`: the relative regularisation of the noise covariance.

        **Returns:** the fitted `FokkerPlanck`.
        """
        if order not in ORDERS:
            raise ValueError(f"order: expected 1 or 2, got {order!r}")
        ridge = check_positive_float(ridge, "ridge", allow_zero=True)
        seqs = check_sequences(sequences, "sequences", min_length=order + 2)
        seqs = [np.asarray(s, np.float64) for s in seqs]
        d = seqs[0].shape[1]
        xs, ys = [], []
        for s in seqs:
            n = s.shape[0] - order
            cols = [s[order - j - 1 : order - j - 1 + n] for j in range(order)]
            xs.append(np.concatenate(cols + [np.ones((n, 1))], axis=1))
            ys.append(s[order:])
        x, y = np.concatenate(xs), np.concatenate(ys)
        p = x.shape[1]
        if x.shape[0] < p:
            raise ValueError(
                f"sequences: an order-{order} process in {d} dimensions has {p} coefficients "
                f"per component but the sequences give only {x.shape[0]} transitions"
            )
        w, *_ = np.linalg.lstsq(x, y, rcond=None)  # (p, d): y ≈ x w
        resid = y - x @ w
        cov = resid.T @ resid / resid.shape[0]
        reg = ridge * max(float(np.mean(np.diag(cov))), 1e-300)
        chol = np.linalg.cholesky(cov + reg * np.eye(d))
        a1 = w[:d].T
        a2 = w[d : 2 * d].T if order == 2 else np.zeros((d, d))
        return cls(
            A1=jnp.asarray(a1, jnp.float32),
            A2=jnp.asarray(a2, jnp.float32),
            offset=jnp.asarray(w[-1], jnp.float32),
            B=jnp.asarray(chol, jnp.float32),
        )

    def mean_step(self, particle: Particles) -> Float[Array, " d"]:
        """The deterministic part, `A_1 s + A_2 s_prev + c`."""
        return self.A1 @ particle.s + self.A2 @ particle.s_prev + self.offset

    def propagate(self, key, particle: Particles) -> Particles:
        """One draw of `s' = A_1 s + A_2 s_prev + c + B ω` for one particle."""
        omega = jax.random.normal(key, (self.dim,), particle.s.dtype)
        s_new = self.mean_step(particle) + self.B @ omega
        return Particles(s_new, particle.s, particle.patch)


def check_pose_sd(pose_sd, name: str = "pose_sd") -> Float[Array, "4"]:
    """Four non-negative finite standard deviations `(t_x, t_y, log s, θ)`."""
    if is_tracer(pose_sd):
        return jnp.asarray(pose_sd, jnp.float32)
    try:
        arr = np.asarray(pose_sd, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {POSE_DIM} numbers, got {pose_sd!r}") from None
    if arr.shape != (POSE_DIM,):
        raise ValueError(
            f"{name}: expected {POSE_DIM} standard deviations (t_x, t_y, log s, θ), got "
            f"shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name}: expected finite non-negative values, got {arr.tolist()}")
    return jnp.asarray(arr, jnp.float32)
