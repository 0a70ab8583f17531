"""The constraints on and near their boundaries (hypothesis): every constraint documented as
idempotent leaves a constrained point exactly where it is, in float32 and float64.

A constraint that projects a point onto a boundary and then tests "inside?" on the next call
is idempotent only if the test accepts what the projection produced, whatever the rounding
of the machine and of the compiled program. These tests put points exactly on a patch's
hypercuboid or hyperellipsoid boundary, a few ulps to a few per cent either side of it, and
a little off its subspace, and check `constrain(constrain(b)) == constrain(b)` bit for bit:
the second call must take the "already valid" branch, which returns its input unchanged. A
float64 NumPy reference checks the other side: a point clearly inside is kept and a point
clearly outside is not (the tolerance is rounding, not a widened region).

Array sizes are fixed per model so each jitted constraint compiles once per dtype.
"""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from jaxshape import data, models

EXAMPLES = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
RADIUS = 2.0
HPDM_METHODS = ("nearest", "exact", "exact_union")

# two HPDMs whose patches are bounded differently: a 2D shape space (a thick ring) where
# patches are lines and discs, and the lamp's 10D global space with 2-3D patches, where a
# point can also lie off a patch's subspace
_RING = data.thick_circle(jax.random.key(0), n_train=600, n_test=10, radius=1.0,
                          thickness=0.3)
_LAMP10 = data.lamp10(jax.random.key(3), n_examples=30).shapes
RING = models.HPDM.fit(jax.random.key(1), jnp.asarray(_RING.train)[:, None, :], k=10,
                       align=False, variance=1.0)
LAMP = models.HPDM.fit(jax.random.key(4), _LAMP10, k=4, variance=0.999)
HPDMS = {"ring": RING, "lamp": LAMP}
# the PDM's two limits, and the hybrid PDM's (its constraint is its q-space PDM's)
PDMS = {limit: models.PDM.fit(_LAMP10, 0.999, limit=limit) for limit in ("box", "mahalanobis")}
PDMS["hybrid"] = models.HybridPDM.fit(_LAMP10, models.HybridMapping.create(10, data.LAMP10_MAPPING),
                                      0.999, limit="mahalanobis")

# how far from the boundary, as a factor on the radius: on it, a few ulps either side, and
# clearly in or out
FACTORS = (1.0, 1.0 - 3e-7, 1.0 + 3e-7, 1.0 - 1e-5, 1.0 + 1e-5, 1.0 + 1e-3, 0.9, 1.2, 2.0)
# how far off the patch's subspace, as a fraction of the patch's size
OFF_PLANE = (0.0, 1e-7, 1e-5, 1e-2)


# direction components, kept off the subnormal range (XLA flushes subnormals to zero)
directions = arrays(np.float64, (10,), elements=st.one_of(
    st.just(0.0), st.floats(1e-6, 1.0), st.floats(-1.0, -1e-6)))


def as_dtype(tree, dtype):
    return jax.tree.map(lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating)
                        else a, tree)


@jax.jit
def _hpdm_twice(model, b):
    out = []
    for method in HPDM_METHODS:
        once = model.constrain(b, method)
        out.append((once, model.constrain(once, method)))
    return out


@jax.jit
def _pdm_twice(model, b):
    once = model.constrain(b)
    return once, model.constrain(once)


def boundary_point(patches, i, direction, factor, shape, off, off_direction):
    """A point of patch `i`'s subspace at `factor` times its box or ellipsoid boundary
    along `direction`, moved `off` (relative to the patch's size) off the subspace."""
    dims = int(patches.dims[i])
    lam = np.asarray(patches.variances[i], np.float64)[:dims]
    axes = np.asarray(patches.axes[i], np.float64)[:, :dims]
    z = np.asarray(direction, np.float64)[:dims]
    if np.max(np.abs(z)) < 1e-3:  # no direction to speak of
        z = np.ones(dims)
    if shape == "box":
        y = z / np.max(np.abs(z) / np.sqrt(lam))
    else:
        y = z / np.sqrt(np.sum(z * z / lam))
    point = axes @ (RADIUS * factor * y) + np.asarray(patches.origin[i], np.float64)
    w = np.asarray(off_direction, np.float64)
    w = w - axes @ (axes.T @ w)
    norm = np.linalg.norm(w)
    if norm > 1e-3:
        point = point + off * RADIUS * np.sqrt(lam.sum()) * w / norm
    return point


@EXAMPLES
@given(st.sampled_from(sorted(HPDMS)), st.sampled_from((np.float32, np.float64)),
       st.integers(0, 9), directions,
       st.sampled_from(FACTORS), st.sampled_from(("box", "ellipsoid")),
       st.sampled_from(OFF_PLANE), directions)
def test_hpdm_constraints_are_idempotent_on_and_near_patch_boundaries(
        name, dtype, i, direction, factor, shape, off, off_direction):
    model = HPDMS[name]
    i = i % model.k
    t = model.n_params
    point = boundary_point(model.patches, i, direction[:t], factor, shape, off,
                           off_direction[:t])
    with jax.enable_x64(dtype == np.float64):
        m = as_dtype(model, dtype)
        for method, (once, twice) in zip(HPDM_METHODS, _hpdm_twice(m, jnp.asarray(point, dtype))):
            assert once.dtype == dtype
            np.testing.assert_array_equal(twice, once, err_msg=f"{name} {method} {dtype}")
            # a point on the boundary (to rounding), in the subspace, stays where it is; the
            # hyperellipsoid lies inside the hypercuboid, so "nearest" keeps both kinds. A
            # factor of 1 + 3e-7 is a few ulps out in float32 but far outside float64's
            # rounding, where the constraint rightly moves it onto the boundary.
            reach = 3e-7 if dtype == np.float32 else 0.0
            on_boundary = factor <= 1.0 + reach and off <= 1e-7
            if on_boundary and (method == "nearest" or shape == "ellipsoid"):
                np.testing.assert_array_equal(once, point.astype(dtype),
                                              err_msg=f"{name} {method} {dtype}")


