"""Automatic mapping design (Heap 1998, §3.3): model size, the distance-variance matrix, set
growing, the pair pivots of eqs 3.4-3.9, the 'compacter' and the 'annotator' (2D, 3D, the
IMM hands), and their input checks.

Problem sizes repeat on purpose (pivoting arm E=40, P=32; 3D body E=30, N=28) so that each
jit compile is shared between tests."""

import collections

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import data, geometry, models
from jaxshape.models import pivots

TRUE_PIVOT = np.array([50.0, 0.0])


def main_pivot_error(result, truth):
    """Error of the pivot the most landmarks are polar about (the thesis's "single pivot"),
    from the largest child set using it; `None` when no pivot was accepted."""
    if not result.parents:
        return None
    m = result.mapping
    support = collections.Counter(m.centre[p] for p in m.polar_landmarks)
    children = list(result.pivot_landmark)
    if support:          # (every child's landmarks may also lie in earlier sets: none polar)
        best = max(support.items(), key=lambda kv: (kv[1], -kv[0]))[0]
        children = [c for c in children if result.pivot_landmark[c] == best]
    child = max(children, key=lambda c: (len(result.rigid_sets[c]), -c))
    return float(np.linalg.norm(result.pivots[child] - truth, axis=-1).mean())


def assert_hybrid_pdm_reproduces(result):
    """The annotator's augmented shapes and mapping make a hybrid PDM (all the variance) that
    reproduces every aligned training shape: `from_params(to_params(x)) == x`."""
    hpdm = models.HybridPDM.fit(result.shapes, result.mapping, 1.0)
    x = geometry.procrustes(result.shapes, np.asarray(hpdm.mapping.kind) == 0).aligned
    back = jax.jit(jax.vmap(lambda s: hpdm.from_params(hpdm.to_params(s))))(x)
    np.testing.assert_allclose(back, x, atol=1e-3)


def arm_trials(sigma_n, seed=11, n=4, sigma_a=20.0, e=40, p=32):
    keys = jax.random.split(jax.random.key(seed), n)
    return jax.vmap(lambda k: data.pivoting_arm(k, sigma_a, sigma_n, e, p).shapes)(keys)


# ------------------------------------------------------------------------------- building blocks


def test_model_size_is_the_longest_bounding_box_side():
    rect = np.array([[0.0, 0.0], [30.0, 0.0], [30.0, 80.0], [0.0, 80.0]])
    assert pivots.model_size(rect) == pytest.approx(80.0)
    assert pivots.model_size(np.c_[rect, np.zeros(4)] + 5.0) == pytest.approx(80.0)
    with pytest.raises(ValueError, match="mean_shape"):
        pivots.model_size(np.zeros((3, 4, 2)))


def test_distance_variance_is_zero_for_similar_shapes_and_grows_across_a_pivot(getkey):
    arm = data.pivoting_arm(getkey(), 20.0, 0.0, 40, 32)
    poses = jax.vmap(geometry.Similarity2D)(jnp.zeros((40, 2)) + 7.0, jnp.linspace(0.5, 2, 40),
                                            jnp.linspace(-1, 1, 40))
    body = jnp.broadcast_to(arm.shapes[0, :16], (40, 16, 2))
    d_rigid = np.asarray(pivots.distance_variance_matrix(jax.vmap(lambda p, x: p.apply(x))(
        poses, body)))
    assert d_rigid.shape == (16, 16) and np.abs(d_rigid).max() < 1e-9
    d = np.asarray(pivots.distance_variance_matrix(arm.shapes))
    np.testing.assert_allclose(d, d.T, atol=1e-12)
    assert np.all(np.diag(d) == 0)
    # body-arm pairs vary far more than pairs within a part
    assert np.median(d[:16, 16:]) > 20 * max(np.median(d[:16, :16]), np.median(d[16:, 16:]))
    with pytest.raises(ValueError, match="shapes"):
        pivots.distance_variance_matrix(np.zeros((5, 1, 2)))


