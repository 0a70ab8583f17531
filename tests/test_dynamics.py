"""Learned dynamics (Heap 1998, eq 2.13, §5.2-5.6): Markov transitions between HPDM patches,
the Fokker-Planck auto-regressive process, Baum-Welch refinement."""

import types

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import models
from jaxshape import track as tr

N_SAMPLES = 20_000


def make_patches(scale=1.0):
    """Three patches in a 2-D shape space: a full 2-D one, a 1-D one (second axis padded),
    and a rotated 2-D one; `scale` moves the origins apart (10 apart at scale 1)."""
    origin = jnp.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]) * scale
    axes = jnp.stack([jnp.eye(2), jnp.array([[1.0, 0.0], [0.0, 0.0]]),
                      jnp.array([[0.6, -0.8], [0.8, 0.6]])])
    var = jnp.array([[0.5, 0.2], [0.4, 0.0], [0.3, 0.1]])
    return models.Patches(origin, axes, var, var > 0, origin, jnp.ones(3, jnp.int32))


def labelled_sequence(rng, patches, labels, noise=0.1):
    return np.asarray(patches.origin)[labels] + noise * rng.normal(size=(len(labels), 2))


def hand_counts(label_seqs, k):
    counts = np.zeros((k, k))
    for labels in label_seqs:
        for a, b in zip(labels[:-1], labels[1:]):
            counts[a, b] += 1
    return counts


@eqx.filter_jit
def propagate_all(dynamics, key, population):
    return dynamics.propagate_many(key, population)


def population(s, n=N_SAMPLES, s_prev=None):
    s = jnp.asarray(s, jnp.float32)
    s_prev = s if s_prev is None else jnp.asarray(s_prev, jnp.float32)
    rep = lambda v: jnp.broadcast_to(v, (n, v.shape[0]))  # noqa: E731
    return tr.Particles(rep(s), rep(s_prev), jnp.full((n,), -1, jnp.int32))


def markov(patches, transition, pose_sd=(2.0, 3.0, 0.02, 0.05), spread=1.5, **kw):
    transition = jnp.asarray(transition, jnp.float32)
    return tr.MarkovDynamics(transition, tr.cumulative_matrix(transition), patches,
                             jnp.asarray(pose_sd, jnp.float32), jnp.asarray(spread, jnp.float32),
                             **kw)


# --- eqs 5.1-5.3 ----------------------------------------------------------------------------


def test_transition_matrix_counts_pairs_within_sequences():
    rng = np.random.default_rng(0)
    p = make_patches()
    # patch 2 is only ever a sequence's last frame: its row has no counts. Were pairs to
    # cross the boundary (2 -> 1), it would get one.
    labels = [[0, 0, 1, 1, 0, 1, 1, 2], [1, 1, 0, 0, 0, 2]]
    seqs = [labelled_sequence(rng, p, lab) for lab in labels]
    t = np.asarray(tr.transition_matrix(p, seqs))
    counts = hand_counts(labels, 3)
    expect = counts / np.maximum(counts.sum(1, keepdims=True), 1)
    expect[2] = [0.0, 0.0, 1.0]  # empty row -> identity
    np.testing.assert_allclose(t, expect, atol=1e-6)
    np.testing.assert_allclose(t.sum(1), 1.0, atol=1e-6)
    c = np.asarray(tr.cumulative_matrix(t))
    np.testing.assert_allclose(c, np.cumsum(expect, axis=1), atol=1e-6)
    assert np.all(c[:, -1] == 1.0)
    # state vectors (pose first) give the same matrix; so does fitting on the patches alone
    states = [np.concatenate([rng.normal(size=(len(s), 4)), s], axis=1) for s in seqs]
    np.testing.assert_allclose(tr.transition_matrix(p, states), t, atol=1e-6)
    np.testing.assert_allclose(tr.MarkovDynamics.fit(p, seqs).transition, t, atol=1e-6)
    with pytest.raises(ValueError, match="model with patches"):  # an object with a `patches`
        tr.MarkovDynamics.fit(types.SimpleNamespace(patches=p), seqs)  # is not a patch model


def soft_reference(p, x):
    """Normalised Gaussian influences `exp(-|x - o|² / Σλ)` (eq 4.6), in NumPy."""
    o, lam = np.asarray(p.origin, np.float64), np.asarray(p.variances, np.float64).sum(1)
    logg = -((x[:, None, :] - o[None]) ** 2).sum(-1) / lam[None]
    g = np.exp(logg - logg.max(1, keepdims=True))
    return g / g.sum(1, keepdims=True)


