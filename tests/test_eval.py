"""Accuracy, specificity, nearest neighbours and variance curves against direct computation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.spatial
import skimage.transform

from jaxshape import eval as ev
from jaxshape import geometry as g
from jaxshape import models as m


def curved_set(key, e=60):
    theta = jax.random.uniform(key, (e,), minval=-1.2, maxval=1.2)
    r = jnp.linspace(1.0, 5.0, 6)
    arm = jnp.stack([r[None] * jnp.cos(theta)[:, None], r[None] * jnp.sin(theta)[:, None]], -1)
    body = jnp.broadcast_to(jnp.array([[-1.0, 0.0], [-1.0, 2.0], [-1.0, -2.0]]), (e, 3, 2))
    return jnp.concatenate([arm, body], axis=1) * 10


@pytest.mark.parametrize("l, chunk", [(1, 4), (37, 8), (64, 64), (50, 1000)])
def test_nearest_neighbours_match_a_kd_tree(getkey, l, chunk):
    refs = jax.random.normal(getkey(), (200, 5))
    queries = jax.random.normal(getkey(), (l, 5))
    dist, idx = ev.nearest_neighbours(queries, refs, chunk_size=chunk)
    ref_d, ref_i = scipy.spatial.cKDTree(np.asarray(refs)).query(np.asarray(queries))
    np.testing.assert_allclose(dist, ref_d, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(idx, ref_i)


def test_accuracy_matches_equations_4_8_and_4_9(getkey):
    shapes = curved_set(getkey())
    pdm = m.PDM.fit(shapes, n_modes=1)
    test = curved_set(getkey(), e=25)
    acc = ev.accuracy(pdm, test)
    # direct: each test shape aligned onto the mean, into its tangent space, then projected
    a = []
    for x in np.asarray(test, np.float64):
        est = skimage.transform.SimilarityTransform.from_estimate(x, np.asarray(pdm.mean))
        y = est(x)
        a.append(y * np.sum(np.asarray(pdm.mean) ** 2) / np.sum(y * np.asarray(pdm.mean)))
    a = np.stack(a)
    proj = np.stack([np.asarray(pdm.project(jnp.asarray(x, jnp.float32))) for x in a])
    d = np.mean(np.linalg.norm(proj - a, axis=-1))
    size = np.mean(a[..., 1].max(-1) - a[..., 1].min(-1))
    np.testing.assert_allclose(acc.displacement, d, rtol=1e-4)
    np.testing.assert_allclose(acc.percent, 100 * d / size, rtol=1e-4)
    assert float(acc.percent) > 0.5  # one linear mode cannot follow the arc
    full = m.PDM.fit(shapes, 1.0, n_sd=100.0)
    assert float(ev.accuracy(full, shapes).percent) < 1e-3  # spans every training shape
    fitted = ev.accuracy(m.PDM.fit(shapes, n_modes=1), test, align="fit")
    assert float(fitted.percent) <= float(acc.percent) + 1e-3  # a fitted pose can only help
    with pytest.raises(ValueError, match="align: expected one of"):
        ev.accuracy(pdm, test, align="procrustes")


def test_nearest_example_is_exact_on_its_training_set_and_worse_on_unseen(getkey):
    shapes = curved_set(getkey())
    model = m.NearestExample.fit(shapes)
    assert float(ev.accuracy(model, shapes).percent) < 1e-3
    assert float(ev.accuracy(model, curved_set(getkey(), e=30)).percent) > 0.01


def test_specificity(getkey):
    shapes = curved_set(getkey())
    pdm = m.PDM.fit(shapes, n_modes=3)
    truth = curved_set(getkey(), e=300)
    spec = ev.specificity(getkey(), pdm, truth, n_samples=2000)
    # direct: the same random points, constrained, against the projected truth
    c = jax.vmap(pdm.to_params)(g.align_shapes(truth, pdm.mean, tangent=True)[0])
    diff = np.asarray(spec.constrained)[:, None] - np.asarray(c)[None]
    d = np.min(np.linalg.norm(diff, axis=-1), 1)
    np.testing.assert_allclose(spec.distances, d, rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(spec.error, np.percentile(d, 90), rtol=1e-3)
    assert np.all(np.abs(np.asarray(spec.constrained)) <= 3 * np.asarray(pdm.sd) + 1e-4)
    # a model that only produces valid shapes has (near) zero specificity error
    nearest = m.NearestExample.fit(g.align_shapes(truth, pdm.mean, tangent=True)[0], align=False)
    exact = ev.specificity(getkey(), nearest, truth, space=pdm, n_samples=500)
    assert float(exact.error) < 0.05 * float(spec.error)
    same = ev.specificity(jax.random.key(3), pdm, truth, n_samples=100)
    again = ev.specificity(jax.random.key(3), pdm, truth, n_samples=100)
    np.testing.assert_array_equal(same.distances, again.distances)  # same key, same result


def test_specificity_rejects_bad_input(getkey):
    shapes = curved_set(getkey())
    pdm = m.PDM.fit(shapes, n_modes=2)
    with pytest.raises(ValueError, match="truth: expected 9 landmarks"):
        ev.specificity(getkey(), pdm, shapes[:, :5])
    with pytest.raises(ValueError, match="key: expected a jax.random key"):
        ev.specificity(42, pdm, shapes)
    with pytest.raises(ValueError, match="percentile"):
        ev.specificity(getkey(), pdm, shapes, percentile=120)
    with pytest.raises(ValueError, match="test_shapes: expected finite"):
        ev.accuracy(pdm, shapes.at[0, 0, 0].set(jnp.nan))


def test_variance_captured_curves(getkey):
    shapes = curved_set(getkey())
    pdm = m.PDM.fit(shapes)
    curve = ev.variance_captured(pdm)
    assert curve[0] == 0.0 and np.isclose(curve[-1], 1.0) and np.all(np.diff(curve) >= 0)
    eig = np.asarray(pdm.eigenvalues, np.float64)
    np.testing.assert_allclose(curve[2], eig[:2].sum() / eig.sum(), rtol=1e-6)
    sd_curve = ev.variance_captured(pdm, measure="sd")
    np.testing.assert_allclose(sd_curve[1], np.sqrt(eig[0]) / np.sqrt(eig).sum(), rtol=1e-6)
    prpdm = m.PolynomialPDM.fit(shapes, degree=2)
    pcurve = ev.variance_captured(prpdm, pdm)
    assert abs(pcurve[0]) < 1e-6 and np.isclose(pcurve[-1], 1.0, atol=1e-5)
    assert pcurve[1] >= curve[1]  # the curve is captured better by a polynomial first level
    # a model whose spectrum is half the reference's starts half way up
    half = m.PDM(pdm.mean, pdm.modes, pdm.variances / 2, pdm.eigenvalues / 2)
    np.testing.assert_allclose(ev.variance_captured(half, pdm)[0], 0.5, rtol=1e-6)
    with pytest.raises(ValueError, match="measure"):
        ev.variance_captured(pdm, measure="mad")
