"""Similarity estimation and generalised Procrustes against scikit-image and SciPy, their
invariances, and the contour helpers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.spatial
import skimage.transform

from jaxshape import geometry as g
from jaxshape.geometry import internal as gi


def random_similarity_2d(rng):
    angle = rng.uniform(-np.pi, np.pi)
    return g.Similarity2D.create(rng.normal(0, 50, 2), rng.uniform(0.5, 2.0), angle)


def test_similarity_inverse_and_compose(getkey):
    rng = np.random.default_rng(0)
    x = jax.random.normal(getkey(), (7, 2))
    a, b = random_similarity_2d(rng), random_similarity_2d(rng)
    np.testing.assert_allclose(a.inverse().apply(a.apply(x)), x, atol=1e-4)
    np.testing.assert_allclose(a.compose(b).apply(x), a.apply(b.apply(x)), rtol=1e-5, atol=1e-3)
    r = g.rotation_matrix_3d([1.0, -2.0, 0.5], 0.9)
    c = g.Similarity3D.create([1.0, 2.0, 3.0], 1.7, r)
    d = g.Similarity3D.create([-1.0, 0.0, 2.0], 0.6, g.rotation_matrix_3d([0.0, 1.0, 1.0], -0.4))
    x3 = jax.random.normal(getkey(), (9, 3))
    np.testing.assert_allclose(c.inverse().apply(c.apply(x3)), x3, atol=1e-5)
    np.testing.assert_allclose(c.compose(d).apply(x3), c.apply(d.apply(x3)), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(np.asarray(r)), 1.0, atol=1e-6)


def test_estimate_matches_skimage_2d():
    rng = np.random.default_rng(1)
    for _ in range(5):
        src = rng.normal(0, 30, (12, 2))
        dst = rng.normal(0, 30, (12, 2))  # no exact fit: compares the least-squares optimum
        ref = skimage.transform.SimilarityTransform.from_estimate(src, dst)
        est = g.estimate_similarity(jnp.asarray(src, jnp.float32), jnp.asarray(dst, jnp.float32))
        np.testing.assert_allclose(est.scale, ref.scale, rtol=1e-4)
        np.testing.assert_allclose(np.asarray(est.matrix), ref.params[:2, :2], rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(est.translation, ref.translation, rtol=1e-4, atol=1e-3)


def test_estimate_matches_skimage_3d():
    rng = np.random.default_rng(2)
    src = rng.normal(0, 10, (15, 3))
    dst = rng.normal(0, 10, (15, 3))
    ref = skimage.transform.SimilarityTransform.from_estimate(src, dst)
    est = g.estimate_similarity(jnp.asarray(src, jnp.float32), jnp.asarray(dst, jnp.float32))
    np.testing.assert_allclose(np.asarray(est.matrix), ref.params[:3, :3], rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(est.translation, ref.params[:3, 3], rtol=1e-4, atol=1e-4)


def test_weighted_estimate_recovers_exact_transform_and_ignores_zero_weights(getkey):
    x = jax.random.normal(getkey(), (10, 2)) * 20
    true = g.Similarity2D.create([5.0, -3.0], 1.3, 2.5)
    y = true.apply(x)
    y = y.at[0].add(100.0)  # an outlier that a zero weight must silence
    w = jnp.ones(10).at[0].set(0.0)
    est = g.estimate_similarity(x, y, w)
    np.testing.assert_allclose(est.scale, 1.3, rtol=1e-5)
    np.testing.assert_allclose(jnp.cos(est.angle - 2.5), 1.0, atol=1e-6)
    np.testing.assert_allclose(est.translation, [5.0, -3.0], atol=1e-3)
    # weighted 3D, reflection excluded even when the data are a mirror image
    x3 = jax.random.normal(getkey(), (10, 3))
    r = g.rotation_matrix_3d([0.3, 0.2, 1.0], 1.1)
    y3 = g.Similarity3D.create([1.0, 2.0, 3.0], 2.0, r).apply(x3)
    est3 = g.estimate_similarity(x3, y3, jnp.linspace(0.5, 2.0, 10))
    np.testing.assert_allclose(est3.rotation, r, atol=1e-5)
    np.testing.assert_allclose(est3.scale, 2.0, rtol=1e-5)
    mirrored = g.estimate_similarity(x3, x3 * jnp.array([1.0, 1.0, -1.0]))
    np.testing.assert_allclose(np.linalg.det(np.asarray(mirrored.rotation)), 1.0, atol=1e-5)


def test_pairwise_alignment_matches_scipy_procrustes():
    rng = np.random.default_rng(3)
    for _ in range(5):
        a = rng.normal(0, 10, (20, 2))
        b = a @ np.array([[0.8, -0.6], [0.6, 0.8]]).T * 2 + rng.normal(0, 1.0, (20, 2)) + 7
        _, _, disparity = scipy.spatial.procrustes(a, b)
        # scipy: both standardised (centred, unit Frobenius norm), then b mapped onto a.
        sa = (a - a.mean(0)) / np.linalg.norm(a - a.mean(0))
        sb = (b - b.mean(0)) / np.linalg.norm(b - b.mean(0))
        est = g.estimate_similarity(jnp.asarray(sb, jnp.float32), jnp.asarray(sa, jnp.float32))
        ours = np.sum((np.asarray(est.apply(jnp.asarray(sb, jnp.float32))) - sa) ** 2)
        np.testing.assert_allclose(ours, disparity, rtol=1e-3, atol=1e-6)


def reference_gpa(shapes, n_iter=50):
    """An independent generalised Procrustes in NumPy on top of scikit-image's estimator."""
    def normalise(x):
        x = x - x.mean(0)
        return x / np.sqrt(np.mean(np.sum(x * x, 1)))

    x0 = normalise(shapes[0])
    mean = x0
    for _ in range(n_iter):
        aligned = np.stack([skimage.transform.SimilarityTransform.from_estimate(s, mean)(s)
                            for s in shapes])
        new = aligned.mean(0)
        rot = skimage.transform.SimilarityTransform.from_estimate(new, x0)
        r = rot.params[:2, :2] / rot.scale
        mean = normalise(new @ r.T)
    aligned = np.stack([skimage.transform.SimilarityTransform.from_estimate(s, mean)(s)
                        for s in shapes])
    return aligned, mean


