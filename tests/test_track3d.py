"""Tracking a 3D PDM from 2D images (Heap 1998, §6.3-6.5): cameras and the mirror rig, the
weighted Arun update, silhouette rendering, and the tracker converging on clean images."""

import dataclasses
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxshape.mesh as jm
from jaxshape.geometry import estimate_similarity, rotation_matrix_3d
from jaxshape.image import ContourMeasure, pack_image
from jaxshape.mesh import _track3d
from jaxshape.models import PDM

SIZE = (160, 200)
TRUE_ANGLE = 0.3  # in-plane rotation of the true pose (rad)


@pytest.fixture(scope="module")
def mesh_model():
    """A 3-mode PDM of 10 ellipsoids (semi-axes 30-40, 20-25, 10-14) with a bump, on the
    180-vertex simplex sphere."""
    topo, unit = jm.simplex_sphere(frequency=3)
    unit = np.asarray(unit, np.float64)
    rng = np.random.default_rng(0)
    shapes = []
    for _ in range(10):
        axes = np.array([rng.uniform(30, 40), rng.uniform(20, 25), rng.uniform(10, 14)])
        bump = rng.uniform(3, 6) * np.exp(-((unit - [1.0, 0.0, 0.0]) ** 2).sum(1) / 0.2)
        shapes.append(unit * axes + unit * bump[:, None])
    return PDM.fit(np.stack(shapes), n_modes=3, align=False), topo


def _angle_z(rotation):
    r = np.asarray(rotation)
    return float(np.arctan2(r[1, 0], r[0, 0]))


def _random_similarity(rng):
    rot = rotation_matrix_3d(rng.normal(size=3), rng.uniform(-np.pi, np.pi))
    return np.asarray(rot), rng.uniform(0.5, 2.0), rng.uniform(-20, 20, size=3)


# ---------------------------------------------------------------- weighted Arun (6.8-6.12)


def test_weighted_arun_recovers_a_similarity_exactly():
    rng = np.random.default_rng(3)
    for _ in range(3):
        rot, scale, shift = _random_similarity(rng)
        source = rng.normal(0, 10, size=(30, 3))
        target = scale * source @ rot.T + shift
        weights = rng.uniform(0.01, 5.0, size=30)
        t = jm.weighted_arun(source, target, weights)
        np.testing.assert_allclose(np.asarray(t.rotation), rot, atol=2e-5)
        np.testing.assert_allclose(float(t.scale), scale, rtol=2e-5)
        np.testing.assert_allclose(np.asarray(t.translation), shift, atol=2e-3)
        np.testing.assert_allclose(np.asarray(t.apply(jnp.asarray(source, jnp.float32))),
                                   target, atol=2e-3)
        # Zero weights ignore their points entirely: corrupt them and nothing changes.
        bad = target.copy()
        bad[:10] += rng.normal(0, 50, size=(10, 3))
        w0 = weights.copy()
        w0[:10] = 0.0
        t0 = jm.weighted_arun(source, bad, w0)
        np.testing.assert_allclose(np.asarray(t0.rotation), rot, atol=2e-5)
        np.testing.assert_allclose(float(t0.scale), scale, rtol=2e-5)


def test_weighted_arun_agrees_with_estimate_similarity_and_stays_proper():
    rng = np.random.default_rng(4)
    rot, scale, shift = _random_similarity(rng)
    source = rng.normal(0, 10, size=(30, 3))
    target = scale * source @ rot.T + shift + rng.normal(0, 1.0, size=(30, 3))
    weights = rng.uniform(0.1, 2.0, size=30)
    mine = jm.weighted_arun(source, target, weights)
    ref = estimate_similarity(jnp.asarray(source, jnp.float32), jnp.asarray(target, jnp.float32),
                              jnp.asarray(weights, jnp.float32))
    # Same centroids and cross-covariance: the rotations agree even with noise.
    np.testing.assert_allclose(np.asarray(mine.rotation), np.asarray(ref.rotation), atol=1e-5)
    np.testing.assert_allclose(float(mine.scale), float(ref.scale), rtol=2e-2)
    # A mirrored target: the best orthogonal fit is a reflection; dR must stay a rotation.
    mirrored = source * np.array([1.0, 1.0, -1.0])
    t = jm.weighted_arun(source, mirrored, weights)
    assert np.linalg.det(np.asarray(t.rotation)) == pytest.approx(1.0, abs=1e-5)
    fixed = jm.weighted_arun(source, target, weights, fixed_scale=True)
    assert float(fixed.scale) == 1.0
    with pytest.raises(ValueError, match="weights"):
        jm.weighted_arun(source, target, -weights)
    with pytest.raises(ValueError, match="target"):
        jm.weighted_arun(source, target[:5], weights)