def test_grow_rigid_sets_finds_blocks_base_set_and_drops_small_sets():
    n = 9
    block = np.full((n, n), 1.0)
    for part in ([0, 1, 2, 3], [4, 5, 6], [7, 8]):
        block[np.ix_(part, part)] = 0.01
    np.fill_diagonal(block, 0.0)
    assert pivots.grow_rigid_sets(block, 0.1) == ((0, 1, 2, 3), (4, 5, 6))
    # a base set stands as a set of its own and others may grow into it in stage 3
    block[np.ix_([3, 4], [3, 4])] = 0.02
    np.fill_diagonal(block, 0.0)
    sets = pivots.grow_rigid_sets(block, 0.1, base_set=(0, 1, 2, 3))
    assert (0, 1, 2, 3) in sets and (4, 5, 6) in sets
    assert pivots.grow_rigid_sets(block, 0.1, min_size=2)[-1] == (7, 8)
    with pytest.raises(ValueError, match="distance_variance"):
        pivots.grow_rigid_sets(np.zeros((3, 4)), 0.1)
    with pytest.raises(ValueError, match="threshold"):
        pivots.grow_rigid_sets(block, -1.0)
    with pytest.raises(ValueError, match="base_set"):
        pivots.grow_rigid_sets(block, 0.1, base_set=(12,))


def test_pair_pivots_exact_and_the_printed_eq_3_7():
    """Noise-free frames give the pivot exactly; and eq 3.7 as printed (J, K with the b
    columns as given) solves the same normal equations for (u_a, v_a, -u_b, -v_b)."""
    arm = data.pivoting_arm(jax.random.key(3), 20.0, 0.0, 40, 32)
    masks = jnp.asarray(np.stack([np.arange(32) < 16, np.arange(32) >= 16]))
    out = jax.jit(pivots.pair_pivots, static_argnums=2)(arm.shapes, masks, 1e-6)
    np.testing.assert_allclose(out.pivot[0, 1], np.broadcast_to(TRUE_PIVOT, (40, 2)), atol=2e-3)
    np.testing.assert_allclose(out.pivot[0, 1], out.pivot[1, 0], atol=2e-3)
    assert float(out.variability[0, 1]) < 1e-2 and float(out.size_ratio_dev[0, 1]) < 1e-4
    assert float(out.angle_sd_deg[0, 1]) == pytest.approx(
        np.rad2deg(np.std(np.asarray(arm.angles))), rel=1e-3)

    from jaxshape.models.pivots._pair_pivots import set_frames

    a_mat, t = (np.asarray(v, np.float64) for v in set_frames(arm.shapes, masks.astype(float)))
    p, q = a_mat[..., 0, 0], a_mat[..., 1, 0]
    s, tt = t[..., 0], t[..., 1]
    jj = np.stack([p[0], -q[0], p[1], -q[1]], -1)
    kk = np.stack([q[0], p[0], q[1], p[1]], -1)
    lhs = np.einsum("ei,ej->ij", jj, jj) + np.einsum("ei,ej->ij", kk, kk)
    rhs = ((s[1] - s[0])[:, None] * jj + (tt[1] - tt[0])[:, None] * kk).sum(0)
    printed = np.linalg.solve(lhs, rhs)
    ua, ub = printed[:2], -printed[2:]
    ga = np.einsum("eij,j->ei", a_mat[0], ua) + t[0]
    gb = np.einsum("eij,j->ei", a_mat[1], ub) + t[1]
    np.testing.assert_allclose(0.5 * (ga + gb), np.broadcast_to(TRUE_PIVOT, (40, 2)), atol=1e-3)


# ---------------------------------------------------------------------------------- compacter