def noisy_shape_set(rng, e=12, n=9):
    base = rng.normal(0, 20, (n, 2))
    out = []
    for _ in range(e):
        t = random_similarity_2d(rng)
        out.append(np.asarray(t.apply(jnp.asarray(base + rng.normal(0, 2.0, (n, 2)), jnp.float32))))
    return np.stack(out)


def test_gpa_matches_reference_implementation():
    rng = np.random.default_rng(4)
    shapes = noisy_shape_set(rng)
    ref_aligned, ref_mean = reference_gpa(shapes.astype(np.float64))
    res = g.procrustes(shapes, scale="unit", tangent=False, tol=1e-7)
    np.testing.assert_allclose(res.mean, ref_mean, atol=2e-4)
    np.testing.assert_allclose(res.aligned, ref_aligned, atol=2e-4)
    # the poses really map inputs onto the aligned shapes
    mapped = jax.vmap(lambda p, x: p.apply(x))(res.poses, jnp.asarray(shapes))
    np.testing.assert_allclose(mapped, res.aligned, atol=1e-4)


def test_gpa_mean_is_consistent_and_scale_in_pixels():
    rng = np.random.default_rng(5)
    shapes = noisy_shape_set(rng)
    res = g.procrustes(shapes)
    sizes = np.asarray(jax.vmap(g.centroid_size)(jnp.asarray(shapes)))
    np.testing.assert_allclose(g.centroid_size(res.mean), sizes.mean(), rtol=1e-5)
    # at convergence the mean of the aligned shapes points the same way as the mean
    avg = np.asarray(res.aligned).mean(0)
    cos = np.sum(avg * np.asarray(res.mean)) / np.linalg.norm(avg) / np.linalg.norm(res.mean)
    assert cos > 1 - 1e-6


def test_gpa_tangent_space_mean_equals_the_aligned_average_and_realigns_exactly():
    rng = np.random.default_rng(8)
    shapes = noisy_shape_set(rng)
    res = g.procrustes(shapes)
    m = np.asarray(res.mean)
    np.testing.assert_allclose(np.asarray(res.aligned).mean(0), m, atol=1e-4)
    dots = np.sum(np.asarray(res.aligned) * m, axis=(1, 2))
    np.testing.assert_allclose(dots, np.sum(m * m), rtol=1e-5)  # all on the tangent plane
    again, _ = g.align_shapes(jnp.asarray(shapes), res.mean, tangent=True)
    np.testing.assert_allclose(again, res.aligned, atol=1e-3)
    plain = g.procrustes(shapes, tangent=False)
    assert np.abs(np.asarray(plain.aligned).mean(0) - np.asarray(plain.mean)).max() > 1e-3