# ---------------------------------------------------------------- cameras and stereo (6.5.1)


def test_identity_view_discards_z_and_movements_keep_depth():
    view = jm.View.create()
    X = jnp.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    np.testing.assert_allclose(np.asarray(view.project(X)), [[1.0, 2.0], [-4.0, 5.0]])
    np.testing.assert_allclose(np.asarray(view.depth(X)), [3.0, -6.0])
    rot = rotation_matrix_3d(jnp.array([1.0, 2.0, 0.5]), 0.7)
    v = jm.View.create(rot, 2.5, (10.0, -3.0))
    d = jnp.array([[1.5, -2.0], [0.3, 0.4]])
    world = v.unproject_movement(d)
    np.testing.assert_allclose(np.asarray(v.depth(world)), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(v.project_vectors(world)), np.asarray(d), atol=1e-5)
    with pytest.raises(ValueError, match="rotation"):
        jm.View.create(np.ones((3, 3)))
    with pytest.raises(ValueError, match="scale"):
        jm.View.create(scale=0.0)


def test_mirror_rig_maps_world_points_consistently_into_both_views():
    direct, mirrored = jm.mirror_stereo_rig((160, 400), scale=1.5)
    assert np.linalg.det(np.asarray(direct.rotation)) == pytest.approx(1.0, abs=1e-5)
    assert np.linalg.det(np.asarray(mirrored.rotation)) == pytest.approx(-1.0, abs=1e-5)
    # The origin sits at the centres of the two halves of the image.
    origin = jnp.zeros((1, 3))
    np.testing.assert_allclose(np.asarray(direct.project(origin))[0], [100.0, 80.0], atol=1e-4)
    np.testing.assert_allclose(np.asarray(mirrored.project(origin))[0], [300.0, 80.0],
                               atol=1e-3)
    # At 45° the mirror shows the side view: image x of the reflection follows -z.
    X = jnp.asarray(np.random.default_rng(5).uniform(-30, 30, size=(8, 3)), jnp.float32)
    np.testing.assert_allclose(np.asarray(mirrored.project(X))[:, 0],
                               300.0 - 1.5 * np.asarray(X)[:, 2], atol=1e-3)
    # The mirrored view is the direct view of the reflected scene.
    # (the rig's mirror: normal m at 45°, through d m with 2 d k cos 45° = 200 px)
    m = np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0)
    plane_point = 200.0 / (2.0 * 1.5 * np.cos(np.pi / 4)) * m
    Xn = np.asarray(X, np.float64)
    reflected = Xn - 2.0 * ((Xn - plane_point) @ m)[:, None] * m
    np.testing.assert_allclose(np.asarray(mirrored.project(X)),
                               np.asarray(direct.project(jnp.asarray(reflected, jnp.float32))),
                               atol=2e-3)
    # Triangulation from the two image positions recovers the world points.
    images = jnp.stack([direct.project(X), mirrored.project(X)])
    np.testing.assert_allclose(np.asarray(jm.triangulate((direct, mirrored), images)),
                               np.asarray(X), atol=2e-3)
    # Calibration from four reference points recovers each view, reflection included.
    ref = X[:4]
    for view, reflected_flag in ((direct, False), (mirrored, True)):
        cal = jm.calibrate_view(ref, view.project(ref), reflected=reflected_flag)
        np.testing.assert_allclose(np.asarray(cal.rotation), np.asarray(view.rotation),
                                   atol=1e-4)
        np.testing.assert_allclose(float(cal.scale), float(view.scale), rtol=1e-4)
        np.testing.assert_allclose(np.asarray(cal.project(X)), np.asarray(view.project(X)),
                                   atol=1e-2)
    with pytest.raises(ValueError, match="world_points"):
        jm.calibrate_view(ref[:3], direct.project(ref[:3]))
    with pytest.raises(ValueError, match="image_points"):
        jm.calibrate_view(ref, direct.project(ref)[:2])


