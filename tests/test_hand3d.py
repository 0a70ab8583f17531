"""The voxel hand: exact distances, forward kinematics, MRI-like scans and the template mesh
(Heap 1998, §6.2.1, §6.2.5, §6.2.7)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape.data import (
    DIGITS,
    HAND3D_POSES,
    Hand3DPose,
    hand3d_guides,
    hand3d_part_transforms,
    hand3d_placement,
    hand3d_sdf,
    hand3d_template,
    hand3d_transfer,
    hand3d_vertices,
    hand3d_volume,
)
from jaxshape.data._hand3d import (
    _DEFAULT_CENTRE,
    _digit_chains,
    check_pose,
    part_sdf,
    rest_segments,
    thick_slices,
)
from jaxshape.mesh import vertex_normals
from jaxshape.mesh._topology import check_topology

SMALL = (24, 128, 128)
CENTRE = np.array(_DEFAULT_CENTRE)


@pytest.fixture(scope="module")
def template():
    return hand3d_template(5)


@pytest.fixture(scope="module")
def default_volume():
    return hand3d_volume(jax.random.key(0), HAND3D_POSES["spread"], speckle=0.0)


def _near_surface_points(pose, n, seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform([20, 20, 2], [236, 236, 46], size=(n, 3)).astype(np.float32)
    return p, np.asarray(hand3d_sdf(pose, p))


def test_sdf_gradient_is_unit_away_from_the_medial_axis():
    pose = HAND3D_POSES["index_bent"]
    p, d = _near_surface_points(pose, 20000, 0)
    parts = np.sort(np.asarray(part_sdf(check_pose(pose), jnp.asarray(p), 1.0,
                                        jnp.asarray(CENTRE, jnp.float32))), axis=1)
    keep = (np.abs(d) < 15) & (parts[:, 1] - parts[:, 0] > 1.0) & (np.abs(d) > 0.5)
    p = p[keep][:400]
    h = 0.05
    grad = np.stack([(np.asarray(hand3d_sdf(pose, p + h * e)) -
                      np.asarray(hand3d_sdf(pose, p - h * e))) / (2 * h) for e in np.eye(3)], 1)
    norms = np.linalg.norm(grad, axis=1)
    assert len(p) > 100
    np.testing.assert_allclose(norms, 1.0, atol=0.03)


def test_capsule_part_matches_brute_force_distance_to_its_segment():
    a, b, r = rest_segments()
    k = 4  # middle finger, middle segment: part 5
    t = np.linspace(0, 1, 4001)[:, None]
    seg = a[k] + t * (b[k] - a[k]) + CENTRE
    rng = np.random.default_rng(1)
    q = seg[rng.integers(0, len(seg), 300)] + rng.normal(0, 12, (300, 3))
    brute = np.min(np.linalg.norm(q[:, None] - seg[None], axis=-1), axis=1) - r[k]
    got = np.asarray(part_sdf(check_pose(Hand3DPose()), jnp.asarray(q, jnp.float32), 1.0,
                              jnp.asarray(CENTRE, jnp.float32)))[:, 1 + k]
    np.testing.assert_allclose(got, brute, atol=2e-3)


def test_zero_pose_gives_identity_transforms():
    r, t = hand3d_part_transforms(Hand3DPose())
    np.testing.assert_allclose(r, np.broadcast_to(np.eye(3), (16, 3, 3)), atol=1e-6)
    np.testing.assert_allclose(t, 0.0, atol=1e-4)


def test_flexed_fingertip_rotates_about_the_joint_axis():
    theta = 0.2
    flexion = np.zeros((4, 3))
    flexion[1, 0] = theta
    r, t = hand3d_part_transforms(Hand3DPose(flexion=flexion))
    base, d, lat, lengths, _ = _digit_chains()[1]
    tip = base + sum(lengths) * d + CENTRE
    posed = np.asarray(r[6]) @ tip + np.asarray(t[6])  # distal segment of the middle finger
    k = np.array([[0, -lat[2], lat[1]], [lat[2], 0, -lat[0]], [-lat[1], lat[0], 0]])
    rot = np.eye(3) + math.sin(theta) * k + (1 - math.cos(theta)) * k @ k
    expected = rot @ (tip - base - CENTRE) + base + CENTRE
    np.testing.assert_allclose(posed, expected, atol=1e-3)
    assert expected[2] < tip[2] - 10  # bent towards the palm (-z)


@pytest.mark.parametrize("name", list(HAND3D_POSES))
def test_bone_lengths_and_chains_preserved(name):
    r, t = (np.asarray(x) for x in hand3d_part_transforms(HAND3D_POSES[name]))
    a, b, _ = rest_segments()
    a, b = a + CENTRE, b + CENTRE
    pa = np.einsum("pij,pj->pi", r[1:], a) + t[1:]
    pb = np.einsum("pij,pj->pi", r[1:], b) + t[1:]
    np.testing.assert_allclose(np.linalg.norm(pb - pa, axis=1), np.linalg.norm(b - a, axis=1),
                               atol=1e-3)
    for digit in range(5):  # each segment starts where its parent ends
        for s in range(2):
            np.testing.assert_allclose(pa[3 * digit + s + 1], pb[3 * digit + s], atol=1e-3)


def test_every_pose_lies_inside_the_volume_with_a_margin():
    z, y, x = 48, 256, 256
    faces = []
    for axis, n in ((0, x), (1, y), (2, z)):
        for v in (0, n - 1):
            u, w = [np.arange(s) for i, s in enumerate((x, y, z)) if i != axis]
            uu, ww = np.meshgrid(u[::2], w[::2], indexing="ij")
            pts = np.empty(uu.shape + (3,))
            others = [i for i in range(3) if i != axis]
            pts[..., axis], pts[..., others[0]], pts[..., others[1]] = v, uu, ww
            faces.append(pts.reshape(-1, 3))
    border = np.concatenate(faces).astype(np.float32)
    for name, pose in HAND3D_POSES.items():
        assert float(np.min(hand3d_sdf(pose, border))) > 2.0, name


def test_thick_slices_average_a_slab_exactly():
    top = 7.3  # object: z <= top

    def sdf_fn(p):
        return p[..., 2] - top

    def values(p):
        return jnp.clip(0.5 - sdf_fn(p) / 0.8, 0.0, 1.0)

    out = np.asarray(thick_slices(values, sdf_fn, 0.0, 6, 2.4, 40, 40))
    z = np.arange(6) * 2.4
    expected = np.clip((top - (z - 1.2)) / 2.4, 0, 1)
    np.testing.assert_allclose(out[:, 20, 20], expected, atol=1e-5)
    assert np.ptp(out, axis=(1, 2)).max() < 1e-6  # the same in every column


def test_default_volume_shape_and_background_noise(default_volume):
    raw = default_volume.raw
    assert raw.shape == (20, 256, 256) and raw.dtype == np.uint8
    background = raw[:, :16, :16].astype(np.float64)  # far from the hand
    sd = background.std()
    assert abs(sd - 15.0) < 0.2 * 15.0
    # Rician magnitude of a constant 20 with sigma 15: sd from the analytic moments
    from scipy.special import i0e, i1e

    nu, sigma = 20.0, 15.0
    x = -(nu**2) / (2 * sigma**2)
    lag = (1 - x) * i0e(-x / 2) - x * i1e(-x / 2)  # the Laguerre L_{1/2}(x), exponent folded
    mean = sigma * math.sqrt(math.pi / 2) * lag
    expected_sd = math.sqrt(2 * sigma**2 + nu**2 - mean**2)
    assert abs(sd - expected_sd) < 0.06 * expected_sd
    assert abs(background.mean() - mean) < 1.0


def test_small_volume_is_deterministic_and_scaled():
    pose = HAND3D_POSES["thumb_out"]
    v1 = hand3d_volume(jax.random.key(3), pose, shape=SMALL)
    v2 = hand3d_volume(jax.random.key(3), pose, shape=SMALL)
    v3 = hand3d_volume(jax.random.key(4), pose, shape=SMALL)
    assert v1.raw.shape == (10, 128, 128)
    np.testing.assert_array_equal(v1.raw, v2.raw)
    assert np.mean(v1.raw != v3.raw) > 0.5
    assert (v1.scale, v1.centre) == hand3d_placement(SMALL) == (0.5, (63.5, 63.5, 11.5))


def test_clean_volume_agrees_with_the_sdf():
    pose = HAND3D_POSES["middle_ring_bent"]
    vol = hand3d_volume(jax.random.key(0), pose, shape=SMALL, noise=0.0, speckle=0.0,
                        texture=0.0)
    z = np.arange(vol.raw.shape[0]) * vol.slice_spacing
    zz, yy, xx = np.meshgrid(z, np.arange(128), np.arange(128), indexing="ij")
    pts = np.stack([xx, yy, zz], -1).reshape(-1, 3).astype(np.float32)
    d = np.asarray(hand3d_sdf(pose, pts, scale=vol.scale, centre=vol.centre))
    raw = vol.raw.reshape(-1)
    assert np.all(raw[d > 2.0] == 20)
    inside = raw[d < -2.0]
    assert inside.size > 1000 and np.all(inside >= 125)
    assert np.mean(inside < 180) > 0.02  # darker bone cores are there


def test_speckle_fraction():
    raw = hand3d_volume(jax.random.key(5), HAND3D_POSES["rest"], shape=SMALL,
                        speckle=0.05).raw
    corner = raw[:, :20, :20]
    frac = np.mean(corner == 255)
    assert 0.015 < frac < 0.035


def test_template_topology_surface_and_counts(template):
    check_topology(template.topology)
    assert template.rest_points.shape == (500, 3)
    d = np.asarray(hand3d_sdf(Hand3DPose(), template.rest_points))
    assert np.abs(d).max() < 0.5
    part = np.asarray(template.part)
    for f, name in enumerate(DIGITS):
        count = int(np.sum((part >= 1 + 3 * f) & (part < 4 + 3 * f)))
        assert count >= 25, (name, count)
    assert 200 < int(np.sum(part == 0)) < 350


def _sdf_gradient(pose, p, h=0.02):
    """Central differences of `hand3d_sdf` (one jitted shape for all six calls)."""
    return np.stack([(np.asarray(hand3d_sdf(pose, p + h * e)) -
                      np.asarray(hand3d_sdf(pose, p - h * e))) / (2 * h) for e in np.eye(3)], 1)


def test_template_has_no_folds_and_covers_the_fingertips(template):
    p = np.asarray(template.rest_points, np.float64)
    g = _sdf_gradient(Hand3DPose(), p.astype(np.float32))
    n = np.asarray(vertex_normals(template.rest_points, template.topology.neighbours))
    assert np.all(np.sum(n * g, axis=1) > 0)  # every §6.2.6 vertex normal points outward
    tri = np.asarray(template.topology.triangles)
    tn = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    assert np.all(np.sum(tn * g[tri].sum(axis=1), axis=1) > 0)  # every fan triangle outward
    gc = _sdf_gradient(Hand3DPose(), p[tri].mean(axis=1).astype(np.float32))
    assert np.all(np.sum(tn * gc, axis=1) > 0)  # also against the gradient at the centroid
    tips = np.array([b + (sum(L) + r[-1]) * d for b, d, _, L, r in _digit_chains()]) + CENTRE
    gap = np.min(np.linalg.norm(p[None] - tips[:, None], axis=-1), axis=1)
    assert np.all(gap < 3.0), gap  # a vertex on every fingertip


def test_posed_vertices_lie_on_the_posed_surface(template):
    for name, pose in HAND3D_POSES.items():
        v = hand3d_vertices(template, pose)
        d = np.abs(np.asarray(hand3d_sdf(pose, v)))
        # rigid parts: thumb-root vertices sink up to ~4 mm into the palm when the thumb
        # swings in (closed, thumb_in); elsewhere they stay on the surface
        assert d.max() < 4.0 and np.percentile(d, 99) < 1.5, (name, d.max())
    moved = hand3d_vertices(template, HAND3D_POSES["spread"])
    assert np.abs(np.asarray(moved) - np.asarray(template.rest_points)).max() > 5


def test_guides(template):
    pose = HAND3D_POSES["thumb_in"]
    index, target = hand3d_guides(template, pose, 80)
    again, _ = hand3d_guides(template, pose, 80)
    assert index.shape == (80,) and len(set(np.asarray(index).tolist())) == 80
    np.testing.assert_array_equal(index, again)
    np.testing.assert_allclose(target, np.asarray(hand3d_vertices(template, pose))[index])
    tips = np.array([b + (sum(L) + r[-1]) * d for b, d, _, L, r in _digit_chains()]) + CENTRE
    rest = np.asarray(template.rest_points)
    nearest = np.argmin(np.linalg.norm(rest[None] - tips[:, None], axis=-1), axis=1)
    np.testing.assert_array_equal(index[:5], nearest)  # fingertips first
    few, _ = hand3d_guides(template, pose, 25)
    np.testing.assert_array_equal(few, index[:25])


def test_bad_inputs(template):
    with pytest.raises(ValueError, match="pose.abduction"):
        hand3d_sdf(Hand3DPose(abduction=(0.0, 0.0, 0.0)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="pose.flexion"):
        hand3d_part_transforms(Hand3DPose(flexion=np.zeros((4, 2))))
    with pytest.raises(ValueError, match="pose.rotation"):
        hand3d_vertices(template, Hand3DPose(rotation=(np.nan, 0.0, 0.0)))
    with pytest.raises(ValueError, match="points"):
        hand3d_sdf(Hand3DPose(), np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="points"):
        hand3d_sdf(Hand3DPose(), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="frequency"):
        hand3d_template(0)
    with pytest.raises(ValueError, match="shape"):
        hand3d_volume(jax.random.key(0), Hand3DPose(), shape=(4, 16, 16))
    with pytest.raises(ValueError, match="noise"):
        hand3d_volume(jax.random.key(0), Hand3DPose(), shape=SMALL, noise=-1.0)
    with pytest.raises(ValueError, match="key"):
        hand3d_volume(3, Hand3DPose(), shape=SMALL)
    with pytest.raises(ValueError, match="n"):
        hand3d_guides(template, Hand3DPose(), 501)


def test_transfer_carries_points_with_their_part(template):
    """Vertices whose nearest part is their own go exactly where the template says; a round
    trip returns every point; unknown poses or bad points are rejected."""
    a, b = HAND3D_POSES["spread"], HAND3D_POSES["index_bent"]
    va = hand3d_vertices(template, a)
    moved = np.asarray(hand3d_transfer(va, a, b))
    want = np.asarray(hand3d_vertices(template, b))
    same = np.linalg.norm(moved - want, axis=1) < 1e-3
    assert same.mean() > 0.8
    back = np.asarray(hand3d_transfer(moved, b, a))
    ok = np.linalg.norm(back - np.asarray(va), axis=1) < 1e-3
    assert ok.mean() > 0.95
    # A rigid global motion carries every point rigidly, whatever its part.
    g = HAND3D_POSES["rest"]._replace(rotation=(0.0, 0.0, 0.3), translation=(5.0, -2.0, 1.0))
    rest = hand3d_vertices(template, HAND3D_POSES["rest"])
    np.testing.assert_allclose(hand3d_transfer(rest, HAND3D_POSES["rest"], g),
                               hand3d_vertices(template, g), atol=1e-3)
    with pytest.raises(ValueError, match="points"):
        hand3d_transfer(np.zeros((4, 2)), a, b)
    with pytest.raises(ValueError, match="to_pose"):
        hand3d_transfer(np.zeros((4, 3)), a, "rest")
