r"""Markov dynamics over the HPDM's patches: learned "wormholes" in shape space (Heap 1998,
§5.2-5.3, eqs 5.1-5.4, and the extensions of §5.6).

The HPDM's linear patches are small enough to be discrete states of the shape. A transition
matrix `T`, counted from consecutive training shapes (eqs 5.1-5.2), says how likely a shape
in patch `a` is to be in patch `b` one frame later; the propagation of eq 5.4 samples the
destination patch from `T`'s cumulative rows (eq 5.3) and places the new shape in it: near
the old shape when it stays, near the destination's centre when it jumps, spread along the
destination's principal axes. The pose diffuses as a zero-velocity Gaussian random walk.

Extensions (§5.6): soft patch membership in the counting; a learned per-patch drift for
moves within a patch ("combining the Markov model with learned Fokker-Planck drift");
Baum-Welch re-estimation of `T` with the patches as an HMM's Gaussian states (`refine`).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import (
    ArrayIn,
    as_float_array,
    check_finite,
    check_key,
    check_positive_float,
    check_positive_int,
)
from ..models import AbstractPatchModel, Patches
from ._fokker_planck import check_pose_sd
from ._hmm import baum_welch
from ._sequences import check_sequences, stack_pairs
from ._state import POSE_DIM, AbstractDynamics, Particles

MEMBERSHIPS = ("nearest", "soft")
LANDINGS = ("centre", "nearest")
_LANDING_RADIUS = 2.0  # s.d.: `landing="nearest"` lands in the destination's ±2 s.d. box


def _patches_of(model, name: str = "hpdm") -> Patches:
    if isinstance(model, Patches):
        return model
    if isinstance(model, AbstractPatchModel):
        return model.patches
    raise ValueError(f"{name}: expected a model with patches (an HPDM or a constraint surface) "
                     f"or its Patches, got {type(model).__name__}")


def _shape_sequences(sequences, patches: Patches, name: str = "sequences") -> list[Array]:
    """Validated sequences of global shape parameters `(T_i, t)`; state-vector sequences
    `(T_i, 4 + t)` are accepted and their pose part dropped."""
    t = patches.origin.shape[1]
    seqs = check_sequences(sequences, name, min_length=2, width=(t, t + POSE_DIM))
    if seqs[0].shape[1] == t + POSE_DIM:
        seqs = [s[:, POSE_DIM:] for s in seqs]
    return [s.astype(jnp.float32) for s in seqs]


@eqx.filter_jit
def _memberships(patches: Patches, frames, soft: bool):
    if soft:
        return jax.vmap(patches.soft_membership)(frames)
    return jax.nn.one_hot(jax.vmap(patches.nearest)(frames), patches.k, dtype=frames.dtype)


def _pair_counts(p, valid):
    """`T' = Σ_e p(x_e) p(y_e)ᵀ` (eq 5.1) over the pairs marked valid."""
    return (p[:-1] * valid.astype(p.dtype)[:, None]).T @ p[1:]


def _normalise(counts, pseudo_count: float = 0.0):
    """Eq 5.2 after adding `pseudo_count` to every entry (a symmetric Dirichlet prior on
    each row; 0: the thesis), rows with no counts becoming identity rows."""
    counts = counts + jnp.asarray(pseudo_count, counts.dtype)
    total = jnp.sum(counts, axis=1, keepdims=True)
    has = total > 0
    eye = jnp.eye(counts.shape[0], dtype=counts.dtype)
    return jnp.where(has, counts / jnp.where(has, total, jnp.ones_like(total)), eye)


def transition_matrix(hpdm_or_patches, sequences, soft: bool = False,
                      pseudo_count: float = 0.0) -> Float[Array, "k k"]:
    """The Markov transition matrix between patches (eqs 5.1-5.2).

    `T' = Σ_e p(x_e) p(y_e)ᵀ` over every pair of consecutive shapes `(x_e, y_e)` within a
    training sequence (pairs never span two sequences), then each row normalised to sum to
    1: `T_ab` is the probability of moving from patch `a` to patch `b` in one frame. A
    patch no training shape was in (a row with no counts) gets an identity row: a shape
    there stays there.

    **Arguments:**
    - `hpdm_or_patches`: an `HPDM`, or its `Patches`.
    - `sequences`: a list of `(T_i, t)` sequences of global shape parameters `b`, each
      `T_i >= 2` (or one array); `(T_i, 4 + t)` state vectors are accepted too, their
      pose part ignored.
    - `soft`: `p(x)` as the one-hot vector of the nearest patch (False: the thesis) or the
      soft membership `Patches.soft_membership` (True: the first extension of §5.6).
    - `pseudo_count`: added to every count before normalising, `T_ab = (T'_ab + α) /
      (Σ_j T'_aj + k α)`: a transition never seen in training keeps a small probability
      (0: the thesis, where it has none).

    **Returns:** `(k, k)` the row-stochastic transition matrix.
    """
    patches = _patches_of(hpdm_or_patches, "hpdm_or_patches")
    pseudo_count = check_positive_float(pseudo_count, "pseudo_count", allow_zero=True)
    frames, valid = stack_pairs(_shape_sequences(sequences, patches))
    return _normalise(_pair_counts(_memberships(patches, frames, bool(soft)), valid),
                      pseudo_count)


def cumulative_matrix(transition: ArrayIn) -> Float[Array, "k k"]:
    """`C_ab = Σ_{i <= b} T_ai` (eq 5.3), the last column set to exactly 1 so that sampling
    "the smallest `b` with `C_ab > z`", `z ~ U[0, 1)`, always finds one."""
    transition = as_float_array(transition, "transition")
    if transition.ndim != 2 or transition.shape[0] != transition.shape[1]:
        raise ValueError(
            f"transition: expected a square (k, k) matrix, got shape {tuple(transition.shape)}"
        )
    check_finite(transition, "transition")
    return jnp.cumsum(transition, axis=1).at[:, -1].set(1.0)


def _fit_drift(patches: Patches, frames, valid, p, ridge: float):
    """Per-patch drift `Δb = D_a (b - b̄_a) + c_a` for moves within a patch: weighted ridge
    least squares over the training pairs, pair `e`'s weight in patch `a` being
    `p(x_e, a) p(y_e, a)` (1 for the pairs that stayed in `a` under hard membership). The
    ridge, on `D` only, is `ridge` times the weight total times the patch's mean variance.
    A patch with total weight under `t + 2` gets zero drift."""
    x = np.asarray(frames[:-1], np.float64)
    y = np.asarray(frames[1:], np.float64)
    pm = np.asarray(p, np.float64)
    w_all = pm[:-1] * pm[1:] * np.asarray(valid, np.float64)[:, None]  # (n - 1, k)
    origin = np.asarray(patches.origin, np.float64)
    variances = np.asarray(patches.variances, np.float64)
    mask = np.asarray(patches.mask)
    k, t = origin.shape
    dmat, doff = np.zeros((k, t, t)), np.zeros((k, t))
    for a in range(k):
        w = w_all[:, a]
        n_eff = w.sum()
        if n_eff < t + 2:
            continue
        z = np.concatenate([x - origin[a], np.ones((x.shape[0], 1))], axis=1)
        zw = z * w[:, None]
        gram = zw.T @ z
        scale = float(np.mean(variances[a][mask[a]])) if mask[a].any() else 1.0
        gram[:t, :t] += ridge * n_eff * max(scale, 1e-12) * np.eye(t)
        theta = np.linalg.solve(gram, zw.T @ (y - x))  # (t + 1, t)
        dmat[a], doff[a] = theta[:t].T, theta[t]
    return jnp.asarray(dmat, jnp.float32), jnp.asarray(doff, jnp.float32)


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


def _fit_jump_pose(patches: Patches, sequences, name: str = "sequences"):
    """`(k, k, 4)` the mean relative pose of each move between two different patches:
    `D_ab = (R(-θ) (t' - t) / s, log s' - log s, θ' - θ)` over the training pairs that moved
    from `a` to `b` (nearest-patch membership), zero for a move never seen. `D` is in the
    old shape's own frame, so it applies to a particle at any pose (`_compose`)."""
    t = patches.origin.shape[1]
    seqs = check_sequences(sequences, name, min_length=2, width=(t + POSE_DIM,))
    k = patches.k
    total, count = np.zeros((k, k, POSE_DIM)), np.zeros((k, k))
    for seq in seqs:
        seq = np.asarray(seq, np.float64)
        lab = np.asarray(jax.vmap(patches.nearest)(jnp.asarray(seq[:, POSE_DIM:], jnp.float32)))
        x, y, a, b = seq[:-1], seq[1:], lab[:-1], lab[1:]
        c, sn, scale = np.cos(x[:, 3]), np.sin(x[:, 3]), np.exp(x[:, 2])
        dt = y[:, :2] - x[:, :2]
        local = np.stack([c * dt[:, 0] + sn * dt[:, 1], -sn * dt[:, 0] + c * dt[:, 1]], -1)
        d = np.concatenate([local / scale[:, None], (y[:, 2] - x[:, 2])[:, None],
                            _wrap(y[:, 3] - x[:, 3])[:, None]], axis=1)
        move = a != b
        np.add.at(total, (a[move], b[move]), d[move])
        np.add.at(count, (a[move], b[move]), 1.0)
    mean = total / np.maximum(count, 1.0)[..., None]
    return jnp.asarray(mean, jnp.float32)


