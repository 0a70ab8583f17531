"""Self-occlusion (Heap 1998, eqs 6.19-6.20): the vectorised test equals a brute-force double
loop, hides what lies behind a nearer object, and batches under vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxshape.mesh as jm
from jaxshape.geometry import rotation_matrix_3d


def brute_force_occluded(frame, faces, sizes):
    """Eq 6.19 literally: every vertex against every facet, in Python."""
    frame = np.asarray(frame)
    out = np.zeros(len(frame), bool)
    for v in range(len(frame)):
        xv, yv, zv = frame[v]
        for f in range(len(faces)):
            cyc = [int(i) for i in faces[f, : sizes[f]]]
            if v in cyc:
                continue
            p = frame[cyc]
            if (p[:, 0].min() < xv < p[:, 0].max() and p[:, 1].min() < yv < p[:, 1].max()
                    and zv > p[:, 2].min()):
                out[v] = True
                break
    return out


def random_view(rng):
    axis = rng.normal(size=3)
    q = np.asarray(rotation_matrix_3d(axis, rng.uniform(0, np.pi)))
    if rng.uniform() < 0.5:
        q = q @ np.diag([1.0, 1.0, -1.0])  # a mirrored view
    return jm.View.create(q, rng.uniform(0.5, 2.0), rng.uniform(-10, 10, size=2))


@pytest.mark.parametrize("seed", [0, 1])
def test_vectorised_occlusion_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    topo, unit = jm.simplex_sphere(frequency=3)
    # A lumpy, non-convex mesh so boxes overlap in every way.
    points = np.asarray(unit) * rng.uniform(5.0, 15.0, size=(len(unit), 1)) + rng.normal(
        0, 1.0, size=(len(unit), 3))
    points = jnp.asarray(points, jnp.float32)
    view = random_view(rng)
    frame = view.to_frame(points)
    faces, sizes = np.asarray(topo.faces), np.asarray(topo.face_sizes)
    expected = brute_force_occluded(frame, faces, sizes)
    got = np.asarray(jm.occluded_vertices(frame, topo.faces))
    assert 0 < expected.sum() < len(expected)  # a real mix, not a trivial case
    np.testing.assert_array_equal(got, expected)
    chunked = np.asarray(jm.occluded_vertices(frame, topo.faces, chunk_size=37))
    np.testing.assert_array_equal(chunked, expected)
    visible = np.asarray(jm.vertex_visibility(points, topo, view, chunk_size=50))
    np.testing.assert_array_equal(visible, ~expected)


def _two_spheres():
    """A big sphere (radius 20) at the origin and a small one (radius 6) behind it (+z: away
    from the identity camera), partly sticking out to the side."""
    topo, unit = jm.simplex_sphere(frequency=3)
    v = topo.n_vertices
    big = np.asarray(unit) * 20.0
    small = np.asarray(unit) * 6.0 + np.array([18.0, 0.0, 40.0])
    faces = np.asarray(topo.faces)
    combined = jm.SimplexTopology(
        jnp.concatenate([topo.neighbours, topo.neighbours + v]),
        jnp.asarray(np.concatenate([faces, np.where(faces >= 0, faces + v, -1)]), jnp.int32),
        jnp.concatenate([topo.face_sizes, topo.face_sizes]),
        jnp.concatenate([topo.triangles, topo.triangles + v]),
    )
    return combined, jnp.asarray(np.concatenate([big, small]), jnp.float32), v


def test_sphere_behind_a_bigger_sphere_is_hidden():
    topo, points, v = _two_spheres()
    pts = np.asarray(points)
    visible = np.asarray(jm.vertex_visibility(points, topo))
    small = pts[v:]
    inside_disc = np.hypot(small[:, 0], small[:, 1]) < 20.0 - 2.0
    assert inside_disc.sum() > 20
    assert not visible[v:][inside_disc].any()  # every small-sphere vertex behind the disc
    # The big sphere's vertices facing the camera are all visible (nothing is in front).
    facing = pts[:v, 2] < -0.8 * 20.0
    assert facing.sum() >= 5 and visible[:v][facing].all()
    # Seen from behind (a half turn about y), the small sphere's far side faces the camera
    # and nothing is in front of it.
    back = jm.View.create(np.diag([-1.0, 1.0, -1.0]))
    visible_back = np.asarray(jm.vertex_visibility(points, topo, back))
    small_facing = small[:, 2] > 40.0 + 0.8 * 6.0
    assert small_facing.sum() >= 3 and visible_back[v:][small_facing].all()
    # Without the big sphere, the hidden small-sphere vertices facing the camera show.
    topo1, _ = jm.simplex_sphere(frequency=3)
    alone = np.asarray(jm.vertex_visibility(points[v:], topo1))
    front = (small[:, 2] < 40.0 - 0.8 * 6.0) & inside_disc
    assert front.sum() >= 3 and alone[front].all() and not visible[v:][front].any()


def test_occlusion_is_vmappable_over_poses():
    topo, unit = jm.simplex_sphere(frequency=2)
    angles = jnp.linspace(0.0, 1.5, 4)
    pts = jax.vmap(lambda a: (unit * jnp.array([10.0, 6.0, 3.0])) @ rotation_matrix_3d(
        jnp.array([1.0, 0.5, 0.0]), a).T)(angles)
    batched = jax.jit(jax.vmap(lambda p: jm.occluded_vertices(p, topo.faces)))(pts)
    for k in range(4):
        np.testing.assert_array_equal(
            np.asarray(batched[k]),
            brute_force_occluded(pts[k], np.asarray(topo.faces), np.asarray(topo.face_sizes)))


def test_visibility_rejects_bad_inputs():
    topo, unit = jm.simplex_sphere(frequency=2)
    with pytest.raises(ValueError, match="points"):
        jm.vertex_visibility(unit[:10], topo)
    with pytest.raises(ValueError, match="points"):
        jm.vertex_visibility(unit.at[0, 0].set(jnp.nan), topo)
    with pytest.raises(ValueError, match="topology"):
        jm.vertex_visibility(unit, topo.faces)
    with pytest.raises(ValueError, match="view"):
        jm.vertex_visibility(unit, topo, view=np.eye(3))
    with pytest.raises(ValueError, match="chunk_size"):
        jm.vertex_visibility(unit, topo, chunk_size=0)