def test_boundary_vertices_of_a_sphere_are_its_rim():
    topo, unit = jm.simplex_sphere(frequency=3, radius=10.0)
    normals = jm.vertex_normals(unit, topo.neighbours)
    radial = np.asarray(unit) / 10.0
    np.testing.assert_allclose(np.asarray(normals), radial, atol=0.05)
    rim = np.asarray(jm.boundary_vertices(normals, jm.View.create()))
    nz = np.abs(np.asarray(normals)[:, 2])
    np.testing.assert_array_equal(rim, nz < 0.5)
    assert 0 < rim.sum() < len(rim)


def test_silhouette_area_and_mirror_image():
    topo, pts = jm.simplex_sphere(frequency=3, radius=20.0)
    direct, mirrored = jm.mirror_stereo_rig((100, 240), scale=1.0)
    one = jm.render_mesh_silhouette(jax.random.key(0), pts, topo, direct, (100, 240), blur=0.0)
    area = ((one - 0.1) / 0.8).sum()
    # The faceted sphere lies just inside the true one: its outline is a little smaller.
    assert 0.95 * np.pi * 400 < area < np.pi * 400
    both = jm.render_views_silhouette(jax.random.key(0), pts, topo, (direct, mirrored), (100, 240),
                                      blur=0.0)
    assert ((both - 0.1) / 0.8).sum() == pytest.approx(2 * area, rel=0.01)
    assert both[50, 60] == pytest.approx(0.9) and both[50, 180] == pytest.approx(0.9)
    assert both[50, 120] == pytest.approx(0.1)
    cluttered = jm.render_mesh_silhouette(jax.random.key(1), pts, topo, direct, (100, 240),
                                          clutter=5)
    again = jm.render_mesh_silhouette(jax.random.key(1), pts, topo, direct, (100, 240),
                                      clutter=5)
    np.testing.assert_array_equal(cluttered, again)
    assert not np.array_equal(cluttered, one)
    with pytest.raises(ValueError, match="key"):
        jm.render_mesh_silhouette(1, pts, topo, direct, (100, 240))
    with pytest.raises(ValueError, match="points_world"):
        jm.render_mesh_silhouette(jax.random.key(0), pts[:5], topo, direct)


# ---------------------------------------------------------------- tracking (6.3-6.5)


def _truth(model, depth=0.0):
    return jm.Track3DState.create((100.0, 80.0, depth), 1.0,
                                  rotation_matrix_3d(jnp.array([0.0, 0.0, 1.0]), TRUE_ANGLE),
                                  n_params=model.n_params)


def _offset_start(model, scale=1.1):
    """3 px / 2.5 px off in x / y, 5° in the image plane, 10% too big."""
    return jm.Track3DState.create(
        (103.0, 77.5, 0.0), scale,
        rotation_matrix_3d(jnp.array([0.0, 0.0, 1.0]), TRUE_ANGLE + np.deg2rad(5.0)),
        n_params=model.n_params)


def _assert_in_plane_pose(result, frame=-1):
    u = np.asarray(result.translation[frame])
    assert np.hypot(u[0] - 100.0, u[1] - 80.0) < 1.0
    assert abs(np.rad2deg(_angle_z(result.rotation[frame]) - TRUE_ANGLE)) < 1.0


def _frames(model, topo, truth, n=25):
    image = jm.render_mesh_silhouette(jax.random.key(0), jm.posed_points(model, truth), topo, None,
                                      SIZE)
    return np.repeat(image[None], n, axis=0)


def test_simply_weighted_tracker_converges_and_cannot_see_depth(mesh_model):
    model, topo = mesh_model
    # The truth lies 6 units deeper than the start: invisible to the identity camera.
    frames = _frames(model, topo, _truth(model, depth=6.0))
    opts = jm.Track3DOptions(directional=False)
    result = jm.track3d(model, topo, frames, _offset_start(model), options=opts)
    u0 = np.asarray(result.translation[0])
    assert np.hypot(u0[0] - 100.0, u0[1] - 80.0) < np.hypot(3.0, 2.5)  # moves toward it
    _assert_in_plane_pose(result)
    assert np.all(np.asarray(result.n_evidence) > 10)
    # The depth of u is unobservable in one view and stays where it started.
    assert np.all(np.abs(np.asarray(result.translation)[:, 2]) < 0.5)