def test_compacter_on_the_lamp_beats_the_hand_mapping(getkey):
    shapes = data.lamp10(getkey(), 30).shapes
    result = pivots.compacter(shapes)
    fit = models.HybridPDM.fit(shapes, result.mapping, 1.0, weights=None)
    hand = models.HybridPDM.fit(shapes, models.HybridMapping.create(10, data.LAMP10_MAPPING), 1.0,
                                weights=None)
    assert result.eigenvalue_sum == pytest.approx(float(fit.eigenvalues.sum()), rel=1e-4)
    assert result.eigenvalue_sum <= float(hand.eigenvalues.sum())
    assert result.eigenvalue_sum <= float(models.PDM.fit(shapes, 1.0).eigenvalues.sum()) + 1e-3
    # the assignment order is a placement order: references always come first, no cycle
    order = result.order
    assert sorted(order) == list(range(10)) and order[: len(result.base_set)] == result.base_set
    m = result.mapping
    for p in m.polar_landmarks:
        assert order.index(m.centre[p]) < order.index(p) and order.index(m.axis[p]) < order.index(p)
    assert all(m.kind[b] == 0 for b in result.base_set)
    x = jax.vmap(m.inverse)(jax.vmap(m.forward)(shapes))
    np.testing.assert_allclose(x, shapes, atol=1e-2)


def test_compacter_makes_a_swinging_arm_polar_about_the_body():
    arm = data.pivoting_arm(jax.random.key(5), 20.0, 0.5, 40, 32)
    result = pivots.compacter(arm.shapes, weights=np.r_[np.ones(16), np.zeros(16)])
    m = result.mapping
    # the (still) body and the arm's landmarks near the pivot make the base set ...
    assert set(range(16)) <= set(result.base_set)
    near = np.linalg.norm(np.asarray(arm.shapes[0]) - TRUE_PIVOT, axis=-1) < 35.0
    assert all(i < 16 or near[i] for i in result.base_set)
    # ... and every other arm landmark moves on an arc (often about its neighbour, whose
    # angle to the previous one never changes on a rigid arm: the most compact choice)
    swinging = [p for p in range(16, 32) if p not in result.base_set]
    assert len(swinging) >= 8 and all(m.kind[p] == 1 for p in swinging)
    cartesian = models.HybridPDM.fit(arm.shapes, models.HybridMapping.create(32), 1.0,
                                     weights=None)
    assert result.eigenvalue_sum < 0.5 * float(cartesian.eigenvalues.sum())


# ------------------------------------------------------------------------- annotator, 2D


@pytest.mark.parametrize("sigma_n, tolerance", [(0.0, 0.5), (1.0, 3.0), (3.0, 8.0)])
def test_annotator_finds_the_pivoting_arm_pivot(sigma_n, tolerance):
    shapes = arm_trials(sigma_n)
    threshold = pivots.rigid_threshold_for_noise(shapes[0], sigma_n)
    results = pivots.annotator_batch(shapes, rigid_threshold=threshold)
    errors = [main_pivot_error(r, TRUE_PIVOT) for r in results]
    assert all(e is not None and e < tolerance for e in errors), errors
    if sigma_n == 1.0:
        # the rigid sets separate body from arm
        for r in results:
            body = max(r.rigid_sets, key=lambda s: sum(i < 16 for i in s))
            limb = max(r.rigid_sets, key=lambda s: sum(i >= 16 for i in s))
            assert sum(i < 16 for i in body) >= 12 and sum(i >= 16 for i in body) <= 1
            assert sum(i >= 16 for i in limb) >= 12 and sum(i < 16 for i in limb) <= 1
        # the augmented shapes and the mapping make a hybrid PDM that reproduces them
        r = results[0]
        assert r.shapes.shape[1] == 32 + len(set(l for l in r.pivot_landmark.values() if l >= 32))
        assert_hybrid_pdm_reproduces(r)


