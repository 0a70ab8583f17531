"""Synthetic data sets with ground truth: the lamps, the pivoting arm, the 2D shape spaces."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxshape.data as data


def _pairwise(shapes):
    """`(..., N, N)` distances between every pair of landmarks."""
    shapes = np.asarray(shapes, dtype=np.float64)
    return np.linalg.norm(shapes[..., :, None, :] - shapes[..., None, :, :], axis=-1)


def _wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def _direction(vectors):
    """Angle of vectors given in image coordinates (y down), measured with y up."""
    vectors = np.asarray(vectors, dtype=np.float64)
    return np.arctan2(-vectors[..., 1], vectors[..., 0])


# ------------------------------------------------------------------------------------- lamp10


def test_lamp10_rigid_pairs_fixed_after_pose_scale(getkey):
    lamps = data.lamp10(getkey(), n_examples=30, noise=0.0)
    assert lamps.shapes.shape == (30, 10, 2)
    assert lamps.shapes.dtype == jnp.float32
    assert lamps.angles.shape == (30, 3)
    scale = np.asarray(lamps.poses.scale, dtype=np.float64)
    assert scale.shape == (30,)
    assert np.std(scale) > 0.01  # the poses really vary, so the division is doing something
    dist = _pairwise(lamps.shapes) / scale[:, None, None]
    for i, j in data.LAMP10_RIGID_PAIRS:
        np.testing.assert_allclose(dist[:, i, j], dist[0, i, j], rtol=1e-4, err_msg=f"{i}-{j}")
    np.testing.assert_allclose(dist[:, 2, 4], 100.0, rtol=1e-4)  # lower arm
    np.testing.assert_allclose(dist[:, 4, 6], 90.0, rtol=1e-4)  # upper arm
    np.testing.assert_allclose(dist[:, 0, 1], 60.0, rtol=1e-4)  # base
    np.testing.assert_allclose(dist[:, 2, 3], math.hypot(50.0, 8.0), rtol=1e-4)
    # Pairs across a joint are not rigid: the articulation is real.
    assert np.std(dist[:, 0, 6]) > 10.0
    assert np.std(dist[:, 2, 8]) > 10.0


def test_lamp10_rigid_pairs_cover_each_part():
    pairs = {tuple(sorted(p)) for p in data.LAMP10_RIGID_PAIRS}
    for part in [(0, 1, 2), (2, 3, 4), (4, 5, 6), (6, 7, 8, 9)]:
        for a in part:
            for b in part:
                if a < b:
                    assert (a, b) in pairs
    assert (0, 4) not in pairs and (2, 6) not in pairs and (4, 7) not in pairs
    edges = {tuple(sorted(e)) for e in data.LAMP10_EDGES}
    assert {i for e in edges for i in e} == set(range(10))


def test_lamp10_shapes_are_poses_of_the_angles(getkey):
    lamps = data.lamp10(getkey(), n_examples=30, noise=0.0)
    frame = np.asarray(jax.jit(jax.vmap(data.lamp10_from_angles))(lamps.angles))
    s = np.asarray(lamps.poses.scale)[:, None, None]
    c = np.cos(np.asarray(lamps.poses.angle))[:, None]
    n = np.sin(np.asarray(lamps.poses.angle))[:, None]
    x, y = frame[..., 0], frame[..., 1]
    expected = s * np.stack([c * x - n * y, n * x + c * y], axis=-1)
    expected = expected + np.asarray(lamps.poses.translation)[:, None]
    np.testing.assert_allclose(lamps.shapes, expected, atol=1e-3)


def test_lamp10_angles_ranges_and_meaning(getkey):
    lamps = data.lamp10(getkey(), n_examples=400, noise=0.0, pose_jitter=False)
    a1, a2, a3 = np.asarray(lamps.angles, dtype=np.float64).T
    assert np.all((a1 >= np.deg2rad(45) - 1e-6) & (a1 <= np.deg2rad(135) + 1e-6))
    assert np.all((a2 >= np.deg2rad(-135) - 1e-6) & (a2 <= np.deg2rad(-45) + 1e-6))
    assert np.all((a3 >= -np.pi) & (a3 < np.pi))
    beta = np.rad2deg(_wrap(a1 + a2 + a3))
    assert abs(np.mean(beta) + 90.0) < 4.0 and abs(np.std(beta) - 20.0) < 3.0
    x = np.asarray(lamps.shapes, dtype=np.float64)
    # Without pose jitter the base sits still at (160, 200), y flipped (P1 above the base).
    base = np.array([[130.0, 200.0], [190.0, 200.0], [160.0, 180.0]])
    np.testing.assert_allclose(x[:, :3], np.broadcast_to(base, (400, 3, 2)), atol=1e-4)
    np.testing.assert_allclose(_wrap(_direction(x[:, 4] - x[:, 2]) - a1), 0.0, atol=1e-4)
    phi2 = _direction(x[:, 6] - x[:, 4])
    np.testing.assert_allclose(_wrap(phi2 - (a1 + a2)), 0.0, atol=1e-4)
    head_axis = _direction((x[:, 8] + x[:, 9]) / 2 - x[:, 6])
    np.testing.assert_allclose(_wrap(head_axis - (a1 + a2 + a3)), 0.0, atol=1e-4)


def test_lamp10_mapping_angles_track_the_joints(getkey):
    lamps = data.lamp10(getkey(), n_examples=30, noise=0.0)
    x = np.asarray(lamps.shapes, dtype=np.float64)
    assert set(data.LAMP10_MAPPING) == set(range(3, 10))
    rigid = {tuple(sorted(p)) for p in data.LAMP10_RIGID_PAIRS}
    joint = {3: 0, 4: 0, 5: 1, 6: 1, 7: 2, 8: 2, 9: 2}
    for p, (c, a) in data.LAMP10_MAPPING.items():
        assert tuple(sorted((p, c))) in rigid and tuple(sorted((c, a))) in rigid
        # The polar angle of p about c, from the axis c -> a (the hybrid PDM's parameter),
        # moves with one joint only: angle - joint angle is constant over the set.
        theta = _direction(x[:, p] - x[:, c]) - _direction(x[:, a] - x[:, c])
        offset = _wrap(theta - np.asarray(lamps.angles[:, joint[p]], dtype=np.float64))
        np.testing.assert_allclose(_wrap(offset - offset[0]), 0.0, atol=1e-3, err_msg=str(p))


def test_lamp10_noise_level(getkey):
    key = getkey()
    clean = data.lamp10(key, n_examples=400, noise=0.0, pose_jitter=False)
    noisy = data.lamp10(key, n_examples=400, noise=2.0, pose_jitter=False)
    np.testing.assert_array_equal(clean.angles, noisy.angles)
    residual = np.asarray(noisy.shapes - clean.shapes)
    assert abs(np.std(residual) - 2.0) < 0.1 and abs(np.mean(residual)) < 0.1


def test_lamp10_vmap_over_keys_and_noise(getkey):
    keys = jax.random.split(getkey(), 3)
    noise = jnp.array([0.0, 1.0, 0.5])
    batched = jax.vmap(lambda k, s: data.lamp10(k, 30, s))(keys, noise)
    assert batched.shapes.shape == (3, 30, 10, 2) and batched.poses.scale.shape == (3, 30)
    np.testing.assert_allclose(batched.shapes[2], data.lamp10(keys[2], 30, 0.5).shapes, atol=1e-4)


# ------------------------------------------------------------------------------------- lamp49


def test_lamp49_parts_rigid_and_base_fixed(getkey):
    lamps = data.lamp49(getkey(), n_examples=500)
    assert lamps.shapes.shape == (500, 49, 2) and lamps.angles.shape == (500, 3)
    parts = data.LAMP49_PARTS
    assert [len(parts[k]) for k in ("base", "lower_arm", "upper_arm", "head")] == [9, 12, 12, 16]
    assert sorted(np.concatenate(list(parts.values())).tolist()) == list(range(49))
    x = np.asarray(lamps.shapes, dtype=np.float64)
    np.testing.assert_allclose(
        x[:, parts["base"]], np.broadcast_to(x[:1, parts["base"]], (500, 9, 2))
    )
    for name, index in parts.items():
        d = _pairwise(x[:, index])
        np.testing.assert_allclose(d, np.broadcast_to(d[0], d.shape), atol=2e-3, err_msg=name)
    lower = x[:, parts["lower_arm"]]
    np.testing.assert_allclose(_pairwise(lower)[:, 0, 5], 100.0, atol=1e-3)  # one long side
    np.testing.assert_allclose(_pairwise(lower)[:, 0, 11], 8.0, atol=1e-3)  # across the end
    upper = x[:, parts["upper_arm"]]
    np.testing.assert_allclose(_pairwise(upper)[:, 0, 5], 90.0, atol=1e-3)
    # Across parts nothing is rigid.
    assert np.std(_pairwise(x)[:, 0, 40]) > 10.0


def test_lamp49_pivots_join_the_parts(getkey):
    lamps = data.lamp49(getkey(), n_examples=500)
    x = np.asarray(lamps.shapes, dtype=np.float64)
    pivots = np.asarray(jax.jit(jax.vmap(data.lamp49_pivots))(lamps.angles), dtype=np.float64)
    index = {name: i for i, name in enumerate(data.LAMP49_PARTS)}
    assert len(data.LAMP49_PIVOTS) == 3
    for k, (parent, child) in enumerate(data.LAMP49_PIVOTS):
        for part in (parent, child):
            assert part in index
            r = np.linalg.norm(x[:, data.LAMP49_PARTS[part]] - pivots[:, k, None], axis=-1)
            np.testing.assert_allclose(r, np.broadcast_to(r[0], r.shape), atol=2e-3)
    np.testing.assert_allclose(pivots[:, 0], [[0.0, -20.0]] * 500, atol=1e-5)
    np.testing.assert_allclose(
        np.linalg.norm(pivots[:, 1] - pivots[:, 0], axis=-1), 100.0, rtol=1e-5
    )
    np.testing.assert_allclose(
        np.linalg.norm(pivots[:, 2] - pivots[:, 1], axis=-1), 90.0, rtol=1e-5
    )
    a1, a2 = np.asarray(lamps.angles[:, 0]), np.asarray(lamps.angles[:, 1])
    np.testing.assert_allclose(_wrap(_direction(pivots[:, 1] - pivots[:, 0]) - a1), 0, atol=1e-4)
    np.testing.assert_allclose(
        _wrap(_direction(pivots[:, 2] - pivots[:, 1]) - a1 - a2), 0, atol=1e-4
    )


def test_lamp49_angles_uniform_in_ranges(getkey):
    lamps = data.lamp49(getkey(), n_examples=500)
    angles = np.rad2deg(np.asarray(lamps.angles, dtype=np.float64))
    for k, (low, high) in enumerate(data.LAMP49_ANGLE_RANGES):
        a = angles[:, k]
        assert np.all((a >= low - 1e-3) & (a <= high + 1e-3))
        assert a.min() < low + 2.0 and a.max() > high - 2.0
        assert abs(a.mean() - (low + high) / 2) < 5.0
        assert abs(a.std() - (high - low) / math.sqrt(12)) < 2.0  # uniform, not Gaussian
    ranges = ((80.0, 100.0), (-10.0, 10.0), (0.0, 0.0))
    narrow = np.rad2deg(np.asarray(data.lamp49(getkey(), 500, angle_ranges=ranges).angles))
    for k, (low, high) in enumerate(ranges):
        assert np.all((narrow[:, k] >= low - 1e-3) & (narrow[:, k] <= high + 1e-3))


def test_lamp49_noise_and_valid_samples(getkey):
    key = getkey()
    clean = data.lamp49(key, 500)
    noisy = data.lamp49(key, 500, noise=1.5)
    residual = np.asarray(noisy.shapes - clean.shapes)
    assert abs(np.std(residual) - 1.5) < 0.1
    template = np.asarray(jax.jit(data.lamp49_from_angles)(jnp.array([1.0, -1.0, 0.3])))
    valid = np.asarray(data.sample_valid_lamp49(getkey(), 20))
    assert valid.shape == (20, 49, 2)
    for name, index in data.LAMP49_PARTS.items():
        d = _pairwise(valid[:, index])
        expected = np.broadcast_to(_pairwise(template[index]), d.shape)
        np.testing.assert_allclose(d, expected, atol=2e-3, err_msg=name)
    assert not np.allclose(valid[0], valid[1])


# ------------------------------------------------------------------------------- pivoting arm


def test_pivoting_arm_is_a_rotation_about_the_pivot(getkey):
    arm = data.pivoting_arm(getkey(), sigma_a=20.0, sigma_n=0.0, n_examples=20, n_landmarks=32)
    assert arm.shapes.shape == (20, 32, 2)
    np.testing.assert_array_equal(arm.pivot, [50.0, 0.0])
    assert arm.body_index.dtype == jnp.int32 and arm.arm_index.dtype == jnp.int32
    assert arm.body_index.shape == (16,) and arm.arm_index.shape == (16,)
    assert sorted(np.concatenate([arm.body_index, arm.arm_index]).tolist()) == list(range(32))
    x = np.asarray(arm.shapes, dtype=np.float64)
    body, limb = x[:, arm.body_index], x[:, arm.arm_index]
    pivot = np.asarray(arm.pivot, dtype=np.float64)
    np.testing.assert_array_equal(body, np.broadcast_to(body[0], body.shape))
    assert np.all(np.abs(body[0, :, 0]) <= 50.0 + 1e-4) and np.all(np.abs(body[0, :, 1]) <= 30.0)
    r = np.linalg.norm(limb - pivot, axis=-1)
    np.testing.assert_allclose(r, np.broadcast_to(r[0], r.shape), atol=1e-3)
    assert r.min() >= 8.0 - 1e-4 and np.linalg.norm(x - pivot, axis=-1).min() > 0.5
    angles = np.asarray(arm.angles, dtype=np.float64)
    for e in range(20):
        d = angles[e] - angles[0]
        rot = np.array([[np.cos(d), -np.sin(d)], [np.sin(d), np.cos(d)]])
        np.testing.assert_allclose(limb[e], (limb[0] - pivot) @ rot.T + pivot, atol=1e-3)
    # Angle 0 lies along +x: the arm's centroid is on the pivot's horizontal axis.
    centroid = (limb - pivot).mean(axis=1)
    direction = np.arctan2(centroid[:, 1], centroid[:, 0])
    np.testing.assert_allclose(_wrap(direction - angles), 0.0, atol=1e-4)


def _arm_trials(keys, sigma_a):
    """Many pivoting-arm trials at once, as the benchmarks run them (one compile, shared)."""
    return jax.vmap(lambda k, s: data.pivoting_arm(k, s, 3.0, 20, 32))(keys, sigma_a)


def test_pivoting_arm_statistics_and_odd_count(getkey):
    trials = _arm_trials(jax.random.split(getkey(), 150), jnp.full(150, 8.0))
    assert abs(np.rad2deg(np.std(np.asarray(trials.angles))) - 8.0) < 0.4
    odd = data.pivoting_arm(getkey(), sigma_a=0.0, sigma_n=3.0, n_examples=20, n_landmarks=33)
    assert odd.body_index.shape == (16,) and odd.arm_index.shape == (17,)
    np.testing.assert_array_equal(odd.angles, 0.0)
    still = data.pivoting_arm(getkey(), sigma_a=0.0, sigma_n=0.0, n_examples=20, n_landmarks=33)
    np.testing.assert_array_equal(still.shapes, np.broadcast_to(still.shapes[0], (20, 33, 2)))
    residual = np.asarray(odd.shapes - still.shapes)
    assert abs(np.std(residual) - 3.0) < 0.25 and abs(np.mean(residual)) < 0.3


def test_pivoting_arm_vmap_and_jit(getkey):
    keys = jax.random.split(getkey(), 150)
    sigmas = jnp.linspace(0.0, 10.0, 150)
    batched = _arm_trials(keys, sigmas)
    assert batched.shapes.shape == (150, 20, 32, 2) and batched.angles.shape == (150, 20)
    np.testing.assert_array_equal(batched.angles[0], 0.0)
    eager = data.pivoting_arm(keys[2], float(sigmas[2]), 3.0)
    np.testing.assert_allclose(batched.shapes[2], eager.shapes, atol=1e-4)
    np.testing.assert_array_equal(batched.body_index[3], eager.body_index)
    jitted = jax.jit(data.pivoting_arm, static_argnames=("n_examples", "n_landmarks"))
    out = jitted(keys[2], jnp.float32(sigmas[2]), jnp.float32(3.0), n_examples=20, n_landmarks=32)
    np.testing.assert_allclose(out.shapes, eager.shapes, atol=1e-4)
    np.testing.assert_array_equal(out.arm_index, eager.arm_index)


# --------------------------------------------------------------------------------- point sets


def test_thick_circle(getkey):
    points = data.thick_circle(getkey(), n_train=10000, n_test=2000)
    train, test = np.asarray(points.train), np.asarray(points.test)
    assert train.shape == (10000, 2) and test.shape == (2000, 2)
    assert np.all(np.asarray(data.thick_circle_distance(points.train)) <= 1e-5)
    r = np.linalg.norm(train, axis=-1)
    # Uniform by area: the inner half of the band holds less than half the points.
    inner = (1.0 - 0.85**2) / (1.15**2 - 0.85**2)
    assert abs(np.mean(r < 1.0) - inner) < 0.015
    assert np.all(np.abs(test) <= 1.5 + 1e-6) and np.abs(test).max() > 1.45
    assert 0.3 < np.mean(np.asarray(data.thick_circle_distance(test)) > 0) < 0.9
    small = data.thick_circle(getkey(), 10000, 2000, radius=10.0, thickness=2.0)
    d = np.asarray(data.thick_circle_distance(small.train, radius=10.0, thickness=2.0))
    assert np.all(d <= 1e-4) and np.all(np.abs(small.test) <= 15.0)


def test_thick_circle_distance_analytic():
    pts = jnp.array([[1.0, 0.0], [0.0, 0.0], [2.0, 0.0], [0.0, -1.15], [0.6, 0.8], [3.0, 4.0]])
    expected = [-0.15, 0.85, 0.85, 0.0, -0.15, 3.85]
    np.testing.assert_allclose(data.thick_circle_distance(pts), expected, atol=1e-5)
    batch = data.thick_circle_distance(jnp.zeros((3, 4, 2)), radius=2.0, thickness=1.0)
    np.testing.assert_allclose(batch, np.full((3, 4), 1.5), atol=1e-6)


def test_thick_u(getkey):
    points = data.thick_u(getkey(), n_train=10000, n_test=2000)
    train, test = np.asarray(points.train), np.asarray(points.test)
    assert train.shape == (10000, 2) and test.shape == (2000, 2)
    assert np.all(np.asarray(data.thick_u_distance(points.train)) <= 1e-5)
    area = np.pi * 0.3 + 2 * 0.3 * 1.5 + np.pi * 0.15**2
    assert abs(np.mean(train[:, 1] < 0) - np.pi * 0.3 / area) < 0.015
    assert abs(np.mean(train[:, 1] > 1.5) - np.pi * 0.15**2 / area) < 0.01
    up = train[:, 1] > 0
    assert abs(np.mean(train[up, 0] < 0) - 0.5) < 0.03  # both arms
    # Test points: the band's bounding box [-1.15, 1.15] x [-1.15, 1.65], enlarged 1.5 times.
    assert np.all((test[:, 0] >= -1.725 - 1e-5) & (test[:, 0] <= 1.725 + 1e-5))
    assert np.all((test[:, 1] >= -1.85 - 1e-5) & (test[:, 1] <= 2.35 + 1e-5))
    assert test[:, 1].max() > 2.25 and test[:, 1].min() < -1.75
    assert 0.5 < np.mean(np.asarray(data.thick_u_distance(test)) > 0) < 0.95


def test_thick_u_distance_analytic():
    pts = jnp.array(
        [
            [-1.0, 0.7],  # on the left arm's centre line
            [0.0, -1.0],  # bottom of the bend
            [0.0, 0.0],  # centre of the bend
            [1.0, 1.65],  # tip of the right cap
            [1.0, 2.5],  # above the right arm
            [0.0, 1.0],  # between the arms
            [1.0, -1.0],  # outside the bend, diagonally
            [-1.3, 0.5],  # just outside the left arm
        ]
    )
    expected = [-0.15, -0.15, 0.85, 0.0, 0.85, 0.85, math.sqrt(2) - 1.15, 0.15]
    np.testing.assert_allclose(data.thick_u_distance(pts), expected, atol=1e-5)
    d = data.thick_u_distance(jnp.array([[0.0, -3.0]]), radius=2.0, thickness=0.5, arm_length=1.0)
    np.testing.assert_allclose(d, [0.75], atol=1e-6)
    np.testing.assert_allclose(jax.jit(data.thick_u_distance)(pts), expected, atol=1e-5)


# ----------------------------------------------------------------------- keys and bad input

GENERATORS = {
    "lamp10": lambda key: data.lamp10(key, 30).shapes,
    "lamp49": lambda key: data.lamp49(key, 500, noise=0.5).shapes,
    "sample_valid_lamp49": lambda key: data.sample_valid_lamp49(key, 20),
    "pivoting_arm": lambda key: data.pivoting_arm(key).shapes,
    "thick_circle": lambda key: data.thick_circle(key, 10000, 2000).train,
    "thick_u": lambda key: data.thick_u(key, 10000, 2000).test,
}


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_same_key_same_result(getkey, name):
    generate = GENERATORS[name]
    key = getkey()
    np.testing.assert_array_equal(generate(key), generate(key))
    assert not np.allclose(generate(key), generate(getkey()))


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda k: data.lamp10(k, n_examples=0), "n_examples"),
        (lambda k: data.lamp10(k, noise=-1.0), "noise"),
        (lambda k: data.lamp10(0), "key"),
        (lambda k: data.lamp49(k, n_examples=0), "n_examples"),
        (lambda k: data.lamp49(k, noise=-0.5), "noise"),
        (lambda k: data.lamp49(np.zeros(2, np.float32)), "key"),
        (lambda k: data.lamp49(k, angle_ranges=((0.0, 1.0),)), "angle_ranges"),
        (lambda k: data.lamp49(k, angle_ranges=((10, 0), (0, 1), (0, 1))), "angle_ranges"),
        (lambda k: data.sample_valid_lamp49(k, 0), "n"),
        (lambda k: data.pivoting_arm(k, n_examples=0), "n_examples"),
        (lambda k: data.pivoting_arm(k, sigma_a=-1.0), "sigma_a"),
        (lambda k: data.pivoting_arm(k, sigma_n=-1.0), "sigma_n"),
        (lambda k: data.pivoting_arm(k, n_landmarks=3), "n_landmarks"),
        (lambda k: data.pivoting_arm("key"), "key"),
        (lambda k: data.thick_circle(k, n_train=0), "n_train"),
        (lambda k: data.thick_circle(k, thickness=2.5), "thickness"),
        (lambda k: data.thick_circle(k, radius=-1.0), "radius"),
        (lambda k: data.thick_u(k, n_test=0), "n_test"),
        (lambda k: data.thick_u(k, arm_length=-1.0), "arm_length"),
        (lambda k: data.thick_u(None), "key"),
    ],
)
def test_bad_arguments_raise(getkey, call, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        call(getkey())


def test_legacy_uint32_keys_work():
    legacy = jax.random.PRNGKey(7)
    np.testing.assert_array_equal(
        data.sample_valid_lamp49(legacy, 20), data.sample_valid_lamp49(legacy, 20)
    )


def test_from_angles_rejects_wrong_shape():
    with pytest.raises((ValueError, TypeError), match="angles"):
        data.lamp10_from_angles(jnp.zeros(4))
    with pytest.raises((ValueError, TypeError), match="angles"):
        data.lamp49_from_angles(jnp.zeros((3, 1)))