def test_soft_membership_transition_matrix():
    rng = np.random.default_rng(1)
    labels = [[0, 1, 1, 2, 0, 0, 1], [2, 2, 0, 1]]
    far = make_patches()
    seqs = [labelled_sequence(rng, far, lab, noise=0.3) for lab in labels]
    hard = tr.transition_matrix(far, seqs)
    soft = tr.transition_matrix(far, seqs, soft=True)
    np.testing.assert_allclose(soft, hard, atol=1e-5)  # far apart: memberships one-hot
    # close patches: a NumPy reference of eq 5.1 with soft memberships
    near = make_patches(scale=0.12)
    seqs = [labelled_sequence(rng, near, lab, noise=0.3) for lab in labels]
    soft = np.asarray(tr.transition_matrix(near, seqs, soft=True))
    counts = sum(soft_reference(near, s)[:-1].T @ soft_reference(near, s)[1:] for s in seqs)
    np.testing.assert_allclose(soft, counts / counts.sum(1, keepdims=True), atol=1e-5)
    np.testing.assert_allclose(soft.sum(1), 1.0, atol=1e-5)
    assert np.abs(soft - np.asarray(tr.transition_matrix(near, seqs))).max() > 0.05


# --- eq 5.4 ---------------------------------------------------------------------------------


def test_markov_propagation_statistics(getkey):
    p = make_patches()
    t_row = np.array([0.6, 0.25, 0.15])
    dyn = markov(p, [t_row, [0.1, 0.8, 0.1], [0.2, 0.2, 0.6]])
    seed = np.array([100.0, 50.0, 0.1, 0.2, 0.4, -0.3], np.float32)  # b in patch 0
    out = propagate_all(dyn, getkey(), population(seed))
    s, patch = np.asarray(out.s, np.float64), np.asarray(out.patch)
    np.testing.assert_array_equal(out.s_prev, np.broadcast_to(seed, s.shape))
    assert out.patch.dtype == jnp.int32
    # destinations follow row 0 of T
    freq = np.bincount(patch, minlength=3) / N_SAMPLES
    sd = np.sqrt(t_row * (1 - t_row) / N_SAMPLES)
    assert np.all(np.abs(freq - t_row) < 4.5 * sd), (freq, t_row)
    b = s[:, 4:]
    lam_sd = np.sqrt(np.asarray(p.variances, np.float64)) * 1.5  # spread 1.5
    axes = np.asarray(p.axes, np.float64)
    # stays: mean the seed, covariance P Λ² Pᵀ spread²
    stay = b[patch == 0] - seed[4:]
    cov0 = axes[0] @ np.diag(lam_sd[0] ** 2) @ axes[0].T
    np.testing.assert_allclose(stay.mean(0), 0.0, atol=4 * np.sqrt(cov0.max() / len(stay)))
    np.testing.assert_allclose(np.cov(stay.T), cov0, atol=0.06 * cov0.max())
    # jumps: centred on the destination's origin, spread along its own axes only
    for j in (1, 2):
        d = b[patch == j] - np.asarray(p.origin[j], np.float64)
        covj = axes[j] @ np.diag(lam_sd[j] ** 2) @ axes[j].T
        np.testing.assert_allclose(d.mean(0), 0.0, atol=4 * np.sqrt(covj.max() / len(d)))
        np.testing.assert_allclose(np.cov(d.T), covj, atol=0.08 * covj.max())
    assert np.abs(b[patch == 1, 1]).max() < 1e-5  # patch 1 is 1-D: padded axis masked
    # pose: zero-velocity random walk with pose_sd
    pose = s[:, :4] - seed[:4]
    np.testing.assert_allclose(pose.std(0) / np.array([2.0, 3.0, 0.02, 0.05]), 1.0, atol=0.03)
    np.testing.assert_allclose(pose.mean(0) / np.array([2.0, 3.0, 0.02, 0.05]), 0.0, atol=0.03)
    # deterministic in the key
    one = tr.particles(jnp.asarray(seed))
    k = getkey()
    a1, a2 = tr.conditional_samples(k, dyn, one, 4000), tr.conditional_samples(k, dyn, one, 4000)
    np.testing.assert_array_equal(a1, a2)
    assert not np.array_equal(a1, tr.conditional_samples(getkey(), dyn, one, 4000))
    # conditional_samples draws the same law: destination frequencies again
    cs = np.asarray(a1)
    near = np.argmin(((cs[:, None, 4:] - np.asarray(p.origin)[None]) ** 2).sum(-1), axis=1)
    assert np.all(np.abs(np.bincount(near, minlength=3) / 4000 - t_row) < 4.5 * sd * np.sqrt(5))