def align_sets(a, b):
    """Residual RMS after one similarity maps the stacked set b onto a."""
    fa, fb = jnp.asarray(a).reshape(-1, a.shape[-1]), jnp.asarray(b).reshape(-1, b.shape[-1])
    est = g.estimate_similarity(fb, fa)
    return float(jnp.sqrt(jnp.mean(jnp.sum((est.apply(fb) - fa) ** 2, -1)))), est


def test_gpa_invariant_to_a_random_similarity_of_every_input():
    rng = np.random.default_rng(6)
    shapes = noisy_shape_set(rng)
    moved = np.stack([np.asarray(random_similarity_2d(rng).apply(jnp.asarray(s))) for s in shapes])
    a = g.procrustes(shapes, scale="unit").aligned
    b = g.procrustes(moved, scale="unit").aligned
    rms, est = align_sets(a, b)
    assert rms < 1e-4  # identical up to one rotation of the whole frame...
    np.testing.assert_allclose(est.scale, 1.0, rtol=1e-4)  # ...and no change of size
    # one common similarity of all inputs changes nothing but the frame's orientation
    common = random_similarity_2d(rng)
    c = g.procrustes(np.asarray(common.apply(jnp.asarray(shapes))), scale="unit").aligned
    # the reference example turned with the rest, so the frame turns by the common rotation
    turn = g.Similarity2D.create(angle=float(common.angle))
    np.testing.assert_allclose(c, turn.apply(a), atol=1e-4)


def test_gpa_3d(getkey):
    base = jax.random.normal(getkey(), (10, 3)) * 10
    shapes = []
    for i in range(8):
        r = g.rotation_matrix_3d(jax.random.normal(jax.random.fold_in(getkey(), i), (3,)), 0.3 * i)
        noisy = base + 0.1 * jax.random.normal(jax.random.fold_in(getkey(), 100 + i), (10, 3))
        shapes.append(g.Similarity3D.create([i, -i, 2.0 * i], 1.0 + 0.1 * i, r).apply(noisy))
    res = g.procrustes(jnp.stack(shapes), scale="unit")
    spread = jnp.sqrt(jnp.mean(jnp.sum((res.aligned - res.mean) ** 2, -1)))
    assert float(spread) < 0.05  # noise 0.1 on shapes of size ~10 normalised to size 1


def test_landmark_weights_match_direct_formula_and_favour_stable_landmarks():
    rng = np.random.default_rng(7)
    shapes = rng.normal(0, 20, (1, 6, 2)) + rng.normal(0, 1.0, (30, 6, 2))
    shapes[:, 5] += rng.normal(0, 15.0, (30, 2))  # one landmark far noisier than the rest
    w = np.asarray(g.landmark_weights(shapes))
    d = np.linalg.norm(shapes[:, :, None] - shapes[:, None], axis=-1)
    direct = 1.0 / d.var(axis=0).sum(axis=1)
    np.testing.assert_allclose(w, direct / direct.mean(), rtol=1e-3)
    assert w[5] == w.min()
    np.testing.assert_allclose(g.landmark_weights(np.stack([shapes[0]] * 3)), np.ones(6))