def _reference_margin(patches, b, shape):
    """Float64 NumPy: for each patch, how far `b` is outside its region, as the larger of
    (box or ellipsoid ratio - 1) and the off-subspace distance over the patch's size."""
    out = []
    for i in range(patches.k):
        dims = int(patches.dims[i])
        axes = np.asarray(patches.axes[i], np.float64)[:, :dims]
        lam = np.asarray(patches.variances[i], np.float64)[:dims]
        u = b - np.asarray(patches.origin[i], np.float64)
        y = axes.T @ u
        off = np.linalg.norm(u - axes @ y) / (RADIUS * np.sqrt(lam.sum()))
        ratio = (np.max(np.abs(y) / np.sqrt(lam)) if shape == "box"
                 else np.sqrt(np.sum(y * y / lam))) / RADIUS
        out.append(max(ratio - 1.0, off))
    return np.asarray(out)


@EXAMPLES
@given(st.sampled_from(sorted(HPDMS)), st.integers(0, 9),
       directions,
       st.sampled_from((0.5, 0.99, 1.01, 1.5)), st.sampled_from(("box", "ellipsoid")),
       st.sampled_from((0.0, 0.02)), directions)
def test_inside_agrees_with_a_float64_reference_away_from_the_boundary(
        name, i, direction, factor, shape, off, off_direction):
    """The inside test's tolerance is rounding: a point 1% or more outside a patch (or 2%
    of its size off its subspace) is outside, one 1% or more inside it is inside."""
    model = HPDMS[name]
    i = i % model.k
    t = model.n_params
    point = boundary_point(model.patches, i, direction[:t], factor, shape, off,
                           off_direction[:t])
    margin = _reference_margin(model.patches, point, shape)
    got = np.asarray(model.patches.inside(jnp.asarray(point, jnp.float32), RADIUS, shape))
    clear = np.abs(margin) > 5e-3
    np.testing.assert_array_equal(got[clear], margin[clear] < 0)


@EXAMPLES
@given(st.sampled_from(sorted(PDMS)), st.sampled_from((np.float32, np.float64)),
       directions, st.sampled_from(FACTORS))
def test_pdm_limits_are_idempotent_on_and_near_their_boundary(name, dtype, direction,
                                                              factor):
    model = PDMS[name]
    pdm = model.linear if name == "hybrid" else model
    limit = pdm.limit
    sd = np.sqrt(np.asarray(pdm.variances, np.float64))  # as the float64 model computes it
    z = direction[: pdm.n_params]
    if np.max(np.abs(z)) < 1e-3:
        z = np.ones(pdm.n_params)
    y = z / (np.max(np.abs(z) / sd) if limit == "box" else np.sqrt(np.sum(z * z / sd**2)))
    b = pdm.n_sd * factor * y
    with jax.enable_x64(dtype == np.float64):
        once, twice = _pdm_twice(as_dtype(model, dtype), jnp.asarray(b, dtype))
        np.testing.assert_array_equal(twice, once)
        # inside: untouched (on the box's face a rounded coordinate may be clipped by an ulp)
        if factor < 1.0 or (limit == "mahalanobis" and factor == 1.0):
            np.testing.assert_array_equal(once, b.astype(dtype))


def test_every_projected_point_is_inside_the_patch_it_was_put_in():
    """On the ring, every point the nearest-patch constraint moved is inside (by
    `Patches.inside`) the patch it was moved into, so a second call keeps it. These are the
    points that broke idempotence before: the off-subspace distance written as
    `|b|² - 2 b·b̄ + |b̄|² - |y|²` carries rounding of order `eps (|b| + |b̄|)²`, above a
    tolerance scaled by the patch's own size, and it rejected some of them even for 2D
    patches of a 2D space, where every point is in the subspace."""
    p = RING.patches
    pts = np.random.default_rng(0).uniform(-1.6, 1.6, (4000, 2)).astype(np.float32)
    once = jax.vmap(lambda b: RING.constrain(b, "nearest"))(jnp.asarray(pts))
    moved = np.asarray(jnp.any(once != pts, axis=1))
    # the patch each was moved into: the nearest origin, taken in float64 where the nearest
    # two are not within rounding of a tie
    d2 = np.sum((pts[:, None, :].astype(np.float64) - np.asarray(p.origin, np.float64)) ** 2, -1)
    two = np.sort(d2, axis=1)[:, :2]
    clear = moved & (two[:, 1] - two[:, 0] > 1e-4 * two[:, 1])
    assert clear.sum() > 1000
    into = np.argmin(d2[clear], axis=1)
    inside = np.asarray(jax.vmap(lambda b: p.inside(b, RADIUS, "box"))(once[clear]))
    assert inside[np.arange(len(into)), into].all()
