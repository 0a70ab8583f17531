"""PDM against scikit-learn's PCA, round trips, constraints, the PRPDM and the baseline."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.decomposition import PCA as SkPCA

from jaxshape import geometry as g
from jaxshape import models as m


def arc_shapes(key, e=40, noise=0.01):
    """A rigid three-landmark body and an 8-landmark arm pivoting on an arc: a curved set."""
    theta = jax.random.uniform(key, (e,), minval=-1.0, maxval=1.0)
    r = jnp.linspace(1.0, 5.0, 8)
    arm = jnp.stack([r[None] * jnp.cos(theta)[:, None], r[None] * jnp.sin(theta)[:, None]], -1)
    body = jnp.broadcast_to(jnp.array([[-1.0, 0.0], [-1.0, 1.0], [-1.0, -1.0]]), (e, 3, 2))
    shapes = jnp.concatenate([arm, body], axis=1)
    return shapes + noise * jax.random.normal(jax.random.fold_in(key, 1), shapes.shape)


def test_pdm_matches_sklearn_pca(getkey):
    shapes = g.procrustes(arc_shapes(getkey(), noise=0.05)).aligned
    pdm = m.PDM.fit(shapes, n_modes=5, align=False)
    flat = np.asarray(shapes, np.float64).reshape(shapes.shape[0], -1)
    ref = SkPCA(n_components=5).fit(flat)
    np.testing.assert_allclose(pdm.variances, ref.explained_variance_, rtol=1e-3, atol=1e-7)
    np.testing.assert_allclose(np.asarray(pdm.mean).reshape(-1), ref.mean_, atol=1e-5)
    dots = np.abs(np.sum(np.asarray(pdm.modes).T * ref.components_, axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-3)  # the same modes up to sign
    np.testing.assert_allclose(pdm.eigenvalues.sum(), flat.var(0, ddof=1).sum(), rtol=1e-4)


def test_pdm_variance_fraction_picks_the_smallest_t(getkey):
    shapes = arc_shapes(getkey(), noise=0.05)
    pdm = m.PDM.fit(shapes, 0.95)
    frac = np.cumsum(np.asarray(pdm.eigenvalues)) / np.sum(np.asarray(pdm.eigenvalues))
    t = pdm.n_params
    assert frac[t - 1] >= 0.95 - 1e-6 and (t == 1 or frac[t - 2] < 0.95)
    assert m.PDM.fit(shapes, 1.0).n_params == len(pdm.eigenvalues) or frac[-2] >= 1 - 1e-6


def test_round_trip_in_span_and_instance_pose(getkey):
    pdm = m.PDM.fit(arc_shapes(getkey(), noise=0.05), n_modes=4)
    b = jax.random.normal(getkey(), (4,)) * pdm.sd
    x = pdm.from_params(b)
    np.testing.assert_allclose(pdm.to_params(x), b, atol=1e-4)
    np.testing.assert_allclose(pdm.from_params(pdm.to_params(x)), x, atol=1e-4)
    pose = g.Similarity2D.create([100.0, 50.0], 20.0, 0.3)
    np.testing.assert_allclose(pdm.instance(b, pose), pose.apply(x), atol=1e-3)
    # generic residual mapping of the protocol agrees with the PDM's eq 2.12 override
    dx = jax.random.normal(getkey(), x.shape)
    generic = m.AbstractShapeModel.residual_to_params(pdm, x, dx)
    np.testing.assert_allclose(generic, pdm.residual_to_params(x, dx), atol=1e-5)


def test_pdm_3d_round_trip(getkey):
    base = jax.random.normal(getkey(), (12, 3))
    shapes = base + 0.1 * jax.random.normal(getkey(), (20, 12, 3))
    pdm = m.PDM.fit(shapes, n_modes=6)
    assert pdm.mean.shape == (12, 3) and pdm.modes.shape == (36, 6)
    x = pdm.from_params(pdm.sd * jnp.arange(6.0) / 6)
    np.testing.assert_allclose(pdm.from_params(pdm.to_params(x)), x, atol=1e-5)


def test_constraints(getkey):
    pdm = m.PDM.fit(arc_shapes(getkey(), noise=0.05), n_modes=3)
    b = jnp.array([10.0, -10.0, 0.1]) * pdm.sd
    clipped = pdm.constrain(b)
    np.testing.assert_allclose(clipped, jnp.array([3.0, -3.0, 0.1]) * pdm.sd, rtol=1e-5)
    maha = m.PDM.fit(arc_shapes(getkey(), noise=0.05), n_modes=3, limit="mahalanobis", n_sd=2.0)
    c = maha.constrain(b)
    np.testing.assert_allclose(maha.mahalanobis(c), 2.0, rtol=1e-5)
    inside = jnp.array([0.5, 0.5, 0.5]) * maha.sd
    np.testing.assert_allclose(maha.constrain(inside), inside)
    np.testing.assert_allclose(pdm.constrain(clipped), clipped)  # idempotent


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(variance=0.0), "variance: expected a fraction in"),
        (dict(variance=1.5), "variance: expected a fraction in"),
        (dict(n_modes=100), "n_modes: expected at most .* got 100"),
        (dict(n_modes=0), "n_modes: expected an integer"),
        (dict(limit="sphere"), "limit: expected one of"),
    ],
)
def test_pdm_fit_rejects_bad_options(getkey, kwargs, match):
    shapes = arc_shapes(getkey(), e=10)
    with pytest.raises(ValueError, match=match):
        m.PDM.fit(shapes, **kwargs)


def test_pdm_fit_rejects_bad_shapes():
    good = np.random.default_rng(0).normal(size=(6, 5, 2))
    for bad, match in [
        (np.where(np.arange(60).reshape(6, 5, 2) == 7, np.nan, good), "shapes: expected finite"),
        (np.where(np.arange(60).reshape(6, 5, 2) == 7, np.inf, good), "shapes: expected finite"),
        ([good[0], good[1][:4]], "shapes: expected a numeric array"),
        (good.reshape(6, 10), r"shapes: expected an array of shape \(E, N, d\)"),
        (good[:1], "shapes: expected at least 2 examples"),
    ]:
        with pytest.raises(ValueError, match=match):
            m.PDM.fit(bad)


def quadratic_curve_shapes(key, e=60, cubic=False):
    """Shapes whose PCA coordinates lie on a polynomial curve: c2 = c1² (or c1³)."""
    s = jax.random.uniform(key, (e,), minval=-1.0, maxval=1.0)
    basis = jnp.linalg.qr(jax.random.normal(jax.random.fold_in(key, 1), (16, 2)))[0].T
    c2 = s**3 if cubic else s**2 - jnp.mean(s**2)
    coords = jnp.stack([2.0 * s, 0.8 * c2], 1) @ basis
    return coords.reshape(e, 8, 2) + jnp.linspace(-3, 3, 16).reshape(8, 2)


def test_prpdm_captures_a_curve_with_one_parameter(getkey):
    shapes = quadratic_curve_shapes(getkey())
    pdm = m.PDM.fit(shapes, 0.999, align=False)
    assert pdm.n_params == 2  # the linear model needs two modes for the curve
    prpdm = m.PolynomialPDM.fit(shapes, degree=2, variance=0.999, align=False)
    assert prpdm.n_params == 1  # the quadratic PRPDM needs one
    np.testing.assert_allclose(prpdm.level_variance[0], pdm.eigenvalues.sum(), rtol=1e-3)
    for s in (-1.5, 0.0, 0.7):
        b = jnp.array([s]) * prpdm.level_sd
        x = prpdm.from_params(b)
        np.testing.assert_allclose(prpdm.to_params(x), b, rtol=1e-3, atol=1e-4)
    # the training shapes lie on the model (nearest point gives them back)
    proj = jax.jit(jax.vmap(prpdm.project))(shapes)
    np.testing.assert_allclose(proj, shapes, atol=5e-3)  # ~0.1% of the shape size


def test_cubic_prpdm_beats_quadratic_on_a_cubic_curve(getkey):
    shapes = quadratic_curve_shapes(getkey(), cubic=True)
    quad = m.PolynomialPDM.fit(shapes, degree=2, n_levels=1, align=False)
    cubic = m.PolynomialPDM.fit(shapes, degree=3, n_levels=1, align=False)
    assert float(cubic.level_variance[0]) > float(quad.level_variance[0])
    total = float(cubic.pdm.eigenvalues.sum())
    np.testing.assert_allclose(float(cubic.level_variance[0]), total, rtol=1e-3)
    assert float(cubic.residual_eigenvalues.sum()) < 1e-3 * total


def test_prpdm_rejects_bad_options(getkey):
    shapes = arc_shapes(getkey(), e=10)
    with pytest.raises(ValueError, match="degree: expected an integer"):
        m.PolynomialPDM.fit(shapes, degree=0)
    with pytest.raises(ValueError, match="n_levels: expected at most .* got 50"):
        m.PolynomialPDM.fit(shapes, n_levels=50)
    with pytest.raises(ValueError, match="shapes: a degree-5 regression needs"):
        m.PolynomialPDM.fit(shapes[:5], degree=5)


def test_nearest_example_constrains_to_a_training_shape(getkey):
    shapes = arc_shapes(getkey(), e=15)
    model = m.NearestExample.fit(shapes)
    aligned = g.procrustes(shapes).aligned
    x = aligned[3] + 0.01 * jax.random.normal(getkey(), aligned[3].shape)
    np.testing.assert_allclose(model.project(x), aligned[3], atol=1e-5)


def test_mode_shapes_follow_the_protocol(getkey):
    pdm = m.PDM.fit(arc_shapes(getkey(), noise=0.05), n_modes=3)
    modes = pdm.mode_shapes(1, (-2.0, 0.0, 2.0))
    np.testing.assert_allclose(modes[1], pdm.mean, atol=1e-6)
    np.testing.assert_allclose(pdm.to_params(modes[2])[1], 2 * pdm.sd[1], rtol=1e-4)
    with pytest.raises(ValueError, match="mode: expected an index"):
        pdm.mode_shapes(3)


def test_check_params_names_the_argument_and_returns_strong_float32():
    from jaxshape.models._base import check_params

    pdm = m.PDM(jnp.zeros((4, 2)), jnp.eye(8, 3), jnp.ones(3), jnp.ones(8))
    np.testing.assert_array_equal(check_params(pdm, None, batch_shape=(2,)), np.zeros((2, 3)))
    b = jnp.zeros(3, jnp.float32)
    assert check_params(pdm, b) is b  # already what it returns: not copied
    weak = check_params(pdm, jnp.full(3, 0.5))
    assert weak.dtype == jnp.float32 and not weak.weak_type
    assert check_params(pdm, [1, 2, 3]).dtype == jnp.float32
    for bad, match in (
        (jnp.zeros(4), r"bs: expected shape \(3,\) \(the model has 3 parameters\)"),
        (jnp.array([0.0, np.nan, 1.0]), "bs: expected finite values, got 1"),
        (["a", "b", "c"], "bs: expected a numeric array"),
    ):
        with pytest.raises(ValueError, match=match):
            check_params(pdm, bad, "bs")
