"""Simplex-mesh geometry, physics and the guided three-stage fitting to volumes (Heap 1998,
§6.2.3-6.2.7; Delingette 1994)."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxshape.mesh._fitting as fitting_module
from jaxshape.mesh import (
    FitOptions,
    Guides,
    SimplexTopology,
    fit_simplex_mesh,
    guiding_forces,
    image_forces,
    internal_force,
    mean_edge_length,
    mesh_volume,
    metric_parameters,
    simplex_angles,
    simplex_sphere,
    simplex_step,
    vertex_normals,
)

# Neighbours in the four-point configurations below (only vertex 0's angle is looked at).
NB = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])


def _circumcircle(p1, p2, p3):
    """Centre and radius of the circle through three 3D points (float64, by a linear solve)."""
    n = np.cross(p2 - p1, p3 - p1)
    a = np.array([p2 - p1, p3 - p1, n])
    b = np.array([(p2 @ p2 - p1 @ p1) / 2, (p3 @ p3 - p1 @ p1) / 2, n @ p1])
    c = np.linalg.solve(a, b)
    return c, np.linalg.norm(c - p1)


def _configurations(rng, n):
    """`n` random vertices with three neighbours round a circle, as (n, 4, 3) float64."""
    out = []
    for _ in range(n):
        ang = np.sort(rng.uniform(0, 2 * np.pi, 3))
        while np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 0.8:
            ang = np.sort(rng.uniform(0, 2 * np.pi, 3))
        nbrs = np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], axis=1) * rng.uniform(1, 2)
        p = np.array([*rng.uniform(-0.4, 0.4, 2), rng.uniform(-1.5, 1.5)])
        out.append(np.vstack([p, nbrs]))
    return np.array(out)


def _angle(cfg):
    return float(simplex_angles(cfg.astype(np.float32), NB)[0])


def _cube():
    """The unit cube as a simplex mesh (every vertex has three neighbours), outward CCW."""
    pts = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], np.float64)
    nb = []
    for p in pts:
        js = [j for j, q in enumerate(pts) if np.sum(np.abs(p - q)) == 1]
        if np.cross(pts[js[1]] - pts[js[0]], pts[js[2]] - pts[js[0]]) @ (p - 0.5) < 0:
            js = [js[0], js[2], js[1]]
        nb.append(js)
    quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]
    tris = [[q[0], q[k], q[k + 1]] for q in quads for k in (1, 2)]
    top = SimplexTopology(
        jnp.asarray(nb, jnp.int32),
        jnp.asarray(quads, jnp.int32),
        jnp.full((6,), 4, jnp.int32),
        jnp.asarray(tris, jnp.int32),
    )
    return top, pts


def test_simplex_angle_on_a_sphere_is_arcsin_r_over_radius():
    radius = 7.0
    top, pts = simplex_sphere(3, radius, (1.0, -2.0, 3.0))
    phi = np.asarray(simplex_angles(pts, top))
    p = np.asarray(pts, np.float64)
    nb = np.asarray(top.neighbours)
    r = np.array([_circumcircle(*p[nb[i]])[1] for i in range(len(p))])
    np.testing.assert_allclose(phi, np.arcsin(r / radius), atol=2e-4)
    assert np.all(phi > 0)  # convex, outward normals: positive
    # Turned inside out (neighbour order reversed: inward normals), the sign flips.
    np.testing.assert_allclose(np.asarray(simplex_angles(pts, nb[:, ::-1].copy())), -phi, atol=1e-5)


def test_simplex_angle_of_a_cube_corner():
    top, pts = _cube()
    phi = np.asarray(simplex_angles(pts * 3.0 + 1.0, top))
    # Neighbours: equilateral, circumradius sqrt(2/3); circumsphere: the cube's, radius sqrt(3)/2.
    np.testing.assert_allclose(phi, np.arcsin(np.sqrt(2 / 3) / (np.sqrt(3) / 2)), atol=1e-5)
    assert float(mesh_volume(pts * 2.0, top)) == pytest.approx(8.0, rel=1e-6)
    assert float(mean_edge_length(pts * 2.0, top)) == pytest.approx(2.0, rel=1e-6)


def test_simplex_angle_flat_reflected_and_invariances():
    rng = np.random.default_rng(0)
    for cfg in _configurations(rng, 8):
        phi = _angle(cfg)
        flat = cfg.copy()
        flat[0, 2] = 0.0
        assert abs(_angle(flat)) < 1e-6
        mirror = cfg.copy()
        mirror[0, 2] *= -1
        assert _angle(mirror) == pytest.approx(-phi, abs=1e-5)
        # Scale, rotation, translation.
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        assert _angle(2.5 * cfg @ q.T + [3.0, -1.0, 2.0]) == pytest.approx(phi, abs=1e-5)
        # Moving the neighbours round their circle (in the plane z = 0).
        rot = rng.uniform(-0.3, 0.3)
        c, s = np.cos(rot), np.sin(rot)
        moved = cfg.copy()
        moved[1:2] = moved[1:2] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
        assert _angle(moved) == pytest.approx(phi, abs=1e-5)
        # Moving P on the circumsphere, staying on its side of the plane.
        centre_c, r = _circumcircle(*cfg[1:])
        h = cfg[0, 2]
        z0 = (np.sum((cfg[0, :2] - centre_c[:2]) ** 2) + h * h - r * r) / (2 * h)
        o = centre_c + [0, 0, z0]
        big_r = np.linalg.norm(cfg[0] - o)
        u = cfg[0] - o + rng.normal(0, 0.05 * big_r, 3)
        u[2] = abs(u[2]) * np.sign(cfg[0, 2] - o[2])
        other = cfg.copy()
        other[0] = o + big_r * u / np.linalg.norm(u)
        if np.sign(other[0, 2]) == np.sign(h) and abs(other[0, 2]) > 1e-3:
            assert _angle(other) == pytest.approx(phi, abs=1e-4)


def test_internal_force_reaches_the_target_angle_and_metric_parameters():
    rng = np.random.default_rng(1)
    cfgs = _configurations(rng, 12)
    pts = cfgs.reshape(-1, 3).astype(np.float32)
    nb = np.array([[4 * k + 1, 4 * k + 2, 4 * k + 3] if i == 0 else [4 * k + (i % 3) + 1] * 3
                   for k in range(12) for i in range(4)])
    centre = np.arange(0, 48, 4)
    target = np.zeros(48, np.float32)
    target[centre] = rng.uniform(-3.0, 3.0, 12)
    eps = rng.dirichlet([8, 8, 8], size=48).astype(np.float32)
    mask = np.zeros((48, 1), np.float32)
    mask[centre] = 1.0  # the other vertices' (degenerate) neighbourhoods stay put
    moved = pts + mask * np.asarray(internal_force(pts, nb, target, eps, alpha=1.0))
    np.testing.assert_allclose(np.asarray(simplex_angles(moved, nb))[centre], target[centre],
                               atol=2e-3)
    np.testing.assert_allclose(np.asarray(metric_parameters(moved, nb))[centre], eps[centre],
                               atol=1e-4)
    # Half the gain, half the way.
    half = np.asarray(internal_force(pts, nb, target, eps, alpha=0.5))
    np.testing.assert_allclose(pts[centre] + 2 * half[centre], moved[centre], atol=1e-4)


def test_internal_force_fixed_point_and_flattening(getkey):
    import jax

    top, pts = simplex_sphere(3, 5.0)
    noisy = pts + 0.2 * jax.random.normal(getkey(), pts.shape)
    force = internal_force(noisy, top, simplex_angles(noisy, top), metric_parameters(noisy, top))
    assert float(jnp.max(jnp.abs(force))) < 2e-4
    # A noisy honeycomb (a flat simplex mesh): Φ = 0 flattens it, the rim held fixed.
    n = 10
    idx = {}
    pos = []
    for i in range(n):
        for j in range(n):
            a = np.array([np.sqrt(3) * i + np.sqrt(3) / 2 * j, 1.5 * j, 0.0])
            idx["A", i, j] = len(pos)
            pos.append(a)
            idx["B", i, j] = len(pos)
            pos.append(a + [0, 1, 0])
    nb = np.zeros((len(pos), 3), np.int64)
    interior = np.zeros(len(pos), bool)
    for i in range(n):
        for j in range(n):
            w = [(i, j), (i + 1, j - 1), (i, j - 1)]
            nb[idx["A", i, j]] = [idx["B", a % n, b % n] for a, b in w]
            interior[idx["A", i, j]] = all(0 <= a < n and 0 <= b < n for a, b in w)
            w = [(i, j), (i - 1, j + 1), (i, j + 1)]
            nb[idx["B", i, j]] = [idx["A", a % n, b % n] for a, b in w]
            interior[idx["B", i, j]] = all(0 <= a < n and 0 <= b < n for a, b in w)
    p = np.array(pos, np.float32)
    lengths = np.linalg.norm(p[:, None] - p[nb], axis=-1)
    assert np.allclose(lengths[interior], 1.0)  # the honeycomb is built right
    p[:, 2] = 0.3 * np.random.default_rng(2).normal(size=len(pos))
    rough0 = np.std(p[interior, 2])
    mask = interior[:, None].astype(np.float32)
    for _ in range(20):
        p = p + mask * np.asarray(internal_force(p, nb, 0.0, 1.0 / 3.0, alpha=0.5))
    assert np.std(p[interior, 2]) < 0.5 * rough0


def test_simplex_step_matches_hand_computation():
    out = simplex_step([[1.0, 2.0, 3.0]], [[0.0, 2.0, 5.0]], [[0.5, 0.0, -1.0]], damping=0.25)
    np.testing.assert_allclose(np.asarray(out), [[2.25, 2.0, 0.5]])
    assert np.allclose(simplex_step([[1.0, 2, 3]], [[0.0, 2, 5]], [[0.0, 0, 0]], 1.0), [1, 2, 3])


def test_mesh_volume_of_a_sphere_mesh():
    top, pts = simplex_sphere(5, 4.0, (2.0, 1.0, -3.0))
    vol = float(mesh_volume(pts, top))
    assert vol == pytest.approx(4 / 3 * np.pi * 64, rel=0.03)
    assert float(mesh_volume(2 * pts, top)) == pytest.approx(8 * vol, rel=1e-4)


def _sphere_volume(size, centre, radius, *, binary=False):
    z, y, x = np.meshgrid(*(np.arange(size),) * 3, indexing="ij")
    d = np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2)
    if binary:
        return (d < radius).astype(np.float32)
    return np.clip(radius - d + 0.5, 0.0, 1.0).astype(np.float32)


CENTRE = np.array([20.0, 19.5, 20.5])
RADIUS = 13.0
ITERATIONS = (0, 45, 45)


def _sdf(p):
    return jnp.linalg.norm(p - jnp.asarray(CENTRE, jnp.float32), axis=-1) - RADIUS


@pytest.mark.parametrize("kind", ["smooth", "noisy", "binary"])
def test_fitting_a_sphere_volume_converges_to_its_radius(kind, getkey):
    import jax

    vol = _sphere_volume(40, CENTRE, RADIUS, binary=kind == "binary")
    if kind == "noisy":
        vol = vol + 0.05 * np.asarray(jax.random.normal(getkey(), vol.shape))
    top, init = simplex_sphere(4, 9.0, CENTRE + [1.5, -1.0, 1.2])
    # Without guides stages 2 and 3 apply the same forces; equal lengths share one compile.
    res = fit_simplex_mesh(vol, top, init, iterations=ITERATIONS, truth_sdf=_sdf)
    err = np.abs(np.linalg.norm(np.asarray(res.points) - CENTRE, axis=1) - RADIUS)
    assert err.mean() < 1.0 and err.max() < 2.0
    assert res.displacement.shape == (90,) and res.residual.shape == (90,)
    assert float(res.residual[-1]) == pytest.approx(err.mean(), abs=1e-4)
    assert float(res.residual[-1]) < 0.2 * float(res.residual[0])
    assert float(res.displacement[-1]) < 0.05 * float(res.displacement[0])


def test_image_forces_point_to_the_surface():
    vol = _sphere_volume(40, CENTRE, RADIUS)
    top, pts = simplex_sphere(3, 10.0, CENTRE)
    force = np.asarray(image_forces(vol, pts, top, beta=0.5, n_samples=11))
    normals = np.asarray(vertex_normals(pts, top.neighbours))
    t = np.sum(force * normals, axis=1) / 0.5
    np.testing.assert_allclose(force, 0.5 * t[:, None] * normals, atol=1e-5)  # along n_i
    # The edge found, P + t n, lies on the sphere (a voxel's fraction; the normals are close
    # to radial, so t is close to the 3 voxels between the radii).
    edge = np.asarray(pts) + t[:, None] * normals
    np.testing.assert_allclose(np.linalg.norm(edge - CENTRE, axis=1), RADIUS, atol=0.3)
    assert np.all(np.abs(t - 3.0) < 0.35)
    # Beyond the search distance there is no edge, hence no force.
    far = np.asarray(image_forces(vol, pts * 0.3 + 0.7 * CENTRE, top, n_samples=5))
    assert np.all(far == 0.0)


def test_guides_pull_their_vertices_geometrically():
    vol = np.zeros((8, 8, 8), np.float32)
    top, init = simplex_sphere(2, 3.0, (4.0, 4.0, 4.0))
    index = np.array([0, 5, 17])
    target = np.asarray(init)[index] + np.array([[1.0, 0, 0], [0, -2.0, 0], [0.5, 0.5, 0.5]])
    np.testing.assert_allclose(
        np.asarray(guiding_forces(init, Guides(index, target)))[index],
        0.7 * (target - np.asarray(init)[index]), atol=1e-6,
    )

    def guide_distance(p):
        return jnp.linalg.norm(p[index] - target, axis=-1)

    opts = FitOptions(alpha=0.0, damping=1.0)
    res = fit_simplex_mesh(vol, top, init, guides=(index, target), iterations=(6, 0, 0),
                           options=opts, truth_sdf=guide_distance)
    d0 = np.mean(np.linalg.norm(np.asarray(init)[index] - target, axis=-1))
    np.testing.assert_allclose(np.asarray(res.residual), d0 * 0.3 ** np.arange(1, 7), rtol=1e-4)
    others = np.setdiff1d(np.arange(len(init)), index)
    np.testing.assert_allclose(np.asarray(res.points)[others], np.asarray(init)[others])


def test_guided_stage_keeps_the_shape_when_asked():
    vol = np.zeros((8, 8, 8), np.float32)
    top, init = simplex_sphere(3, 5.0, (0.0, 0.0, 0.0))
    index = np.arange(0, 180, 15)
    shift = np.array([3.0, 0.0, 0.0])
    target = np.asarray(init)[index] + shift
    kept = fit_simplex_mesh(vol, top, init, guides=Guides(index, target), iterations=(200, 0, 0),
                            keep_shape=True)
    smooth = fit_simplex_mesh(vol, top, init, guides=Guides(index, target), iterations=(200, 0, 0))
    p = np.asarray(kept.points)
    assert np.max(np.linalg.norm(p[index] - target, axis=-1)) < 0.3
    np.testing.assert_allclose(p.mean(axis=0), shift, atol=0.1)
    v0 = float(mesh_volume(init, top))
    assert float(mesh_volume(p, top)) == pytest.approx(v0, rel=0.05)
    assert float(mesh_volume(smooth.points, top)) < 0.9 * v0  # Φ = 0 shrinks it


def test_second_fit_of_the_same_size_does_not_retrace():
    vol = _sphere_volume(40, CENTRE, RADIUS)
    top, init = simplex_sphere(4, 10.0, CENTRE)
    guides = Guides(np.array([1, 2]), np.asarray(init)[[1, 2]] * 1.2)
    first = fit_simplex_mesh(vol, top, init, guides=guides, iterations=ITERATIONS,
                             truth_sdf=_sdf)
    before = fitting_module.TRACE_COUNT["stage"]
    vol2 = _sphere_volume(40, CENTRE + 1.0, RADIUS - 1.0)
    second = fit_simplex_mesh(
        vol2, top, init + 0.3, guides=Guides(np.array([3, 4]), guides.target),
        iterations=ITERATIONS, options=FitOptions(alpha=0.2, beta=0.6), truth_sdf=_sdf,
    )
    assert fitting_module.TRACE_COUNT["stage"] == before
    assert second.displacement.shape == (90,)
    assert not np.allclose(np.asarray(first.points), np.asarray(second.points))
    # A changed static option (the profile length) does compile anew.
    fit_simplex_mesh(vol, top, init, iterations=(0, 0, 2), options=FitOptions(n_samples=5))
    assert fitting_module.TRACE_COUNT["stage"] == before + 1


def test_fit_bad_inputs_name_the_argument():
    vol = np.zeros((8, 8, 8), np.float32)
    top, init = simplex_sphere(2, 3.0, (4.0, 4.0, 4.0))
    with pytest.raises(ValueError, match="guides.index"):
        fit_simplex_mesh(vol, top, init, guides=(np.array([80]), np.zeros((1, 3))))
    with pytest.raises(ValueError, match="guides.target"):
        fit_simplex_mesh(vol, top, init, guides=(np.array([1, 2]), np.zeros((2, 2))))
    with pytest.raises(ValueError, match="initial: expected finite"):
        fit_simplex_mesh(vol, top, np.where(np.arange(80)[:, None] == 3, np.nan, init))
    with pytest.raises(ValueError, match="initial"):
        fit_simplex_mesh(vol, top, np.zeros((80, 2)))
    with pytest.raises(ValueError, match="initial"):
        fit_simplex_mesh(vol, top, np.zeros((81, 3)))
    with pytest.raises(ValueError, match="volume"):
        fit_simplex_mesh(np.zeros((8, 8)), top, init)
    with pytest.raises(ValueError, match="iterations"):
        fit_simplex_mesh(vol, top, init, iterations=(1, 2))
    with pytest.raises(ValueError, match="topology"):
        fit_simplex_mesh(vol, "mesh", init)
    with pytest.raises(ValueError, match="alpha"):
        FitOptions(alpha=1.5)
    with pytest.raises(ValueError, match="n_samples"):
        FitOptions(n_samples=4)
    with pytest.raises(ValueError, match="damping"):
        simplex_step(init, init, init, damping=-0.1)
    with pytest.raises(ValueError, match="previous"):
        simplex_step(init, np.zeros((3, 3)), init, damping=0.5)
    with pytest.raises(ValueError, match="neighbours"):
        simplex_angles(init, np.zeros((80, 2), np.int32))
    with pytest.raises(ValueError, match="neighbours"):
        simplex_angles(init, np.full((80, 3), 99))
    with pytest.raises(ValueError, match="target_angles"):
        internal_force(init, top, np.zeros(5))
