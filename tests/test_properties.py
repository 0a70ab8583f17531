"""Property-based tests (hypothesis) of geometry and models: similarity invariance, round trips
(poses, polar maps, to_params / from_params, hybrid maps, file formats) and constraint
idempotence, each over many generated inputs rather than one hand-picked case.

Array sizes are fixed per test so that every jitted function compiles once; hypothesis varies
the values. Example counts are modest (the suite runs on 2 cores) and there is no deadline,
since the first example of each test pays for compilation.
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from jaxshape import data, geometry, io, models

PROPERTY = settings(max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])

coords = st.floats(-200.0, 200.0, allow_nan=False, allow_infinity=False, width=32)
angles = st.floats(-3.0, 3.0, allow_nan=False, width=32)
scales = st.floats(0.25, 5.0, width=32)


def similarities():
    return st.builds(
        lambda tx, ty, s, a: geometry.Similarity2D.create((tx, ty), s, a),
        coords, coords, scales, angles)


def spread_shape(x, min_size=1.0):
    """Whether a point set is far from degenerate (not all near one point)."""
    x = np.asarray(x, np.float64)
    return float(np.sqrt(((x - x.mean(0)) ** 2).sum(1).mean())) > min_size


LAMP = np.asarray(data.lamp10(jax.random.key(3), n_examples=30).shapes)
PDM_BOX = models.PDM.fit(LAMP, 0.99)
PDM_MAHA = models.PDM.fit(LAMP, 0.99, limit="mahalanobis")
HPDM = models.HPDM.fit(jax.random.key(4), LAMP, k=4)
MAPPING = models.HybridMapping.create(10, data.LAMP10_MAPPING)
HYBRID = models.HybridPDM.fit(LAMP, MAPPING, 0.99)
T = PDM_BOX.n_params

params = arrays(np.float32, (T,), elements=st.floats(-50, 50, width=32))
to_params = jax.jit(lambda m, x: m.to_params(x))
from_params = jax.jit(lambda m, b: m.from_params(b))
constrain = jax.jit(lambda m, b: m.constrain(b))


# --- geometry ------------------------------------------------------------------------------


@PROPERTY
@given(arrays(np.float32, (12, 2), elements=coords), similarities())
def test_estimate_similarity_recovers_any_similarity(x, pose):
    """For any non-degenerate point set, the closed-form estimate of `pose` from `x` and
    `pose(x)` maps `x` onto `pose(x)`."""
    if not spread_shape(x):
        return
    x = jnp.asarray(x)
    y = pose.apply(x)
    est = geometry.estimate_similarity(x, y)
    scale = float(jnp.max(jnp.abs(y))) + 1.0
    np.testing.assert_allclose(est.apply(x), y, atol=2e-4 * scale)


@PROPERTY
@given(similarities(), arrays(np.float32, (7, 2), elements=coords))
def test_pose_inverse_round_trip(pose, x):
    back = pose.inverse().apply(pose.apply(jnp.asarray(x)))
    np.testing.assert_allclose(back, x, atol=1e-3 * (1 + np.abs(x).max()))


@PROPERTY
@given(arrays(np.float32, (9, 2), elements=coords), arrays(np.float32, (9, 2), elements=coords))
def test_polar_round_trip(rel, axis):
    # Points at (or within 0.01 of) the centre have no angle; move them off it (keeping the
    # array size, so nothing recompiles).
    rel = np.where(np.linalg.norm(rel, axis=1, keepdims=True) > 1e-2, rel, 1.0)
    axis = np.where(np.linalg.norm(axis, axis=1, keepdims=True) > 1e-2, axis, 1.0)
    rel, axis = jnp.asarray(rel, jnp.float32), jnp.asarray(axis, jnp.float32)
    rt = geometry.to_polar(rel, axis)
    assert np.all(np.asarray(rt[:, 1]) >= -np.pi) and np.all(np.asarray(rt[:, 1]) <= np.pi)
    np.testing.assert_allclose(geometry.from_polar(rt, axis), rel, atol=1e-3)


@settings(max_examples=15, deadline=None)
@given(st.lists(similarities(), min_size=30, max_size=30))
def test_pdm_is_invariant_to_a_similarity_of_every_training_shape(poses):
    """Generalised Procrustes removes pose: moving, scaling and turning each training shape by
    its own similarity leaves the fitted PDM's eigenvalues and mean shape unchanged (the mean
    up to one similarity)."""
    moved = np.stack([np.asarray(p.apply(jnp.asarray(x))) for p, x in zip(poses, LAMP)])
    a, b = models.PDM.fit(LAMP, 0.99), models.PDM.fit(moved, 0.99)
    # GPA fixes the mean's size to the mean centroid size of the inputs; compare eigenvalues
    # relative to that size.
    size_a = float(np.mean([geometry.centroid_size(jnp.asarray(x)) for x in LAMP]))
    size_b = float(np.mean([geometry.centroid_size(jnp.asarray(x)) for x in moved]))
    ev_a = np.asarray(a.eigenvalues[:4]) / size_a**2
    ev_b = np.asarray(b.eigenvalues[:4]) / size_b**2
    np.testing.assert_allclose(ev_b, ev_a, rtol=2e-2, atol=1e-7)
    mean_b_on_a = geometry.estimate_similarity(b.mean, a.mean).apply(b.mean)
    np.testing.assert_allclose(mean_b_on_a, a.mean, atol=1e-3 * float(np.abs(a.mean).max()))


# --- models --------------------------------------------------------------------------------


@PROPERTY
@given(params)
@pytest.mark.parametrize("model, sds", [(PDM_BOX, 5.0), (HPDM, 5.0), (HYBRID, 1.0)],
                         ids=["pdm", "hpdm", "hybrid"])
def test_to_params_inverts_from_params(model, sds, b):
    """Modes are orthonormal, so `to_params(from_params(b)) = b` for any `b` (here up to 5
    s.d.); through the hybrid map as well while every angle stays inside (-π, π) and every
    radius positive (up to 1 s.d.: beyond, an angle wraps and the map is not one-to-one)."""
    b = jnp.asarray(b)[: model.n_params] * jnp.asarray(model.param_sd) * (sds / 50.0)
    x = from_params(model, b)
    np.testing.assert_allclose(to_params(model, x), b, atol=2e-3 * (1 + float(jnp.abs(b).max())))


@PROPERTY
@given(st.integers(0, 29), arrays(np.float32, (10, 2), elements=st.floats(-1, 1, width=32)))
def test_hybrid_map_round_trip(i, jitter):
    """`inverse(forward(x)) = x` for shapes near the training set (polar landmarks off their
    centres)."""
    x = jnp.asarray(LAMP[i] + jitter)
    np.testing.assert_allclose(MAPPING.inverse(MAPPING.forward(x)), x, atol=1e-3)


@PROPERTY
@given(params)
@pytest.mark.parametrize("model", [PDM_BOX, PDM_MAHA, HPDM, HYBRID],
                         ids=["box", "mahalanobis", "hpdm", "hybrid"])
def test_constraint_is_idempotent(model, b):
    b = jnp.asarray(b)[: model.n_params] * jnp.asarray(model.param_sd)
    once = constrain(model, b)
    np.testing.assert_allclose(constrain(model, once), once,
                               atol=1e-4 * (1 + float(jnp.abs(once).max())))
    assert np.all(np.isfinite(np.asarray(once)))


# --- file formats --------------------------------------------------------------------------


finite64 = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@PROPERTY
@given(arrays(np.float64, st.tuples(st.integers(0, 30), st.just(2)), elements=finite64))
def test_pts_round_trip_is_exact(tmp_path, points):
    path = tmp_path / "shape.pts"
    io.write_pts(path, points)
    np.testing.assert_array_equal(io.read_pts(path), points)


@settings(max_examples=10, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(arrays(np.float32, (10, 2), elements=st.floats(-100, 100, width=32)),
       st.sampled_from(["box", "mahalanobis"]), st.floats(1.0, 4.0))
def test_model_file_round_trip_is_exact(tmp_path, shift, limit, n_sd):
    model = models.PDM.fit(LAMP + shift, 0.95, limit=limit, n_sd=n_sd)
    path = os.path.join(tmp_path, "m.npz")
    io.save(path, model)
    back = io.load(path, models.PDM)
    assert (back.limit, back.n_sd) == (model.limit, model.n_sd)
    for a, b in zip(jax.tree.leaves(model), jax.tree.leaves(back)):
        np.testing.assert_array_equal(a, b)
