"""The Cartesian-polar mapping and the hybrid PDM: exact round trips, arcs not lines, the
angle discontinuity, eq 3.10, 3D."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape import data, geometry, models

LAMP_MAPPING = models.HybridMapping.create(10, data.LAMP10_MAPPING)


@pytest.fixture(scope="module")
def lamp():
    return data.lamp10(jax.random.key(7), n_examples=30, noise=0.5)


def test_levels_follow_the_dependencies():
    assert LAMP_MAPPING.levels == ((0, 1, 2), (3, 4), (5, 6), (7, 8, 9))
    assert LAMP_MAPPING.spec() == data.LAMP10_MAPPING


@pytest.mark.parametrize(
    "polar, match",
    [
        ({0: (1, 2), 1: (0, 2)}, "form a cycle"),
        ({3: (3, 0)}, "refers to itself"),
        ({3: (0, 0)}, "must differ"),
        ({3: (0, 12)}, "out of range"),
        ({12: (0, 1)}, "out of range"),
        ({3: (0,)}, r"expected \(centre, axis\)"),
    ],
)
def test_bad_mappings_are_rejected(polar, match):
    with pytest.raises(ValueError, match=match):
        models.HybridMapping.create(10, polar)


def test_mapping_round_trips_exactly_in_both_directions(lamp):
    m = LAMP_MAPPING.calibrate(lamp.shapes)
    x = lamp.shapes[3]
    np.testing.assert_allclose(m.inverse(m.forward(x)), x, atol=1e-3)
    q = m.forward(x) + 0.5  # any q: move radii and arcs a little
    np.testing.assert_allclose(m.forward(m.inverse(q)), q, atol=1e-3)
    # a polar landmark's q is (r, R_p θ): r is the distance to its centre
    np.testing.assert_allclose(m.forward(x)[4, 0], jnp.linalg.norm(x[4] - x[2]), rtol=1e-5)


def test_mapping_3d_round_trips(getkey):
    x = jax.random.normal(getkey(), (7, 3)) * 10
    m = models.HybridMapping.create(
        7, {3: ("cylindrical", 0, 1, 2), 4: ("spherical", 3, 0, 1), 5: ("cylindrical", 4, 3, 0),
            6: ("spherical", 5, 4, 3)}, dim=3)
    shapes = x[None] + jax.random.normal(getkey(), (12, 7, 3))
    m = m.calibrate(shapes)
    for s in shapes[:3]:
        np.testing.assert_allclose(m.inverse(m.forward(s)), s, atol=1e-4)
        q = m.forward(s) * 1.01
        np.testing.assert_allclose(m.forward(m.inverse(q)), q, atol=1e-3)
    # cylindrical: ρ is the distance from the axis through C normal to the C-A-B plane
    s = shapes[0]
    e3 = jnp.cross(s[1] - s[0], s[2] - s[0])
    e3 = e3 / jnp.linalg.norm(e3)
    rel = s[3] - s[0]
    rho = jnp.linalg.norm(rel - jnp.dot(rel, e3) * e3)
    np.testing.assert_allclose(m.raw_coordinates(s)[3, 0], rho, rtol=1e-5)


def arm_length_spread(model, mode):
    shapes = np.asarray(model.mode_shapes(mode, tuple(np.linspace(-2, 2, 9))))
    lower = np.linalg.norm(shapes[:, 4] - shapes[:, 2], axis=-1)
    upper = np.linalg.norm(shapes[:, 6] - shapes[:, 4], axis=-1)
    return max(np.ptp(lower) / lower.mean(), np.ptp(upper) / upper.mean())


def test_hybrid_modes_keep_the_arm_lengths_and_linear_ones_do_not():
    clean = data.lamp10(jax.random.key(3), n_examples=30, noise=0.0)
    hybrid = models.HybridPDM.fit(clean.shapes, LAMP_MAPPING, n_modes=4)
    linear = models.PDM.fit(clean.shapes, n_modes=4)
    for mode in range(4):
        assert arm_length_spread(hybrid, mode) < 1e-3  # exactly rigid arms, noise-free data
    assert max(arm_length_spread(linear, mode) for mode in range(4)) > 0.1


def test_angles_across_the_discontinuity():
    """A landmark swinging through θ = 180° (±π): the range [0, 2π) is kept, so its angle has
    a small spread and the mean shape is not folded back through 0°."""
    key = jax.random.key(11)
    theta = jnp.pi + jax.random.uniform(key, (40,), minval=-0.3, maxval=0.3)
    base = jnp.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0]])
    tip = 50 * jnp.stack([jnp.cos(theta), jnp.sin(theta)], 1)
    shapes = jnp.concatenate([jnp.broadcast_to(base, (40, 3, 2)), tip[:, None]], axis=1)
    m = models.HybridMapping.create(4, {3: (0, 1)})
    cal = m.calibrate(shapes)
    assert float(cal.angle_centre[3]) == pytest.approx(np.pi)
    hyb = models.HybridPDM.fit(shapes, m, 1.0, align=False)
    np.testing.assert_allclose(hyb.mean[3], [-50.0, 0.0], atol=1.0)
    arc_sd = float(jnp.std(theta)) * 50
    np.testing.assert_allclose(float(jnp.sqrt(hyb.eigenvalues.sum())), arc_sd, rtol=0.05)
    # without the branch rule the angles would straddle ±π: a huge spread
    raw = jax.vmap(m.raw_coordinates)(shapes)[:, 3, 1]
    assert float(jnp.std(raw)) > 1.0


def test_residual_map_eq_3_10(lamp):
    m = LAMP_MAPPING.calibrate(lamp.shapes)
    x = lamp.shapes[0]
    rel = x[5] - x[4]
    tangent = jnp.array([-rel[1], rel[0]]) / jnp.linalg.norm(rel)
    # move landmark 5 (polar about 4, and no other landmark's reference) along its arc
    dx = jnp.zeros_like(x).at[5].set(2.0 * tangent)
    for method in ("exact", "thesis"):
        dq = m.residual(x, dx, method=method)
        np.testing.assert_allclose(dq[5, 0], 0.0, atol=1e-4)  # no change of radius
        expected = 2.0 / float(jnp.linalg.norm(rel)) * float(m.radius_scale[5])
        np.testing.assert_allclose(dq[5, 1], expected, rtol=1e-3)  # arc length at R_p
        np.testing.assert_allclose(jnp.delete(dq, 5, axis=0), 0.0, atol=1e-6)
    # moving a centre moves its dependants' q under the exact map only
    dx6 = jnp.zeros_like(x).at[6].set(jnp.array([1.0, 0.0]))
    assert float(jnp.abs(m.residual(x, dx6)[7:]).max()) > 0.1
    np.testing.assert_allclose(m.residual(x, dx6, method="thesis")[7:], 0.0, atol=1e-6)
    # the exact map is the derivative of the forward map (finite differences)
    dx = jax.random.normal(jax.random.key(2), x.shape)
    eps = 1e-2
    fd = (m.forward(x + eps * dx) - m.forward(x - eps * dx)) / (2 * eps)
    np.testing.assert_allclose(m.residual(x, dx), fd, rtol=2e-2, atol=2e-2)
    with pytest.raises(ValueError, match="method"):
        m.residual(x, dx, method="approx")


def test_hybrid_pdm_protocol_and_round_trip(lamp):
    hyb = models.HybridPDM.fit(lamp.shapes, LAMP_MAPPING, n_modes=5)
    b = jnp.array([1.0, -0.5, 0.3, 0.0, 0.2]) * hyb.param_sd
    x = hyb.from_params(b)
    np.testing.assert_allclose(hyb.to_params(x), b, atol=1e-3)
    np.testing.assert_allclose(jax.jit(jax.vmap(hyb.from_params))(b[None])[0], x, atol=1e-4)
    dx = jax.random.normal(jax.random.key(0), x.shape)
    db = hyb.residual_to_params(x, dx)
    eps = 1e-2
    fd = (hyb.to_params(x + eps * dx) - hyb.to_params(x - eps * dx)) / (2 * eps)
    np.testing.assert_allclose(db, fd, rtol=2e-2, atol=2e-2)


def test_hybrid_pdm_3d_round_trips_shapes(getkey):
    base = jax.random.normal(getkey(), (4, 3)) * 20
    angles = jax.random.uniform(getkey(), (15,), minval=-0.5, maxval=0.5)
    hinge = geometry.rotation_matrix_3d

    def shape(a):
        arm = jnp.array([[30.0, 0.0, 0.0], [40.0, 5.0, 0.0], [50.0, 0.0, 3.0]])
        return jnp.concatenate([base, (hinge([0.0, 0.0, 1.0], a) @ arm.T).T + base[0]])

    shapes = jax.vmap(shape)(angles)
    m = models.HybridMapping.create(7, {p: ("cylindrical", 0, 1, 2) for p in (4, 5, 6)}, dim=3)
    hyb = models.HybridPDM.fit(shapes, m, 1.0)
    for x in hyb.mode_shapes(0, (-1.0, 0.5)):
        np.testing.assert_allclose(hyb.from_params(hyb.to_params(x)), x, atol=1e-3)


def test_hybrid_fit_rejects_bad_input(lamp):
    with pytest.raises(ValueError, match="mapping: expected .* got one built for 10 landmarks"):
        models.HybridPDM.fit(lamp.shapes[:, :8], LAMP_MAPPING)
    with pytest.raises(ValueError, match="mapping: expected a HybridMapping"):
        models.HybridPDM.fit(lamp.shapes, data.LAMP10_MAPPING)
    with pytest.raises(ValueError, match="weights: expected 'cartesian'"):
        models.HybridPDM.fit(lamp.shapes, LAMP_MAPPING, weights="base")


def test_hybrid_is_evaluated_in_its_own_frame():
    """The hybrid aligns on its Cartesian landmarks; accuracy and specificity must put test
    shapes into that frame (with uniform-weight alignment the base would land elsewhere)."""
    from jaxshape import eval as ev

    clean = data.lamp10(jax.random.key(5), n_examples=40, noise=0.0)
    hyb = models.HybridPDM.fit(clean.shapes, LAMP_MAPPING, 1.0, n_sd=10.0)
    np.testing.assert_allclose(hyb.alignment_weights, [1.0] * 3 + [0.0] * 7)
    fresh = data.lamp10(jax.random.key(6), n_examples=20, noise=0.0).shapes
    assert float(ev.accuracy(hyb, fresh).percent) < 0.5  # its span holds every lamp
    pdm = models.PDM.fit(clean.shapes, 1.0)
    assert not ev.same_frame(hyb, pdm) and ev.same_frame(pdm, pdm)
    spec = ev.specificity(jax.random.key(0), hyb, fresh, space=pdm, n_samples=200)
    assert np.all(np.isfinite(np.asarray(spec.distances)))