def _compose(pose, d):
    """The pose `pose ∘ d` (`(t_x, t_y, log s, θ)` each), `d` relative to `pose`'s frame:
    `t + s R(θ) d_t`, `log s + d_s`, `θ + d_θ`."""
    c, sn, scale = jnp.cos(pose[3]), jnp.sin(pose[3]), jnp.exp(pose[2])
    t = pose[:2] + scale * jnp.stack([c * d[0] - sn * d[1], sn * d[0] + c * d[1]])
    return jnp.concatenate([t, pose[2:] + d[2:]])


def patch_emissions(patches: Patches, floor: float = 0.1):
    """Each patch as a Gaussian in global PCA space, the HMM view of §5.6: mean `b̄_a`,
    covariance `P_a diag(λ_a) P_aᵀ + f I`. The floor `f` is `floor` times the smallest
    positive patch variance, so the directions a patch does not span (and its padded axes)
    keep a small variance and every covariance is full rank.

    **Returns:** `(means (k, t), covariances (k, t, t))`.
    """
    patches = _patches_of(patches, "patches")
    floor = check_positive_float(floor, "floor")
    lam = jnp.where(patches.mask, patches.variances, jnp.zeros_like(patches.variances))
    positive = np.asarray(lam)[np.asarray(lam) > 0]
    f = floor * (float(positive.min()) if positive.size else 1.0)
    cov = jnp.einsum("kts,ks,kus->ktu", patches.axes, lam, patches.axes)
    t = patches.origin.shape[1]
    return patches.origin, cov + jnp.float32(f) * jnp.eye(t, dtype=cov.dtype)