def test_pseudo_count_is_a_dirichlet_prior_on_each_row():
    rng = np.random.default_rng(2)
    p = make_patches()
    labels = [[0, 0, 1, 1, 0, 1, 1, 0], [1, 1, 0, 0, 0, 0]]  # 0 -> 2 and 1 -> 2 never seen
    seqs = [labelled_sequence(rng, p, lab) for lab in labels]
    counts = hand_counts(labels, 3)
    for alpha in (0.0, 0.5):
        t = np.asarray(tr.transition_matrix(p, seqs, pseudo_count=alpha))
        expect = (counts + alpha) / np.maximum(counts.sum(1, keepdims=True) + 3 * alpha, 1)
        if alpha == 0:
            expect[2] = [0.0, 0.0, 1.0]  # an empty row stays an identity row
        np.testing.assert_allclose(t, expect, atol=1e-6)
    assert np.asarray(tr.transition_matrix(p, seqs))[0, 2] == 0  # the thesis: no wormhole
    fitted = tr.MarkovDynamics.fit(p, seqs, pseudo_count=0.5)
    np.testing.assert_allclose(fitted.transition, (counts + 0.5) / (
        counts.sum(1, keepdims=True) + 1.5), atol=1e-6)
    with pytest.raises(ValueError, match="pseudo_count"):
        tr.transition_matrix(p, seqs, pseudo_count=-1.0)


@pytest.mark.parametrize("landing", ["centre", "nearest"])
def test_each_landing_sends_the_matrix_row_to_each_patch(getkey, landing):
    """Whatever the landing, the destination of a particle in patch 0 follows row 0 of `T`;
    a jump lands on the destination's centre ("centre") or at the point of its ±2 s.d. box
    nearest the old shape ("nearest", `Patches.box_limit`), spread along its own axes."""
    p = make_patches()
    t_row = np.array([0.5, 0.3, 0.2])
    dyn = markov(p, [t_row, [0.1, 0.8, 0.1], [0.2, 0.2, 0.6]], spread=0.0, landing=landing)
    seed = np.array([100.0, 50.0, 0.1, 0.2, 1.0, 3.0], np.float32)  # b in patch 0
    out = propagate_all(dyn, getkey(), population(seed))
    patch, b = np.asarray(out.patch), np.asarray(out.s[:, 4:], np.float64)
    freq = np.bincount(patch, minlength=3) / N_SAMPLES
    assert np.all(np.abs(freq - t_row) < 4.5 * np.sqrt(t_row * (1 - t_row) / N_SAMPLES))
    origin = np.asarray(p.origin, np.float64)
    axes, lam = np.asarray(p.axes, np.float64), np.asarray(p.variances, np.float64)
    for j in (1, 2):
        if landing == "centre":
            expect = origin[j]
        else:  # project onto patch j, clip each coordinate to ±2√λ (NumPy reference)
            y = np.clip(axes[j].T @ (seed[4:] - origin[j]), -2 * np.sqrt(lam[j]),
                        2 * np.sqrt(lam[j]))
            expect = origin[j] + axes[j] @ y
        np.testing.assert_allclose(b[patch == j], np.broadcast_to(expect, b[patch == j].shape),
                                   atol=1e-4)
    np.testing.assert_allclose(b[patch == 0], np.broadcast_to(seed[4:], b[patch == 0].shape))
    with pytest.raises(ValueError, match="landing"):
        markov(p, np.eye(3), landing="far")


def _compose_reference(pose, d):
    c, s, scale = np.cos(pose[3]), np.sin(pose[3]), np.exp(pose[2])
    t = pose[:2] + scale * np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
    return np.array([t[0], t[1], pose[2] + d[2], pose[3] + d[3]])