def test_contour_normals_of_a_circle_point_outward():
    t = jnp.linspace(0, 2 * jnp.pi, 40, endpoint=False)
    circle = jnp.stack([jnp.cos(t), jnp.sin(t)], 1) * 5
    assert float(g.signed_area(circle)) > 0
    n = g.contour_normals(circle)
    np.testing.assert_allclose(n, circle / 5, atol=1e-2)
    open_n = g.contour_normals(circle[:10], closed=False)
    np.testing.assert_allclose(jnp.linalg.norm(open_n, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(open_n[0], n[0], atol=0.1)
    assert not np.any(np.isnan(g.contour_normals(jnp.zeros((5, 2)))))


def test_resample_polyline_is_equally_spaced_and_on_the_line():
    square = jnp.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    closed = g.resample_polyline(square, 8, closed=True)
    expected = np.array([[0, 0], [2, 0], [4, 0], [4, 2], [4, 4], [2, 4], [0, 4], [0, 2]])
    np.testing.assert_allclose(closed, expected, atol=1e-5)
    line = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [3.0, 0.0]])  # a repeated vertex
    opened = g.resample_polyline(line, 4, closed=False)
    np.testing.assert_allclose(opened[:, 0], [0, 1, 2, 3], atol=1e-5)
    helix = jnp.stack([jnp.cos(jnp.linspace(0, 6, 200)), jnp.sin(jnp.linspace(0, 6, 200)),
                       jnp.linspace(0, 3, 200)], 1)
    r = g.resample_polyline(helix, 30, closed=False)
    steps = np.linalg.norm(np.diff(np.asarray(r), axis=0), axis=1)
    np.testing.assert_allclose(steps, steps.mean(), rtol=1e-3)
    assert jax.jit(g.resample_polyline, static_argnums=(1, 2))(square, 8, True).shape == (8, 2)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.full((3, 4, 2), np.nan), "shapes: expected finite"),
        (np.array([[[0.0, 1.0], [2.0, np.inf]]] * 3), "shapes: expected finite"),
        (np.zeros((4, 2)), r"shapes: expected an array of shape \(E, N, d\)"),
        (np.zeros((3, 4, 5)), "shapes: expected the last axis"),
        (np.zeros((1, 4, 2)), "shapes: expected at least 2"),
        ([np.zeros((4, 2)), np.zeros((5, 2))], "shapes: expected a numeric array"),
    ],
)
def test_procrustes_rejects_bad_shapes(bad, match):
    with pytest.raises(ValueError, match=match):
        g.procrustes(bad)


def test_procrustes_rejects_bad_weights_and_options():
    shapes = np.random.default_rng(0).normal(size=(3, 4, 2))
    with pytest.raises(ValueError, match="weights: expected shape"):
        g.procrustes(shapes, np.ones(5))
    with pytest.raises(ValueError, match="weights: expected non-negative"):
        g.procrustes(shapes, -np.ones(4))
    with pytest.raises(ValueError, match="scale:"):
        g.procrustes(shapes, scale="pixels")
    with pytest.raises(ValueError, match="reference:"):
        g.procrustes(shapes, reference=3)


def test_check_similarity2d_names_the_bad_leaf_and_converts_to_float32():
    pose = g.Similarity2D.create((3.0, 4.0), 2.0, 0.5)
    tree = jax.tree.structure(pose)

    def raw(t, s, a):  # any leaves, as a user's pytree manipulation can leave them
        return jax.tree.unflatten(tree, [t, s, a])

    assert gi.check_similarity2d(pose) is pose  # float32 leaves pass through, not copied
    checked = gi.check_similarity2d(raw(np.array([3.0, 4.0]), np.float64(2.0), 1))
    assert all(leaf.dtype == jnp.float32 for leaf in jax.tree.leaves(checked))
    np.testing.assert_array_equal(checked.translation, [3.0, 4.0])
    assert float(checked.angle) == 1.0
    weak = gi.check_similarity2d(raw(jnp.full(2, 3.0), jnp.asarray(2.0), 0.5))
    assert jnp.asarray(2.0).weak_type  # what a Python scalar makes; one more compilation
    assert not any(leaf.weak_type for leaf in jax.tree.leaves(weak))
    batch = jax.tree.map(lambda v: jnp.stack([v, v]), pose)
    assert gi.check_similarity2d(batch, "poses", batch=True).scale.shape == (2,)
    cases = [
        ((3.0, 4.0), "pose: expected a jaxshape.geometry.Similarity2D"),
        (g.Similarity2D.create((3.0, 4.0), -1.0, 0.0), "pose.scale: expected > 0"),
        (g.Similarity2D.create((3.0, np.nan), 1.0, 0.0), "pose.translation: expected finite"),
        (g.Similarity2D.create((3.0, 4.0), 1.0, np.inf), "pose.angle: expected finite"),
        (raw(jnp.zeros(3), 1.0, 0.0), r"pose.translation: expected shape \(2,\)"),
        (raw(jnp.zeros(2), jnp.ones(2), 0.0), r"pose.scale: expected shape \(\)"),
        (raw(jnp.zeros(2), 1.0, "a"), "pose.angle: expected a numeric array"),
    ]
    for bad, match in cases:
        with pytest.raises(ValueError, match=match):
            gi.check_similarity2d(bad)
    with pytest.raises(ValueError, match="poses: expected poses with one leading axis"):
        gi.check_similarity2d(pose, "poses", batch=True)
    with pytest.raises(ValueError, match=r"poses.angle: expected shape \(2,\)"):
        gi.check_similarity2d(raw(batch.translation, batch.scale, jnp.zeros(3)), "poses",
                             batch=True)