def uniform_to_normal(u: Float[Array, " n"]) -> Float[Array, " n"]:
    """Standard normals from `U[0, 1)` draws: `√2 erfinv(2u - 1)`, the argument kept above
    -1 (`jax.random.normal`'s construction)."""
    lo = jnp.nextafter(jnp.asarray(-1.0, u.dtype), jnp.asarray(0.0, u.dtype))
    return math.sqrt(2.0) * jax.scipy.special.erfinv(jnp.maximum(2.0 * u - 1.0, lo))


class MarkovDynamics(AbstractDynamics):
    """The Markov-process propagation of Heap 1998, §5.3 (eq 5.4), with the extensions of
    §5.6 as options.

    To propagate one particle `s = (pose, b)`:

    1. the source patch `a`: the nearest patch to `b` (`membership="nearest"`, the
       thesis), or one drawn from `b`'s soft membership (`"soft"`); the particle's own
       `patch` is not consulted;
    2. the destination `b*`: the smallest `j` with `C_aj > z`, `z ~ U[0, 1)` (eq 5.3);
    3. the new shape, `Ω` standard normal on the destination's axes (none on padding):
       `b' = b + P_b* Λ_b* Ω · spread` when `b* = a`, `b' = b̄_b* + P_b* Λ_b* Ω · spread`
       on a jump, `Λ = diag(√λ)` (eq 5.4); with `landing="nearest"` a jump starts from the
       point of the destination's ±2 s.d. box nearest `b` (`Patches.box_limit`) instead of
       its centre; with `use_drift`, a stay moves to `b + D_a (b - b̄_a) + c_a` before the
       noise;
    4. the pose: `pose + pose_sd · ω`; with `use_jump_pose` a jump first moves it by the
       mean relative pose `J_ab*` the training moves from `a` to `b*` made (a shape's pose
       jumps with it: landmarks equally spaced round a silhouette slide when its outline
       changes suddenly); the new particle's `patch` is `b*`.

    **Fields:**
    - `transition`: `(k, k)` `T` (eq 5.2).
    - `cumulative`: `(k, k)` `C` (eq 5.3).
    - `patches`: the HPDM's `Patches`.
    - `pose_sd`: `(4,)` the pose's per-frame standard deviations `(t_x, t_y, log s, θ)`.
    - `spread`: scalar, the scale on `Λ_b` (1 in the thesis).
    - `drift_matrix`, `drift_offset`: `(k, t, t)` and `(k, t)` the per-patch drift `D_a`,
      `c_a`, or None.
    - `membership`: `"nearest"` or `"soft"` (static), how the source patch is chosen.
    - `use_drift`: whether stays drift (static).
    - `landing`: `"centre"` (the thesis) or `"nearest"` (static), where a jump lands.
    - `jump_pose`: `(k, k, 4)` `J`, the mean relative pose of each move between patches
      (`(t_x, t_y)` in the old shape's frame, `log s`, `θ`), or None.
    - `use_jump_pose`: whether a jump applies `J` (static).
    """

    transition: Float[Array, "k k"]
    cumulative: Float[Array, "k k"]
    patches: Patches
    pose_sd: Float[Array, "4"]
    spread: Float[Array, ""]
    drift_matrix: Float[Array, "k t t"] | None = None
    drift_offset: Float[Array, "k t"] | None = None
    membership: str = eqx.field(static=True, default="nearest")
    use_drift: bool = eqx.field(static=True, default=False)
    landing: str = eqx.field(static=True, default="centre")
    jump_pose: Float[Array, "k k 4"] | None = None
    use_jump_pose: bool = eqx.field(static=True, default=False)

    def __check_init__(self):
        k, t = self.patches.origin.shape
        for name in ("transition", "cumulative"):
            shape = getattr(self, name).shape
            if shape != (k, k):
                raise ValueError(
                    f"{name}: expected shape ({k}, {k}) for {k} patches, got {tuple(shape)}"
                )
        if self.pose_sd.shape != (POSE_DIM,):
            raise ValueError(f"pose_sd: expected shape (4,), got {tuple(self.pose_sd.shape)}")
        if self.membership not in MEMBERSHIPS:
            raise ValueError(
                f"membership: expected one of {MEMBERSHIPS}, got {self.membership!r}"
            )
        if self.landing not in LANDINGS:
            raise ValueError(f"landing: expected one of {LANDINGS}, got {self.landing!r}")
        if self.use_jump_pose and (self.jump_pose is None
                                   or self.jump_pose.shape != (k, k, POSE_DIM)):
            raise ValueError(f"jump_pose: use_jump_pose needs a ({k}, {k}, 4) array, got "
                             f"{None if self.jump_pose is None else self.jump_pose.shape}")
        if self.use_drift:
            if self.drift_matrix is None or self.drift_offset is None:
                raise ValueError("use_drift: needs drift_matrix and drift_offset")
            if self.drift_matrix.shape != (k, t, t) or self.drift_offset.shape != (k, t):
                raise ValueError(
                    f"drift_matrix, drift_offset: expected shapes {(k, t, t)} and {(k, t)}, "
                    f"got {tuple(self.drift_matrix.shape)} and {tuple(self.drift_offset.shape)}"
                )

    @property
    def dim(self) -> int:
        return POSE_DIM + self.patches.origin.shape[1]

    @classmethod
    def fit(
        cls,
        hpdm,
        sequences,
        *,
        soft: bool = False,
        membership: str = "nearest",
        pose_sd=(2.0, 2.0, 0.02, 0.03),
        spread: float = 1.0,
        drift: bool = False,
        ridge: float = 1e-2,
        pseudo_count: float = 0.0,
        landing: str = "centre",
        jump_pose: bool = False,
    ) -> MarkovDynamics:
        """Learn the Markov dynamics from training sequences (eqs 5.1-5.3).

        **Arguments:**
        - `hpdm`: the `HPDM` (or its `Patches`).
        - `sequences`: a list of `(T_i, t)` global-parameter sequences (or `(T_i, 4 + t)`
          state vectors, the pose ignored), `T_i >= 2`.
        - `soft`: count transitions with soft membership (see `transition_matrix`).
        - `membership`: how `propagate` picks the source patch, `"nearest"` or `"soft"`.
        - `pose_sd`: the pose's per-frame standard deviations (pixels, pixels, log-scale,
          radians).
        - `spread`: the scale on the patch spread `Λ_b` (eq 5.4).
        - `drift`: also learn a per-patch drift for stays (§5.6): ridge least squares of
          `b_{t+1} - b_t` on `(b_t - b̄_a, 1)` over the pairs that stayed in patch `a`, each
          pair weighted `p(x_e, a) p(y_e, a)` (0 or 1 under hard membership); a patch with
          less than `t + 2` such weight gets zero drift.
        - `ridge`: the drift's ridge on `D_a`, relative to the pair weight times the
          patch's mean variance.
        - `pseudo_count`: the prior count on every transition (see `transition_matrix`).
        - `landing`: where a jump lands, `"centre"` or `"nearest"` (class docstring).
        - `jump_pose`: also learn the mean relative pose of each move between patches and
          apply it on a jump (class docstring); needs `(T_i, 4 + t)` state sequences.

        **Returns:** the fitted `MarkovDynamics`.
        """
        patches = _patches_of(hpdm)
        if membership not in MEMBERSHIPS:
            raise ValueError(f"membership: expected one of {MEMBERSHIPS}, got {membership!r}")
        if landing not in LANDINGS:
            raise ValueError(f"landing: expected one of {LANDINGS}, got {landing!r}")
        pseudo_count = check_positive_float(pseudo_count, "pseudo_count", allow_zero=True)
        pose_sd = check_pose_sd(pose_sd)
        spread = check_positive_float(spread, "spread", allow_zero=True)
        ridge = check_positive_float(ridge, "ridge", allow_zero=True)
        frames, valid = stack_pairs(_shape_sequences(sequences, patches))
        p = _memberships(patches, frames, bool(soft))
        transition = _normalise(_pair_counts(p, valid), pseudo_count)
        dmat = doff = jump = None
        if drift:
            dmat, doff = _fit_drift(patches, frames, valid, p, ridge)
        if jump_pose:
            t = patches.origin.shape[1]
            jump = _fit_jump_pose(patches, sequences, f"sequences (jump_pose=True needs the "
                                                      f"pose: (T_i, {t + POSE_DIM}) states)")
        return cls(
            transition=transition,
            cumulative=cumulative_matrix(transition),
            patches=patches,
            pose_sd=pose_sd,
            spread=jnp.asarray(spread, jnp.float32),
            drift_matrix=dmat,
            drift_offset=doff,
            membership=membership,
            use_drift=bool(drift),
            landing=landing,
            jump_pose=jump,
            use_jump_pose=bool(jump_pose),
        )

    def source_patch(self, u: Float[Array, ""], b: Float[Array, " t"]):
        """Step 1: the patch the shape `b` is in: the nearest, or (`membership="soft"`) one
        drawn from the soft membership by inverting its cumulative sum at `u ~ U[0, 1)`."""
        if self.membership == "soft":
            cum = jnp.cumsum(self.patches.soft_membership(b))
            return jnp.minimum(jnp.sum(cum <= u), self.patches.k - 1)
        return self.patches.nearest(b)

    def propagate(self, key, particle: Particles) -> Particles:
        """One draw of the propagated particle (eq 5.4; see the class docstring).

        Every random number comes from one `jax.random.uniform` call, the normals through
        the inverse error function as `jax.random.normal` makes them: one threefry call per
        particle rather than one per draw, which compiles several times faster under
        `vmap`."""
        s = particle.s
        dtype = s.dtype
        b = s[POSE_DIM:]
        p = self.patches
        n_axes = p.variances.shape[1]
        u = jax.random.uniform(key, (2 + n_axes + POSE_DIM,), dtype)
        normals = uniform_to_normal(u[2:])
        a = self.source_patch(u[1], b)
        dest = jnp.minimum(jnp.sum(self.cumulative[a] <= u[0]), p.k - 1)
        omega = jnp.where(p.mask[dest], normals[:n_axes], jnp.zeros_like(normals[:n_axes]))
        noise = (p.axes[dest] @ (jnp.sqrt(p.variances[dest]) * omega)) * self.spread
        stay = b
        if self.use_drift:
            stay = b + self.drift_matrix[a] @ (b - p.origin[a]) + self.drift_offset[a]
        arrival = p.origin[dest]
        if self.landing == "nearest":
            arrival = p.box_limit(b, _LANDING_RADIUS)[dest]
        b_new = jnp.where(dest == a, stay, arrival) + noise
        pose = s[:POSE_DIM]
        if self.use_jump_pose:
            pose = jnp.where(dest == a, pose, _compose(pose, self.jump_pose[a, dest]))
        pose = pose + self.pose_sd * normals[n_axes:]
        return Particles(jnp.concatenate([pose, b_new]), s, dest.astype(jnp.int32))

    def refine(self, sequences, n_iter: int = 10, floor: float = 0.1) -> MarkovDynamics:
        """The same dynamics with `T` (and `C`) re-estimated by Baum-Welch (§5.6, "the HMM
        literature"), started from this `T` and uniform start probabilities, the patches as
        the states' fixed Gaussian emissions (`patch_emissions(patches, floor)`).

        **Arguments:**
        - `sequences`: as `fit`.
        - `n_iter`: EM iterations.
        - `floor`: the emissions' variance floor, relative to the smallest patch variance.
        """
        n_iter = check_positive_int(n_iter, "n_iter")
        seqs = _shape_sequences(sequences, self.patches)
        means, covs = patch_emissions(self.patches, floor)
        k = self.patches.k
        start = jnp.full((k,), 1.0 / k, jnp.float32)
        transition, _, _ = baum_welch(self.transition, start, means, covs, seqs, n_iter)
        return eqx.tree_at(lambda m: (m.transition, m.cumulative), self,
                           (transition, cumulative_matrix(transition)))


def conditional_samples(
    key, dynamics: AbstractDynamics, particle: Particles, n: int
) -> Float[Array, "n d"]:
    """`n` independent draws of the propagated state from one seed particle: samples of
    the conditional pdf `p(s_{t+1} | s_t, s_{t-1})`, the experiment of Heap 1998, Fig 5.4.
    Any `AbstractDynamics`.

    **Arguments:**
    - `key`: a `jax.random` key.
    - `dynamics`: the dynamics (`MarkovDynamics`, `FokkerPlanck`, ...).
    - `particle`: one particle (`s` of shape `(d,)`).
    - `n`: the number of draws.

    **Returns:** `(n, d)` the propagated states.
    """
    key = check_key(key)
    n = check_positive_int(n, "n")
    if particle.s.ndim != 1:
        raise ValueError(
            f"particle: expected one particle (s of shape (d,)), got s of shape "
            f"{tuple(particle.s.shape)}"
        )
    return _conditional_samples(key, dynamics, particle, n)


@eqx.filter_jit
def _conditional_samples(key, dynamics, particle, n: int):
    keys = jax.random.split(key, n)
    return eqx.filter_vmap(dynamics.propagate, in_axes=(0, None))(keys, particle).s