def test_jump_pose_is_learned_in_the_shape_frame_and_applied_on_a_jump(getkey):
    """Training moves 0 -> 1 always change the pose by the same relative similarity `D`
    (in the old shape's frame) from whatever pose they start: the fit recovers `D`, and a
    propagated jump composes it with the particle's pose, a stay does not."""
    rng = np.random.default_rng(3)
    p = make_patches()
    d = np.array([2.0, -1.0, 0.2, 0.1])
    seqs = []
    for _ in range(6):
        pose = np.array([rng.uniform(50, 150), rng.uniform(50, 150), rng.uniform(-0.3, 0.3),
                         rng.uniform(-1, 1)])
        states = [np.concatenate([pose, np.asarray(p.origin[0])])]
        for label in (0, 1, 1, 0, 0):  # stays keep the pose; 1 -> 0 moves by -D's inverse
            prev = states[-1]
            new_pose = prev[:4].copy()
            if label == 1 and np.allclose(prev[4:], p.origin[0]):
                new_pose = _compose_reference(prev[:4], d)
            states.append(np.concatenate([new_pose, np.asarray(p.origin[label])]))
        seqs.append(np.stack(states).astype(np.float32))
    dyn = tr.MarkovDynamics.fit(p, seqs, jump_pose=True, pose_sd=(1e-6,) * 4, spread=0.0)
    np.testing.assert_allclose(np.asarray(dyn.jump_pose[0, 1]), d, atol=1e-4)
    np.testing.assert_allclose(np.asarray(dyn.jump_pose[0, 2]), 0.0)  # never seen
    seed = np.array([80.0, 60.0, 0.1, 0.5, 0.2, -0.1], np.float32)  # b in patch 0
    out = propagate_all(dyn, getkey(), population(seed, n=4000))
    patch, pose = np.asarray(out.patch), np.asarray(out.s[:, :4], np.float64)
    assert 0 < (patch == 1).mean() < 1
    np.testing.assert_allclose(pose[patch == 1], np.broadcast_to(
        _compose_reference(seed[:4].astype(np.float64), d), pose[patch == 1].shape), atol=1e-3)
    np.testing.assert_allclose(pose[patch == 0], np.broadcast_to(seed[:4], pose[patch == 0].shape),
                               atol=1e-4)
    with pytest.raises(ValueError, match="jump_pose"):
        tr.MarkovDynamics.fit(p, [s[:, 4:] for s in seqs], jump_pose=True)


def test_soft_source_patch_follows_soft_membership(getkey):
    p = make_patches(scale=0.12)  # origins 1.2 apart: overlapping influences
    dyn = markov(p, np.eye(3), membership="soft")  # always stay: the label is the source
    seed = np.array([0.0, 0.0, 0.0, 0.0, 0.55, 0.1], np.float32)
    want = np.asarray(p.soft_membership(jnp.asarray(seed[4:])))
    assert want.max() < 0.8 and np.sort(want)[-2] > 0.15
    patch = np.asarray(propagate_all(dyn, getkey(), population(seed)).patch)
    freq = np.bincount(patch, minlength=3) / N_SAMPLES
    assert np.all(np.abs(freq - want) < 4.5 * np.sqrt(want * (1 - want) / N_SAMPLES) + 1e-4)
    # nearest membership: always the nearest patch
    hard = markov(p, np.eye(3))
    patch = np.asarray(propagate_all(hard, getkey(), population(seed)).patch)
    assert np.all(patch == int(p.nearest(jnp.asarray(seed[4:]))))


def test_drift_learned_per_patch_and_applied(getkey):
    rng = np.random.default_rng(2)
    p = make_patches()
    d_true, c_true = np.array([[-0.3, 0.1], [0.0, -0.2]]), np.array([0.05, -0.04])
    seqs = []
    for _ in range(3):
        b = np.zeros((150, 2))
        b[0] = rng.normal(size=2) * 0.5
        for i in range(1, 150):
            b[i] = b[i - 1] + d_true @ b[i - 1] + c_true + 0.1 * rng.normal(size=2)
        seqs.append(b)
    seqs.append(labelled_sequence(rng, p, [1, 2, 1, 2]))  # patch 1 and 2: no stays
    dyn = tr.MarkovDynamics.fit(p, seqs, drift=True, ridge=0.0)
    assert dyn.use_drift
    x = np.concatenate([s[:-1] for s in seqs[:3]])
    y = np.concatenate([s[1:] for s in seqs[:3]])
    z = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    theta = np.linalg.lstsq(z, y - x, rcond=None)[0]
    np.testing.assert_allclose(dyn.drift_matrix[0], theta[:2].T, atol=1e-4)
    np.testing.assert_allclose(dyn.drift_offset[0], theta[2], atol=1e-4)
    np.testing.assert_allclose(dyn.drift_matrix[0], d_true, atol=0.08)
    np.testing.assert_allclose(dyn.drift_matrix[1:], 0.0)  # too few stays: no drift
    np.testing.assert_allclose(dyn.drift_offset[1:], 0.0)
    # a stay moves on average to b + D (b - b̄) + c
    seed = np.array([0.0, 0.0, 0.0, 0.0, 1.0, -0.5], np.float32)
    out = propagate_all(dyn, getkey(), population(seed))
    stay = np.asarray(out.s)[np.asarray(out.patch) == 0, 4:]
    want = seed[4:] + np.asarray(dyn.drift_matrix[0]) @ seed[4:] + np.asarray(dyn.drift_offset[0])
    np.testing.assert_allclose(stay.mean(0), want, atol=0.05)