def chain_shapes(seed, e=40, noise=0.3):
    """A 16-landmark body and a two-link finger of 8 + 8 landmarks (the pivoting-arm test's
    size, to share its compiles): link 2 pivots on the end of link 1, which pivots on the
    body at (36, 0), like the thumb of Fig 3.9."""
    rng = np.random.default_rng(seed)
    body = np.array([[x, y] for x in (-30, -10, 10, 30) for y in (-25, -8, 8, 25)], float)
    link = np.array([[x, y] for x in (8, 20, 32, 44) for y in (-6, 6)], float)
    a1, a2 = np.deg2rad(25) * rng.standard_normal((2, e))
    out = []
    for t1, t2 in zip(a1, a2):
        r1 = np.array([[np.cos(t1), -np.sin(t1)], [np.sin(t1), np.cos(t1)]])
        r2 = np.array([[np.cos(t1 + t2), -np.sin(t1 + t2)], [np.sin(t1 + t2), np.cos(t1 + t2)]])
        p1 = np.array([36.0, 0.0])
        p2 = p1 + r1 @ [52.0, 0.0]
        out.append(np.concatenate([body, link @ r1.T + p1, link @ r2.T + p2]))
    out = np.asarray(out)
    return (out + noise * rng.standard_normal(out.shape)).astype(np.float32)


def link_set(result, lo, hi):
    """The rigid set holding most of landmarks `lo..hi-1`; it must hold at least 6 of them
    and nothing else but the next link's first two (at the joint)."""
    g = max(range(len(result.rigid_sets)),
            key=lambda g: sum(lo <= i < hi for i in result.rigid_sets[g]))
    members = result.rigid_sets[g]
    assert sum(lo <= i < hi for i in members) >= 6
    assert sum(not lo <= i < hi + 2 for i in members) == 0
    return g


def test_annotator_chains_pivots_like_the_thumb():
    shapes = np.stack([chain_shapes(seed) for seed in range(4)])
    threshold = pivots.rigid_threshold_for_noise(shapes[0], 0.3)
    for r in pivots.annotator_batch(shapes, rigid_threshold=threshold):
        root = r.rigid_sets[r.root]
        assert len(root) >= 10 and max(root) < 16                  # the body is the root

        link1, link2 = link_set(r, 16, 24), link_set(r, 24, 32)
        assert r.parents[link1] == r.root and r.parents[link2] == link1
        p1, p2 = r.pivot_landmark[link1], r.pivot_landmark[link2]
        m = r.mapping
        assert m.kind[p1] == 0 and m.kind[p2] == 1 and m.centre[p2] == p1  # pivot about pivot
        own = set(r.rigid_sets[link2]) - set(r.rigid_sets[link1])
        assert own and all(m.centre[j] == p2 for j in own)
        assert np.linalg.norm(r.pivots[link1] - [36.0, 0.0], axis=-1).mean() < 1.0
    x = jax.vmap(m.inverse)(jax.vmap(m.forward)(r.shapes))
    np.testing.assert_allclose(x, r.shapes, atol=1e-2)


# ------------------------------------------------------------------------- annotator, 3D


_rotation_3d = jax.jit(geometry.rotation_matrix_3d)  # one compile for every example


def hinged_3d(seed, e=30, sigma_a=20.0, noise=0.3):
    """A rigid 3D body and a rod hinged to it about the line x = 50, y = 0 (along z), each
    example under its own rotation and translation. Returns shapes and the poses."""
    rng = np.random.default_rng(seed)
    body = rng.uniform([-50, -30, -20], [50, 30, 20], (16, 3))
    rod = np.stack([np.linspace(8, 88, 12), rng.choice([-8, 8], 12), rng.choice([-8, 8], 12)], 1)
    angles = np.deg2rad(sigma_a) * rng.standard_normal(e)
    shapes, rotations, shifts = [], [], []
    for t in angles:
        rz = np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])
        x = np.concatenate([body, rod @ rz.T + [50.0, 0, 0]])
        g = np.asarray(_rotation_3d(rng.standard_normal(3), 0.3 * rng.standard_normal()))
        shift = rng.normal(0, 5, 3)
        shapes.append(x @ g.T + shift + noise * rng.standard_normal(x.shape))
        rotations.append(g)
        shifts.append(shift)
    return np.asarray(shapes, np.float32), np.asarray(rotations), np.asarray(shifts)