def test_directional_tracker_converges_without_retracing(mesh_model):
    model, topo = mesh_model
    opts = jm.Track3DOptions()  # directional weights, occlusion on
    result = jm.track3d(model, topo, _frames(model, topo, _truth(model)), _offset_start(model),
                        options=opts)
    _assert_in_plane_pose(result)
    middle = _track3d._track_jit._cache_size()
    assert middle >= 1
    # Another sequence of the same size (a noisy one, another start) reuses the compilation,
    # and so does another weighting (the switch is an array, not a static flag).
    noisy = _frames(model, topo, _truth(model)) + np.random.default_rng(1).normal(
        0, 0.02, size=(25,) + SIZE).astype(np.float32)
    again = jm.track3d(model, topo, noisy, _offset_start(model, scale=0.95), options=opts)
    _assert_in_plane_pose(again)
    simple = dataclasses.replace(opts, directional=False, fixed_scale=True)
    jm.track3d(model, topo, noisy, _offset_start(model, scale=1.0), options=simple)
    assert _track3d._track_jit._cache_size() == middle


def test_fixed_scale_holds_s_exactly(mesh_model):
    model, topo = mesh_model
    opts = jm.Track3DOptions(fixed_scale=True, directional=False)
    result = jm.track3d(model, topo, _frames(model, topo, _truth(model)),
                        _offset_start(model, scale=1.0), options=opts)
    assert np.all(np.asarray(result.scale) == np.float32(1.0))
    _assert_in_plane_pose(result)


def test_track3d_step_iterates_one_frame(mesh_model):
    model, topo = mesh_model
    image = _frames(model, topo, _truth(model), n=1)[0]
    opts = jm.Track3DOptions(n_iter=25)
    state, count = jm.track3d_step(model, topo, None, image, _offset_start(model), opts)
    assert int(count) > 10
    u = np.asarray(state.pose.translation)
    assert np.hypot(u[0] - 100.0, u[1] - 80.0) < 1.0
    assert abs(np.rad2deg(_angle_z(state.pose.rotation) - TRUE_ANGLE)) < 1.0


def test_two_views_resolve_depth_one_view_cannot(mesh_model):
    model, topo = mesh_model
    shape = (160, 400)
    direct, mirrored = jm.mirror_stereo_rig(shape)
    truth = jm.Track3DState.create((0.0, 0.0, 6.0), 1.0, None, n_params=model.n_params)
    image = jm.render_views_silhouette(jax.random.key(0), jm.posed_points(model, truth), topo,
                                       (direct, mirrored), shape)
    start = jm.Track3DState.create((2.0, -1.0, 0.0), 1.0, None, n_params=model.n_params)
    # A 15° boundary band: with the thesis's 30°, the side view of this thin object pulls
    # its band vertices out to the rim through the shape modes, which drags x by ~1 px.
    opts = jm.Track3DOptions(fixed_scale=True, max_angle_deg=15.0)
    stereo = jm.track3d(model, topo, np.repeat(image[None], 25, axis=0), start,
                        views=(direct, mirrored), options=opts)
    u = np.asarray(stereo.translation)
    assert abs(u[-1, 2] - 6.0) < 0.5  # the mirror view moves the depth to the truth
    assert abs(u[0, 2]) > 3.0  # most of the way in the first step
    assert np.hypot(u[-1, 0], u[-1, 1]) < 0.5
    # (One view alone leaves the depth put: test_simply_weighted_tracker_converges...)


def test_bad_inputs_raise_value_errors_naming_the_argument(mesh_model):
    model, topo = mesh_model
    start = _offset_start(model)
    frames = np.zeros((2, 30, 30), np.float32)
    with pytest.raises(ValueError, match="frames"):
        jm.track3d(model, topo, frames[0], start)
    with pytest.raises(ValueError, match="frames"):
        jm.track3d(model, topo, frames * np.nan, start)
    small_topo, _ = jm.simplex_sphere(frequency=2)
    with pytest.raises(ValueError, match="topology"):
        jm.track3d(model, small_topo, frames, start)
    model2d = PDM.fit(np.random.default_rng(0).normal(size=(5, 10, 2)), n_modes=2,
                      align=False)
    with pytest.raises(ValueError, match="model"):
        jm.track3d(model2d, topo, frames, start)
    with pytest.raises(ValueError, match="state.b"):
        jm.track3d(model, topo, frames, jm.Track3DState.create(n_params=2))
    with pytest.raises(ValueError, match="state"):
        jm.track3d(model, topo, frames, (start.pose, start.b))
    with pytest.raises(ValueError, match="views"):
        jm.track3d(model, topo, frames, start, views=[])
    with pytest.raises(ValueError, match="options"):
        jm.track3d(model, topo, frames, start, options={"n_iter": 2})
    with pytest.raises(ValueError, match="n_samples"):
        ContourMeasure(n_samples=2)
    with pytest.raises(ValueError, match="measure"):
        jm.track3d(model, topo, frames, start, measure="edges")
    with pytest.raises(ValueError, match="max_angle_deg"):
        jm.Track3DOptions(max_angle_deg=120.0)
    with pytest.raises(ValueError, match="image"):
        jm.track3d_step(model, topo, None, frames, start)
    with pytest.raises(ValueError, match="mirror_angle_deg"):
        jm.mirror_stereo_rig((100, 200), mirror_angle_deg=90.0)