# --- Fokker-Planck --------------------------------------------------------------------------


def simulate_ar2(rng, a1, a2, c, b, n):
    d = len(c)
    s = np.zeros((n, d))
    s[0] = s[1] = rng.normal(size=d)
    for i in range(2, n):
        s[i] = a1 @ s[i - 1] + a2 @ s[i - 2] + c + b @ rng.normal(size=d)
    return s


def ar_design(seqs, order):
    xs, ys = [], []
    for s in seqs:
        m = len(s) - order
        lags = [s[order - 1 - j : order - 1 - j + m] for j in range(order)]
        xs.append(np.hstack(lags + [np.ones((m, 1))]))
        ys.append(s[order:])
    return np.vstack(xs), np.vstack(ys)


def test_fokker_planck_fit_recovers_ar2():
    rng = np.random.default_rng(3)
    a1 = np.array([[1.5, 0.05, 0.0], [0.0, 1.4, 0.05], [0.05, 0.0, 1.3]])
    a2 = np.diag([-0.7, -0.6, -0.5])
    c = np.array([1.0, -0.5, 0.2])
    b = np.array([[0.5, 0.0, 0.0], [0.1, 0.3, 0.0], [-0.1, 0.05, 0.4]])
    seqs = [simulate_ar2(rng, a1, a2, c, b, 2000) for _ in range(3)]
    fp = tr.FokkerPlanck.fit(seqs)
    np.testing.assert_allclose(fp.A1, a1, atol=0.05)
    np.testing.assert_allclose(fp.A2, a2, atol=0.05)
    np.testing.assert_allclose(fp.offset, c, atol=0.15)
    bb = np.asarray(fp.B @ fp.B.T, np.float64)
    np.testing.assert_allclose(bb, b @ b.T, atol=0.03 * np.abs(b @ b.T).max())
    assert np.allclose(np.triu(np.asarray(fp.B), 1), 0.0)  # a Cholesky factor


@pytest.mark.parametrize("order", [1, 2])
def test_fokker_planck_fit_is_least_squares(order):
    # short sequences far apart: a regression row across a boundary would change the fit
    rng = np.random.default_rng(4)
    seqs = [rng.normal(size=(n, 2)).cumsum(0) + 50.0 * i for i, n in enumerate([9, 12, 7])]
    fp = tr.FokkerPlanck.fit(seqs, order=order, ridge=0.0)
    x, y = ar_design(seqs, order)
    w = np.linalg.lstsq(x, y, rcond=None)[0]
    np.testing.assert_allclose(fp.A1, w[:2].T, atol=1e-4)
    np.testing.assert_allclose(fp.A2, w[2:4].T if order == 2 else 0.0, atol=1e-4)
    np.testing.assert_allclose(fp.offset, w[-1], atol=1e-3)
    r = y - x @ w
    np.testing.assert_allclose(fp.B @ fp.B.T, r.T @ r / len(r), rtol=1e-4, atol=1e-5)


