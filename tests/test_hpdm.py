"""The hierarchical PDM's patches and constraints, and the constraint-surface baseline."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import data, models
from jaxshape import eval as ev


def as_shapes(points):
    """2D 'shape spaces' (§4.4.2): each point is a one-landmark shape."""
    return jnp.asarray(points)[:, None, :]


@pytest.fixture(scope="module")
def circle():
    return data.thick_circle(jax.random.key(0), n_train=600, n_test=400, radius=1.0,
                             thickness=0.3)


@pytest.fixture(scope="module")
def circle_hpdm(circle):
    return models.HPDM.fit(jax.random.key(1), as_shapes(circle.train), k=10, align=False,
                           variance=1.0)


def test_fit_structure(circle_hpdm, circle):
    m = circle_hpdm
    assert m.k == 10 and m.n_params == 2
    p = m.patches
    assert p.axes.shape == (10, 2, int(p.dims.max()))
    np.testing.assert_array_equal(p.mask, jnp.arange(p.mask.shape[1])[None] < p.dims[:, None])
    np.testing.assert_allclose(jnp.where(p.mask, 0.0, p.variances), 0.0)
    # axes orthonormal within each patch
    for i in range(m.k):
        a = np.asarray(p.axes[i][:, : int(p.dims[i])])
        np.testing.assert_allclose(a.T @ a, np.eye(a.shape[1]), atol=1e-5)
    # overlap 1.5: each local PCA used about 1.5 times its cluster's members
    assert int(p.size.sum()) == pytest.approx(1.5 * 600, rel=0.05)


def test_every_method_leaves_a_point_inside_its_patch_where_it_is(circle_hpdm):
    m = circle_hpdm
    p = m.patches
    for i in range(m.k):
        y = 0.5 * jnp.sqrt(p.variances[i])  # Mahalanobis radius 0.5·√t_i < M = 2
        b = p.axes[i] @ y + p.origin[i]
        if int(m.patches.nearest(b)) != i:
            continue
        for method in ("nearest", "exact", "exact_union"):
            np.testing.assert_allclose(m.constrain(b, method), b, atol=1e-5)
        # the Gaussian combination leaves it too when no other patch has influence
        g = np.asarray(p.log_influence(b))
        if np.sort(g)[-2] < g.max() + np.log(0.1):
            np.testing.assert_allclose(m.constrain(b, "gaussian"), b, atol=1e-5)


def random_patches(key, k=5, t=6, s=4):
    ka, kv, ko = jax.random.split(key, 3)
    q = jnp.linalg.qr(jax.random.normal(ka, (k, t, t)))[0][:, :, :s]
    var = jax.random.uniform(kv, (k, s), minval=0.05, maxval=4.0)
    dims = jnp.array([4, 3, 2, 4, 1])[:k]
    mask = jnp.arange(s)[None] < dims[:, None]
    return models.Patches(jax.random.normal(ko, (k, t)) * 3, jnp.where(mask[:, None], q, 0.0),
                          jnp.where(mask, var, 0.0), mask, jnp.zeros((k, t)), jnp.ones(k, int))


def test_exact_projection_is_on_the_boundary_and_nearest(getkey):
    p = random_patches(getkey())
    radius = 2.0
    for trial in range(6):
        b = jax.random.normal(jax.random.fold_in(getkey(), trial), (6,)) * 6
        proj = p.ellipsoid_limit(b, radius, n_iter=30)
        y = p.coordinates(b)
        for i in range(p.k):
            lam = np.asarray(p.variances[i])[np.asarray(p.mask[i])]
            yi = np.asarray(p.axes[i]).T @ (np.asarray(proj[i]) - np.asarray(p.origin[i]))
            yi = yi[np.asarray(p.mask[i])]
            maha = np.sqrt(np.sum(yi**2 / lam))
            inside = np.sum(np.asarray(y[i])[np.asarray(p.mask[i])] ** 2 / lam) <= radius**2
            if inside:
                continue
            np.testing.assert_allclose(maha, radius, rtol=1e-4)  # on the boundary
            # no sampled boundary point is nearer to b than the exact projection
            z = np.random.default_rng(trial).normal(size=(4000, len(lam)))
            boundary = radius * z / np.sqrt(np.sum(z**2 / lam, axis=1, keepdims=True))
            pts = boundary @ np.asarray(p.axes[i])[:, : len(lam)].T + np.asarray(p.origin[i])
            best = np.min(np.linalg.norm(pts - np.asarray(b), axis=1))
            assert np.linalg.norm(np.asarray(proj[i]) - np.asarray(b)) <= best + 1e-4


@functools.partial(jax.jit, static_argnums=2)
def constrain_all(model, b, method):
    """`model.constrain(v, method)` for every row `v` of `b`, one compiled call per method
    (a model is a pytree: constraining again reuses the compilation)."""
    return jax.vmap(lambda v: model.constrain(v, method))(b)


@jax.jit
def project_all(model, shapes):
    """`model.project` of every shape, one compiled call per model type and size."""
    return jax.vmap(model.project)(shapes)


def test_nearest_is_idempotent_and_gaussian_need_not_be(circle_hpdm, circle):
    m = circle_hpdm
    b = jax.vmap(m.to_params)(as_shapes(circle.test))
    once = constrain_all(m, b, "nearest")
    twice = constrain_all(m, once, "nearest")
    np.testing.assert_allclose(twice, once, atol=1e-5)
    for method in ("exact", "exact_union"):
        c1 = constrain_all(m, b, method)
        c2 = constrain_all(m, c1, method)
        np.testing.assert_allclose(c2, c1, atol=1e-4)
    g2 = constrain_all(m, constrain_all(m, b, "gaussian"), "gaussian")
    assert np.all(np.isfinite(np.asarray(g2)))  # (§4.3.2: it moves points again; allowed)


def test_circle_keeps_its_thickness_under_the_hpdm_not_the_constraint_surface(circle):
    hpdm = models.HPDM.fit(jax.random.key(2), as_shapes(circle.train), k=10, align=False,
                           variance=1.0)
    # a cut-off ratio at which every 10-patch hyperplane is one-dimensional (the thesis's
    # 10-patch case, Fig 4.15); the paper leaves the ratio open
    cs = models.ConstraintSurface.fit(jax.random.key(2), as_shapes(circle.train), k=10,
                                      align=False, cutoff_ratio=0.25)
    assert int(cs.patches.dims.max()) == 1
    test = as_shapes(circle.test)
    projected_h = project_all(hpdm, test)
    radius_h = np.linalg.norm(np.asarray(projected_h)[:, 0], axis=1)
    radius_c = np.linalg.norm(np.asarray(project_all(cs, test))[:, 0], axis=1)
    # the training band is r in [0.85, 1.15]: the HPDM's constrained points spread across it
    spread_h = np.percentile(radius_h, 90) - np.percentile(radius_h, 10)
    spread_c = np.percentile(radius_c, 90) - np.percentile(radius_c, 10)
    assert spread_h > 0.2  # most of the band's 0.3
    # at 10 patches the constraint surface is one-dimensional: the band collapses onto
    # chords (what spread is left is the polygon's sagitta, 1 - cos 18° ≈ 0.05 per side)
    assert spread_c < 0.5 * spread_h
    # and the HPDM's constrained points are (near) the band
    dist = np.asarray(data.thick_circle_distance(projected_h[:, 0], 1.0, 0.3))
    assert np.percentile(dist, 90) < 0.1


def test_hpdm_beats_the_linear_pdm_on_the_lamp():
    key = jax.random.key(3)
    train = data.lamp49(key, n_examples=400).shapes
    truth = data.sample_valid_lamp49(jax.random.key(4), 1000)
    hpdm = models.HPDM.fit(jax.random.key(5), train, k=20)
    pdm = hpdm.global_pdm
    s_h = ev.specificity(jax.random.key(6), hpdm, truth, n_samples=2000)
    s_p = ev.specificity(jax.random.key(6), pdm, truth, n_samples=2000)
    assert float(s_h.error) < 0.8 * float(s_p.error)
    acc = ev.accuracy(hpdm, data.sample_valid_lamp49(jax.random.key(7), 200))
    assert float(acc.percent) < 5.0


def test_membership_and_traversal(circle_hpdm):
    m = circle_hpdm
    b = m.patches.origin[3] + 0.01
    assert int(m.membership(b)) == 3
    soft = m.membership(b, soft=True)
    np.testing.assert_allclose(float(soft.sum()), 1.0, rtol=1e-5)
    assert int(jnp.argmax(soft)) == 3
    path = m.traverse(0, jnp.linspace(-1.0, 1.0, 9))
    assert path.shape == (9, 2)
    np.testing.assert_allclose(path[:, 0], jnp.linspace(-1.0, 1.0, 9), atol=1e-6)


def test_hpdm_rejects_bad_input(circle):
    shapes = as_shapes(circle.train)
    with pytest.raises(ValueError, match="k: expected at most one patch .* got k = 700"):
        models.HPDM.fit(jax.random.key(0), shapes, k=700, align=False)
    with pytest.raises(ValueError, match="method: expected one of"):
        models.HPDM.fit(jax.random.key(0), shapes, method="fast", align=False)
    with pytest.raises(ValueError, match="overlap"):
        models.HPDM.fit(jax.random.key(0), shapes, overlap=-1.0, align=False)
    with pytest.raises(ValueError, match="key: expected a jax.random key"):
        models.HPDM.fit(0, shapes, align=False)


def test_select_patches_and_maximally_non_valid(circle, circle_hpdm):
    lamp = data.lamp49(jax.random.key(8), n_examples=200).shapes
    choice = ev.select_patches(jax.random.key(8), lamp, (1, 200 // 10))
    assert choice.k in (1, 20) and choice.scores.shape == (2,)
    assert choice.k == choice.ks[int(np.argmin(choice.scores))]
    assert np.all(np.isfinite(choice.scores))
    shapes = as_shapes(circle.train[:300])
    bic = ev.select_patches(jax.random.key(8), shapes, (1, 6), criterion="bic", variance=1.0,
                             align=False)
    assert bic.k == 6  # one Gaussian is a poor model of a ring
    with pytest.raises(ValueError, match="criterion"):
        ev.select_patches(jax.random.key(8), shapes, (2,), criterion="aic")
    spec = ev.specificity(jax.random.key(10), circle_hpdm, as_shapes(circle.train),
                          n_samples=500, align=False)
    worst, dist = ev.maximally_non_valid(circle_hpdm.global_pdm, spec, 3)
    assert worst.shape == (3, 1, 2)
    np.testing.assert_allclose(dist[0], spec.distances.max())
    assert np.all(np.diff(np.asarray(dist)) <= 0)