def test_annotator_3d_finds_the_hinge_line_and_round_trips():
    shapes, rotations, shifts = hinged_3d(0)
    r = pivots.annotator(shapes, rigid_threshold=pivots.rigid_threshold_for_noise(shapes, 0.3))
    rod = max(r.pivots, key=lambda c: sum(i >= 16 for i in r.rigid_sets[c]))
    assert sum(i >= 16 for i in r.rigid_sets[rod]) >= 10
    local = np.einsum("eji,ej->ei", rotations, r.pivots[rod] - shifts)     # back to the model
    off_line = np.hypot(local[:, 0] - 50.0, local[:, 1])
    assert off_line.mean() < 1.5
    # regularised toward the centroids: near the middle of the hinge's extent, not far along
    assert abs(local[:, 2].mean()) < 10.0
    m = r.mapping
    assert all(m.kind[j] == 2 for j in range(16, 28) if r.rigid_sets[rod].count(j))
    assert_hybrid_pdm_reproduces(r)


def test_compacter_3d_uses_cylindrical_or_spherical_and_is_compact():
    shapes, _, _ = hinged_3d(1)
    result = pivots.compacter(shapes, weights=np.r_[np.ones(16), np.zeros(12)])
    kinds = set(result.mapping.kind)
    assert kinds <= {0, 2, 3} and kinds & {2, 3}
    cartesian = models.HybridPDM.fit(shapes, models.HybridMapping.create(28, dim=3), 1.0,
                                     weights=np.r_[np.ones(16), np.zeros(12)])
    assert result.eigenvalue_sum < float(cartesian.eigenvalues.sum())


# ------------------------------------------------------------------------------ real hands


PALM = {0, 1, 2, 10, 11, 12, 13, 21, 22, 23, 31, 32, 33, 41, 42, 43, 51, 52, 53, 54, 55}


def test_annotator_on_the_imm_hands(shared_data):
    from jaxshape import io

    hands = io.load_imm_hands().shapes
    # as benchmarks/fig3_8_9.py runs it: Cootes's weighted alignment, a 2.5% static base
    # set, pixel thresholds scaled to a 200-px hand
    scale = pivots.model_size(hands.mean(0)) / 200.0
    r = pivots.annotator(hands, static_threshold=0.025, max_variability=5.0 * scale,
                         merge_distance=5.0 * scale, weights=geometry.landmark_weights(hands))
    assert len(r.rigid_sets) >= 3 and r.root == 0
    largest = r.rigid_sets[0]
    assert np.mean([i in PALM for i in largest]) >= 0.75
    assert len(r.parents) >= 3
    hpdm = models.HybridPDM.fit(r.shapes, r.mapping, 0.95)
    assert hpdm.n_params >= 1 and np.all(np.isfinite(np.asarray(hpdm.mean)))


# ----------------------------------------------------------------------------------- input


@pytest.mark.parametrize("fn", [pivots.compacter, pivots.annotator])
def test_bad_input_names_the_argument(fn):
    good = np.asarray(arm_trials(1.0, n=1)[0])
    bad = good.copy()
    bad[2, 3, 0] = np.nan
    with pytest.raises(ValueError, match="shapes.*finite"):
        fn(bad)
    with pytest.raises(ValueError, match="shapes"):
        fn(good[0])
    with pytest.raises(ValueError, match="shapes.*at least 3 examples"):
        fn(good[:2])
    with pytest.raises(ValueError, match="weights"):
        fn(good, weights=np.ones(5))
    name = "base_threshold" if fn is pivots.compacter else "rigid_threshold"
    with pytest.raises(ValueError, match=name):
        fn(good, **{name: -1.0})
    with pytest.raises(ValueError, match="shapes"):
        pivots.annotator_batch(good)
    with pytest.raises(ValueError, match="sigma_n"):
        pivots.rigid_threshold_for_noise(good, -1.0)