def test_fokker_planck_propagation(getkey):
    rng = np.random.default_rng(5)
    shapes = rng.normal(size=(12, 5, 2)).astype(np.float32)
    pdm = models.PDM.fit(shapes, n_modes=3, align=False)
    fp = tr.FokkerPlanck.untrained(pdm, pose_sd=(2.0, 1.0, 0.02, 0.03), shape_sd=0.5)
    sd = np.concatenate([[2.0, 1.0, 0.02, 0.03], 0.5 * np.asarray(pdm.param_sd)])
    np.testing.assert_allclose(fp.B, np.diag(sd), rtol=1e-6)
    np.testing.assert_array_equal(fp.A1, np.eye(7))
    assert fp.dim == 7 and not np.any(fp.A2) and not np.any(fp.offset)
    seed = rng.normal(size=7).astype(np.float32) * 5
    prev = seed - 3.0  # zero velocity: the previous state is ignored
    out = propagate_all(fp, getkey(), population(seed, s_prev=prev))
    s = np.asarray(out.s, np.float64)
    np.testing.assert_allclose((s.mean(0) - seed) / sd, 0.0, atol=0.03)
    np.testing.assert_allclose(np.cov(s.T) / np.outer(sd, sd), np.eye(7), atol=0.04)
    np.testing.assert_array_equal(out.patch, -1)  # passed through
    np.testing.assert_array_equal(out.s_prev, np.broadcast_to(seed, s.shape))
    # a trained process: mean A1 s + A2 s_prev + c, covariance B Bᵀ
    q = np.linalg.qr(rng.normal(size=(7, 7)))[0]
    fit = tr.FokkerPlanck(jnp.asarray(0.9 * q, jnp.float32), jnp.full((7, 7), 0.01, jnp.float32),
                          jnp.arange(7, dtype=jnp.float32), jnp.tril(fp.B + 0.01))
    s = np.asarray(propagate_all(fit, getkey(), population(seed, s_prev=prev)).s, np.float64)
    mean = np.asarray(fit.A1) @ seed + np.asarray(fit.A2) @ prev + np.arange(7)
    bb = np.asarray(fit.B @ fit.B.T, np.float64)
    assert np.all(np.abs(s.mean(0) - mean) < 4 * np.sqrt(np.diag(bb) / N_SAMPLES))
    scale = np.sqrt(np.outer(np.diag(bb), np.diag(bb)))
    np.testing.assert_allclose(np.cov(s.T) / scale, bb / scale, atol=0.04)


def test_state_sequence_reproduces_frames():
    rng = np.random.default_rng(6)
    base = rng.normal(size=(6, 2))
    shapes = base[None] + 0.1 * rng.normal(size=(30, 6, 2))
    pdm = models.PDM.fit(shapes.astype(np.float32), n_modes=8)  # spans the tangent space
    frames = 12
    angle = np.linspace(2.6, 4.0, frames)  # through +π: must come out unwrapped
    scale = np.linspace(80.0, 120.0, frames)
    shift = np.stack([np.linspace(200, 260, frames), np.linspace(150, 120, frames)], 1)
    b = 0.3 * rng.normal(size=(frames, 8)) * np.asarray(pdm.param_sd)
    local = np.asarray(jax.vmap(pdm.from_params)(jnp.asarray(b, jnp.float32)), np.float64)
    rot = np.stack([np.cos(angle), -np.sin(angle), np.sin(angle), np.cos(angle)], 1)
    rot = rot.reshape(frames, 2, 2)
    pts = scale[:, None, None] * np.einsum("tij,tnj->tni", rot, local) + shift[:, None]
    s = np.asarray(tr.state_sequence(pdm, pts.astype(np.float32)), np.float64)
    assert s.shape == (frames, 12)
    # the image instance of each state is the frame
    inst = np.asarray(jax.vmap(pdm.from_params)(jnp.asarray(s[:, 4:], jnp.float32)), np.float64)
    th, sc = s[:, 3], np.exp(s[:, 2])
    r = np.stack([np.cos(th), -np.sin(th), np.sin(th), np.cos(th)], 1).reshape(frames, 2, 2)
    rebuilt = sc[:, None, None] * np.einsum("tij,tnj->tni", r, inst) + s[:, None, :2]
    np.testing.assert_allclose(rebuilt, pts, atol=1e-3 * scale.max())
    # near the generating pose, and the angle continuous through π
    np.testing.assert_allclose(s[:, 3], angle, atol=0.1)
    np.testing.assert_allclose(s[:, 2], np.log(scale), atol=0.1)


# --- Baum-Welch -----------------------------------------------------------------------------


