"""2-simplex mesh connectivity (Heap 1998, §6.2.4): the dual of a geodesic sphere."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxshape.mesh import (
    SimplexTopology,
    check_topology,
    dual_mesh,
    geodesic_sphere,
    mesh_edges,
    simplex_sphere,
    vertex_normals,
)


@pytest.mark.parametrize("frequency", [1, 2, 3, 5])
def test_every_vertex_has_three_distinct_neighbours_and_the_mesh_is_closed(frequency):
    topology, points = simplex_sphere(frequency)
    nb = np.asarray(topology.neighbours)
    v = 20 * frequency**2
    assert nb.shape == (v, 3) and topology.n_faces == 10 * frequency**2 + 2
    assert all(len(set(row)) == 3 and i not in row for i, row in enumerate(nb.tolist()))
    # Brute force: simplex vertices are the geodesic triangles; neighbours share an edge.
    _, tris = geodesic_sphere(frequency)
    share = [{j for j in range(len(tris)) if j != i and len(set(tris[i]) & set(tris[j])) == 2}
             for i in range(len(tris))] if frequency <= 2 else None
    if share is not None:
        assert [set(row) for row in nb.tolist()] == share
    # Closed: every edge of the mesh lies on exactly two faces.
    counts = {}
    for row, n in zip(np.asarray(topology.faces), np.asarray(topology.face_sizes)):
        cyc = row[:n]
        for a, b in zip(cyc, np.roll(cyc, -1)):
            counts[(min(a, b), max(a, b))] = counts.get((min(a, b), max(a, b)), 0) + 1
    edges = {tuple(e) for e in mesh_edges(topology).tolist()}
    assert set(counts) == edges and set(counts.values()) == {2}
    assert v - len(edges) + topology.n_faces == 2
    assert sorted(set(np.asarray(topology.face_sizes).tolist())) == (
        [5] if frequency == 1 else [5, 6])
    check_topology(topology)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(points), axis=1), 1.0, rtol=1e-6)


def test_neighbours_are_counter_clockwise_so_normals_point_outwards():
    topology, points = simplex_sphere(3, radius=7.0, centre=(1.0, 2.0, 3.0))
    n = np.asarray(vertex_normals(points, topology.neighbours))
    radial = np.asarray(points) - np.array([1.0, 2.0, 3.0])
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, rtol=1e-5)
    assert np.min(np.sum(n * radial, axis=1)) > np.cos(np.radians(3.0))
    # The fan triangles are outward too: their signed volumes add up to the sphere's.
    p = np.asarray(points, dtype=np.float64) - np.array([1.0, 2.0, 3.0])
    t = np.asarray(topology.triangles)
    vol = np.sum(np.einsum("ij,ij->i", p[t[:, 0]], np.cross(p[t[:, 1]], p[t[:, 2]]))) / 6
    assert 0.9 * 4 / 3 * np.pi * 7.0**3 < vol < 4 / 3 * np.pi * 7.0**3


def test_a_plane_triangle_gives_the_normal_of_its_neighbours_plane():
    pts = jnp.array([[0.0, 0.0, 5.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, -1.0, 0.0]])
    nb = jnp.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]], dtype=jnp.int32)
    np.testing.assert_allclose(np.asarray(vertex_normals(pts, nb))[0], [0.0, 0.0, 1.0],
                               atol=1e-6)


def test_check_topology_finds_what_is_wrong():
    topology, _ = simplex_sphere(2)
    nb = np.asarray(topology.neighbours).copy()
    nb[0, 1] = nb[0, 0]
    with pytest.raises(ValueError, match="vertex 0"):
        check_topology(SimplexTopology(jnp.asarray(nb), topology.faces, topology.face_sizes,
                                       topology.triangles))
    nb = np.asarray(topology.neighbours).copy()
    a, b = nb[0, 0], nb[0, 1]
    j = next(j for j in range(len(nb)) if j not in (0, a, b) and 0 not in nb[j])
    nb[0, 2] = j
    with pytest.raises(ValueError, match="neighbour"):
        check_topology(SimplexTopology(jnp.asarray(nb), topology.faces, topology.face_sizes,
                                       topology.triangles))


def test_dual_mesh_rejects_open_or_inconsistent_surfaces():
    v, t = geodesic_sphere(1)
    with pytest.raises(ValueError, match="not closed"):
        dual_mesh(v, t[:-1])
    flipped = t.copy()
    flipped[0] = flipped[0, ::-1]
    with pytest.raises(ValueError, match="triangles"):
        dual_mesh(v, flipped)
    with pytest.raises(ValueError, match="vertices"):
        dual_mesh(v[:, :2], t)
    with pytest.raises(ValueError, match="frequency"):
        simplex_sphere(0)
    with pytest.raises(ValueError, match="radius"):
        simplex_sphere(2, radius=-1.0)
    with pytest.raises(ValueError, match="centre"):
        simplex_sphere(2, centre=(0.0, np.nan, 0.0))


def test_dual_of_a_tetrahedron():
    # Four triangles -> four simplex vertices, each a neighbour of the other three.
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    t = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    topology, points = dual_mesh(v, t)
    check_topology(topology)
    for i, row in enumerate(np.asarray(topology.neighbours).tolist()):
        assert set(row) == set(range(4)) - {i}
    np.testing.assert_allclose(points, v[t].mean(axis=1))
    assert np.asarray(topology.face_sizes).tolist() == [3, 3, 3, 3]