def test_evidence_is_zero_off_the_boundary(mesh_model):
    model, topo = mesh_model
    truth = _truth(model)
    image = _frames(model, topo, truth, n=1)[0]
    view = jm.View.create()

    @jax.jit
    def evidence_and_masks(packed, state):
        ev = jm.gather_evidence(model, topo, (view,), packed, state, jm.Track3DOptions())
        X = jm.posed_points(model, state)
        boundary = jm.boundary_vertices(jm.vertex_normals(X, topo.neighbours), view)
        return ev, boundary & ~jm.occluded_vertices(view.to_frame(X), topo.faces)

    ev, candidates = evidence_and_masks(pack_image(image), truth)
    w, candidates = np.asarray(ev.weight), np.asarray(candidates)
    assert np.all(w[~candidates] == 0.0) and np.sum(w > 0) > 10
    assert np.all(np.asarray(ev.view)[w > 0] == 0) and np.all(np.asarray(ev.view)[w == 0] == -1)
    # On the true pose the edges are where the model already is: movements under 1.5 px,
    # none in depth.
    dX = np.asarray(ev.movement)
    assert np.all(dX[:, 2] == 0.0)
    assert np.max(np.linalg.norm(dX[w > 0], axis=1)) < 1.5


def test_tracks_a_moving_sequence_within_a_pixel(mesh_model):
    model, topo = mesh_model
    t = np.arange(25, dtype=np.float32)
    rot = jax.vmap(lambda a: rotation_matrix_3d(jnp.array([0.0, 0.0, 1.0]), a))(
        TRUE_ANGLE + 0.01 * t)
    truth = jm.Track3DResult(jnp.stack([97.0 + 0.25 * t, 80.0 + 0 * t, 0 * t], axis=1),
                             jnp.ones(25), rot, jnp.zeros((25, model.n_params)),
                             jnp.zeros(25, jnp.int32))
    frames = jm.render_sequence(jax.random.key(0), jm.posed_trajectory(model, truth), topo, None,
                                SIZE, noise=0.01)
    assert frames.shape == (25,) + SIZE
    third = jm.render_mesh_silhouette(jax.random.fold_in(jax.random.key(0), 3),
                                      jm.posed_trajectory(model, truth)[3], topo, None, SIZE,
                                      noise=0.01)
    np.testing.assert_array_equal(frames[3], third)  # frame t: the key folded with t
    start = jm.Track3DState.create(truth.translation[0], 1.0, truth.rotation[0],
                                   truth.b[0])
    result = jm.track3d(model, topo, frames, start)
    err = jm.pose_errors(result, truth, jm.View.create())
    assert np.all(np.asarray(err.in_plane) < 1.0)
    # One iteration per frame (the thesis's choice) follows the 0.57°/frame turn with a lag
    # (the aperture problem: edges only show the normal part of the motion), ~3.6° here.
    angles = np.array([_angle_z(r) for r in np.asarray(result.rotation)])
    assert np.all(np.abs(np.rad2deg(angles - (TRUE_ANGLE + 0.01 * t))) < 5.0)
    assert angles[-1] - angles[0] > 0.6 * 0.24
    # Out-of-plane rotation is weakly observed in one view (§6.4) but must stay bounded.
    assert np.all(np.asarray(err.rotation_deg) < 10.0)
    assert np.all(np.abs(np.asarray(err.scale_ratio) - 1.0) < 0.05)
    with pytest.raises(ValueError, match="truth.translation"):
        jm.pose_errors(result, types.SimpleNamespace(
            translation=truth.translation[:3], scale=truth.scale, rotation=truth.rotation))
    with pytest.raises(ValueError, match="colour"):
        jm.render_sequence(jax.random.key(0), np.zeros((1, topo.n_vertices, 3)), topo, None,
                           SIZE, colour=1)