def hmm_case():
    rng = np.random.default_rng(7)
    means = np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]])
    covs = np.array([[[1.0, 0.3], [0.3, 0.8]], [[0.6, -0.2], [-0.2, 0.9]],
                     [[0.7, 0.0], [0.0, 0.5]]])
    true_t = np.array([[0.8, 0.15, 0.05], [0.1, 0.7, 0.2], [0.3, 0.1, 0.6]])
    seqs = []
    for n in (120, 90, 150):
        state, xs = 0, []
        for _ in range(n):
            xs.append(rng.multivariate_normal(means[state], covs[state]))
            state = rng.choice(3, p=true_t[state])
        seqs.append(np.array(xs))
    start_t = np.full((3, 3), 1.0 / 3) + np.diag([0.1, 0.0, -0.05])
    start_t /= start_t.sum(1, keepdims=True)
    return means, covs, start_t, np.array([0.5, 0.3, 0.2]), seqs


def test_baum_welch_matches_hmmlearn():
    hmm = pytest.importorskip("hmmlearn.hmm")
    means, covs, t0, pi0, seqs = hmm_case()
    n_iter = 6
    ref = hmm.GaussianHMM(n_components=3, covariance_type="full", params="st", init_params="",
                          n_iter=n_iter, tol=-np.inf)
    ref.means_, ref.covars_, ref.startprob_, ref.transmat_ = means, covs, pi0, t0
    ref.fit(np.concatenate(seqs), lengths=[len(s) for s in seqs])
    with jax.enable_x64(True):
        t, pi, ll = tr.baum_welch(t0, pi0, means, covs, seqs, n_iter=n_iter)
        assert t.dtype == jnp.float64
        t, pi, ll = np.asarray(t), np.asarray(pi), np.asarray(ll)
    np.testing.assert_allclose(t, ref.transmat_, atol=1e-6)
    np.testing.assert_allclose(pi, ref.startprob_, atol=1e-6)
    np.testing.assert_allclose(ll, list(ref.monitor_.history), rtol=1e-9)
    assert np.all(np.diff(ll) >= -1e-9)
    assert np.abs(t - t0).max() > 0.05  # it did move


def test_refine_is_baum_welch_from_the_markov_matrix():
    rng = np.random.default_rng(8)
    p = make_patches(scale=0.3)  # overlapping emissions: the posterior is not the count
    labels = [rng.choice(3, size=60, p=[0.5, 0.3, 0.2]) for _ in range(2)]
    seqs = [labelled_sequence(rng, p, lab, noise=0.5) for lab in labels]
    dyn = tr.MarkovDynamics.fit(p, seqs)
    means, covs = tr.patch_emissions(p, floor=0.1)
    # emissions: P diag(λ) Pᵀ + floor·min λ, full rank even for the 1-D patch
    ax = np.asarray(p.axes)
    np.testing.assert_allclose(covs[1], np.outer(ax[1][:, 0], ax[1][:, 0]) * 0.4
                               + 0.01 * np.eye(2), atol=1e-6)
    assert np.linalg.eigvalsh(np.asarray(covs)).min() > 0.009
    np.testing.assert_array_equal(means, p.origin)
    new = dyn.refine(seqs, n_iter=5, floor=0.1)
    t, _, ll = tr.baum_welch(dyn.transition, jnp.full(3, 1 / 3, jnp.float32), means, covs,
                             seqs, n_iter=5)
    np.testing.assert_allclose(new.transition, t, atol=1e-6)
    np.testing.assert_allclose(new.cumulative, tr.cumulative_matrix(t), atol=1e-6)
    np.testing.assert_allclose(np.asarray(new.transition).sum(1), 1.0, atol=1e-5)
    assert np.all(np.diff(np.asarray(ll)) >= -1e-3 * np.abs(np.asarray(ll)).max() * 1e-3)
    assert np.abs(np.asarray(new.transition) - np.asarray(dyn.transition)).max() > 0.01
    np.testing.assert_array_equal(new.patches.origin, dyn.patches.origin)
    assert new.membership == dyn.membership and new.spread == dyn.spread


# --- bad input ------------------------------------------------------------------------------


def test_bad_input_raises_naming_the_argument():
    p = make_patches()
    good = np.zeros((5, 2))
    cases = [
        (lambda: tr.transition_matrix(p, []), "sequences"),
        (lambda: tr.transition_matrix(p, [np.zeros(5)]), r"sequences\[0\]"),
        (lambda: tr.transition_matrix(p, [good, np.zeros((5, 3))]), "sequences"),
        (lambda: tr.transition_matrix(p, [np.zeros((5, 3))]), "sequences"),
        (lambda: tr.transition_matrix(p, [good, np.full((4, 2), np.nan)]), r"sequences\[1\]"),
        (lambda: tr.transition_matrix(p, [np.zeros((1, 2))]), r"sequences\[0\]"),
        (lambda: tr.transition_matrix("hpdm", [good]), "hpdm_or_patches"),
        (lambda: tr.cumulative_matrix(np.ones((2, 3))), "transition"),
        (lambda: tr.MarkovDynamics.fit(p, [good], membership="far"), "membership"),
        (lambda: tr.MarkovDynamics.fit(p, [good], pose_sd=(1.0, 2.0)), "pose_sd"),
        (lambda: tr.MarkovDynamics.fit(object(), [good]), "hpdm"),
        (lambda: markov(p, np.eye(2)), "transition"),
        (lambda: tr.FokkerPlanck.fit([np.zeros((3, 2))]), r"sequences\[0\]"),  # order 2: >= 4
        (lambda: tr.FokkerPlanck.fit([np.zeros((6, 2)), np.zeros((6, 3))]), "sequences"),
        (lambda: tr.FokkerPlanck.fit([np.full((6, 2), np.inf)]), r"sequences\[0\]"),
        (lambda: tr.FokkerPlanck.fit([np.zeros((6, 2))]), "sequences"),  # 4 rows < 5 coeffs
        (lambda: tr.FokkerPlanck.fit("abc"), "sequences"),
        (lambda: tr.FokkerPlanck.fit([good], order=3), "order"),
        (lambda: tr.baum_welch(np.ones((3, 3)), np.ones(3) / 3, np.zeros((3, 2)),
                               np.tile(np.eye(2), (3, 1, 1)), [good]), "transition"),
        (lambda: tr.baum_welch(np.eye(3), np.ones(3) / 3, np.zeros((3, 2)),
                               np.tile(np.eye(2), (2, 1, 1)), [good]), "covariances"),
        (lambda: tr.baum_welch(np.eye(3), np.ones(3) / 3, np.zeros((3, 2)),
                               -np.tile(np.eye(2), (3, 1, 1)), [good]), "covariances"),
        (lambda: tr.baum_welch(np.eye(3), np.ones(3) / 3, np.zeros((3, 2)),
                               np.tile(np.eye(2), (3, 1, 1)), [np.zeros((5, 3))]), "sequences"),
        (lambda: tr.baum_welch(np.eye(3), np.ones(2) / 2, np.zeros((3, 2)),
                               np.tile(np.eye(2), (3, 1, 1)), [good]), "start"),
    ]
    for fn, name in cases:
        with pytest.raises(ValueError, match=f"^{name}"):
            fn()
    # the constructor: __check_init__'s ValueError, or the runtime type checker's TypeError first
    with pytest.raises((ValueError, TypeError), match="A2"):
        tr.FokkerPlanck(jnp.eye(2), jnp.eye(3), jnp.zeros(2), jnp.eye(2))
    dyn = markov(p, np.eye(3))
    pop = tr.particles(jnp.zeros((3, 6)))
    with pytest.raises(ValueError, match="^particle"):
        tr.conditional_samples(jax.random.key(0), dyn, pop, 4)
    with pytest.raises(ValueError, match="^n"):
        tr.conditional_samples(jax.random.key(0), dyn, tr.particles(jnp.zeros(6)), 0)


def test_state_sequence_and_untrained_bad_input():
    rng = np.random.default_rng(9)
    pdm = models.PDM.fit(rng.normal(size=(8, 5, 2)).astype(np.float32), n_modes=2, align=False)
    with pytest.raises(ValueError, match="^shapes"):
        tr.state_sequence(pdm, np.zeros((4, 6, 2)))  # wrong landmark count
    with pytest.raises(ValueError, match="^shapes"):
        tr.state_sequence(pdm, np.zeros((6, 2)))
    with pytest.raises(ValueError, match="^shapes"):
        tr.state_sequence(pdm, np.full((3, 5, 2), np.nan))
    with pytest.raises(ValueError, match="^pose_sd"):
        tr.FokkerPlanck.untrained(pdm, pose_sd=(1.0, 1.0, -0.1, 0.1))
    with pytest.raises(ValueError, match="^shape_sd"):
        tr.FokkerPlanck.untrained(pdm, shape_sd=-1.0)
