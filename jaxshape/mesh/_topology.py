"""2-simplex mesh connectivity: every vertex has exactly three neighbours (Heap 1998, §6.2.4;
Delingette 1994).

A 2-simplex mesh is the topological dual of a triangulated surface: one simplex vertex per
triangle, joined to the three triangles across its edges, and one simplex face per triangle
vertex (the cycle of triangles around it). Built here from a geodesic sphere of frequency
`f` (the icosahedron with every face cut into `f²` triangles): `20 f²` vertices, `10 f² + 2`
faces (12 pentagons, the rest hexagons). At `f = 5` that is 500 vertices, beside the 498 of
the thesis's hand-drawn hand mesh (§6.2.7). The connectivity is plain integer arrays, fixed
for a model's lifetime; the vertex positions travel separately as a `(V, 3)` array, so a 3D
PDM of a mesh is an ordinary PDM of its vertices.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._validation import check_positive_float, check_positive_int


class SimplexTopology(eqx.Module):
    """The connectivity of a closed 2-simplex mesh.

    **Fields:**
    - `neighbours`: `(V, 3)` int32, the three neighbours of every vertex, counter-clockwise
      as seen from outside the surface (so `(P2 - P1) x (P3 - P1)` points outwards).
    - `faces`: `(F, K)` int32, every face's vertex cycle, counter-clockwise from outside,
      padded with -1 to the largest face size `K`.
    - `face_sizes`: `(F,)` int32, the number of vertices of every face.
    - `triangles`: `(T, 3)` int32, a fan triangulation of the faces, counter-clockwise from
      outside: for rendering silhouettes, areas, enclosed volumes and inside tests.
    """

    neighbours: Int[Array, "V 3"]
    faces: Int[Array, "F K"]
    face_sizes: Int[Array, " F"]
    triangles: Int[Array, "T 3"]

    @property
    def n_vertices(self) -> int:
        return int(self.neighbours.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])


_PHI = (1.0 + 5.0**0.5) / 2.0
_ICO_VERTICES = np.array(
    [[-1, _PHI, 0], [1, _PHI, 0], [-1, -_PHI, 0], [1, -_PHI, 0],
     [0, -1, _PHI], [0, 1, _PHI], [0, -1, -_PHI], [0, 1, -_PHI],
     [_PHI, 0, -1], [_PHI, 0, 1], [-_PHI, 0, -1], [-_PHI, 0, 1]], dtype=np.float64)
_ICO_FACES = np.array(
    [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11],
     [1, 5, 9], [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8],
     [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
     [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)


@functools.lru_cache(maxsize=16)
def _geodesic(frequency: int) -> tuple[np.ndarray, np.ndarray]:
    f = frequency
    index: dict[tuple, int] = {}
    verts: list[np.ndarray] = []

    def vertex(p: np.ndarray) -> int:
        u = p / np.linalg.norm(p)
        key = tuple(np.round(u, 9))
        if key not in index:
            index[key] = len(verts)
            verts.append(u)
        return index[key]

    tris = []
    for a, b, c in _ICO_FACES:
        pa, pb, pc = _ICO_VERTICES[a], _ICO_VERTICES[b], _ICO_VERTICES[c]
        grid = {}
        for i in range(f + 1):
            for j in range(f + 1 - i):
                grid[i, j] = vertex(pa + (i / f) * (pb - pa) + (j / f) * (pc - pa))
        for i in range(f):
            for j in range(f - i):
                tris.append((grid[i, j], grid[i + 1, j], grid[i, j + 1]))
                if i + j < f - 1:
                    tris.append((grid[i + 1, j], grid[i + 1, j + 1], grid[i, j + 1]))
    return np.array(verts), np.array(tris, dtype=np.int64)


def geodesic_sphere(frequency: int) -> tuple[np.ndarray, np.ndarray]:
    """The geodesic sphere of a given frequency: every icosahedron face cut into `f²`
    triangles, the vertices pushed onto the unit sphere.

    **Arguments:**
    - `frequency`: `f >= 1`.

    **Returns:** `(vertices, triangles)`: `(10 f² + 2, 3)` float64 unit vectors and
    `(20 f², 3)` int64 vertex indices, counter-clockwise seen from outside.
    """
    f = check_positive_int(frequency, "frequency")
    v, t = _geodesic(f)
    return v.copy(), t.copy()


def _check_triangulation(vertices, triangles) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (N, 3), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("vertices: expected finite values, got NaN or infinite entries")
    if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"triangles: expected an integer array of shape (T, 3), got "
                         f"{t.dtype} {t.shape}")
    if t.size and (t.min() < 0 or t.max() >= len(v)):
        raise ValueError(f"triangles: expected indices in [0, {len(v)}), got "
                         f"[{t.min()}, {t.max()}]")
    return v, t.astype(np.int64)


def dual_mesh(vertices, triangles) -> tuple[SimplexTopology, np.ndarray]:
    """The 2-simplex mesh dual to a closed, consistently oriented triangulated surface.

    Simplex vertex `k` is triangle `k`, at its centroid; its neighbours are the triangles
    across its edges `(v0 v1)`, `(v1 v2)`, `(v2 v0)`, which keeps the counter-clockwise
    order. Simplex face `i` is the cycle of triangles around surface vertex `i`.

    **Arguments:**
    - `vertices`: `(N, 3)` surface vertices.
    - `triangles`: `(T, 3)` vertex indices, counter-clockwise seen from outside; every edge
      must be shared by exactly two triangles.

    **Returns:** `(topology, points)`: the `SimplexTopology` and `(T, 3)` float64 centroids.
    """
    v, t = _check_triangulation(vertices, triangles)
    edge_owner: dict[tuple[int, int], int] = {}
    for k, (a, b, c) in enumerate(t):
        for e in ((a, b), (b, c), (c, a)):
            if e in edge_owner:
                raise ValueError(f"triangles: edge {e} appears twice with the same direction "
                                 "(inconsistent orientation or a non-manifold edge)")
            edge_owner[e] = k
    neighbours = np.empty((len(t), 3), dtype=np.int64)
    for k, (a, b, c) in enumerate(t):
        for slot, (p, q) in enumerate(((a, b), (b, c), (c, a))):
            other = edge_owner.get((q, p))
            if other is None:
                raise ValueError(f"triangles: edge {(int(p), int(q))} has no opposite triangle "
                                 "(the surface is not closed)")
            neighbours[k, slot] = other
    # Around surface vertex i: triangle (i, a, b) is followed counter-clockwise by (i, b, c).
    following: dict[int, dict[int, tuple[int, int]]] = {}
    for k, tri in enumerate(t):
        for r in range(3):
            i, a, b = tri[r], tri[(r + 1) % 3], tri[(r + 2) % 3]
            following.setdefault(int(i), {})[int(a)] = (k, int(b))
    cycles = []
    for i in range(len(v)):
        ring = following.get(i)
        if not ring:
            raise ValueError(f"vertices: vertex {i} belongs to no triangle")
        start = next(iter(ring))
        cycle, a = [], start
        while True:
            k, a = ring[a]
            cycle.append(k)
            if a == start:
                break
            if len(cycle) > len(ring):
                raise ValueError(f"triangles: the triangles round vertex {i} do not form one "
                                 "cycle (a non-manifold vertex)")
        if len(cycle) != len(ring):
            raise ValueError(f"triangles: the triangles round vertex {i} do not form one cycle "
                             "(a non-manifold vertex)")
        cycles.append(cycle)
    width = max(len(c) for c in cycles)
    faces = np.full((len(cycles), width), -1, dtype=np.int64)
    for i, c in enumerate(cycles):
        faces[i, : len(c)] = c
    fan = [(c[0], c[j], c[j + 1]) for c in cycles for j in range(1, len(c) - 1)]
    topology = SimplexTopology(
        jnp.asarray(neighbours, dtype=jnp.int32),
        jnp.asarray(faces, dtype=jnp.int32),
        jnp.asarray([len(c) for c in cycles], dtype=jnp.int32),
        jnp.asarray(np.array(fan, dtype=np.int64), dtype=jnp.int32),
    )
    return topology, v[t].mean(axis=1)


@functools.lru_cache(maxsize=16)
def _sphere(frequency: int) -> tuple[SimplexTopology, np.ndarray]:
    topology, points = dual_mesh(*_geodesic(frequency))
    return topology, points / np.linalg.norm(points, axis=1, keepdims=True)


def simplex_sphere(
    frequency: int = 5, radius: float = 1.0, centre=(0.0, 0.0, 0.0)
) -> tuple[SimplexTopology, Float[Array, "V 3"]]:
    """A 2-simplex mesh on a sphere: the dual of the geodesic sphere of frequency `f`.

    **Arguments:**
    - `frequency`: `f >= 1`; the mesh has `20 f²` vertices (`f = 5`: 500).
    - `radius`: the sphere's radius (> 0).
    - `centre`: `(3,)` its centre.

    **Returns:** `(topology, points)` with `points` `(20 f², 3)` float32 on the sphere.
    """
    f = check_positive_int(frequency, "frequency")
    r = check_positive_float(radius, "radius")
    c = np.asarray(centre, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"centre: expected 3 finite coordinates, got {np.asarray(centre)!r}")
    topology, unit = _sphere(f)
    return topology, jnp.asarray(unit * r + c, dtype=jnp.float32)


def mesh_edges(topology: SimplexTopology) -> np.ndarray:
    """Every edge of the mesh once, as `(E, 2)` vertex indices with `i < j` (`E = 3V/2`)."""
    nb = np.asarray(topology.neighbours)
    i = np.repeat(np.arange(len(nb)), 3)
    j = nb.reshape(-1)
    keep = i < j
    return np.stack([i[keep], j[keep]], axis=1)


def check_topology(topology: SimplexTopology) -> None:
    """Check that `topology` is a closed 2-simplex mesh of a sphere-like surface.

    Every vertex has three distinct neighbours other than itself, adjacency is symmetric,
    every edge lies on exactly two faces, the faces' cycles follow the edges, and
    `V - E + F = 2`. Raises `ValueError` saying which condition fails, and where.
    """
    nb = np.asarray(topology.neighbours)
    v = len(nb)
    if nb.ndim != 2 or nb.shape[1] != 3:
        raise ValueError(f"topology.neighbours: expected shape (V, 3), got {nb.shape}")
    if nb.min() < 0 or nb.max() >= v:
        raise ValueError(f"topology.neighbours: expected indices in [0, {v}), got "
                         f"[{nb.min()}, {nb.max()}]")
    for i in range(v):
        row = nb[i]
        if len(set(row.tolist())) != 3 or i in row:
            raise ValueError(f"topology.neighbours: vertex {i} has neighbours {row.tolist()}, "
                             "expected three distinct vertices other than itself")
        for j in row:
            if i not in nb[j]:
                raise ValueError(f"topology.neighbours: {j} is a neighbour of {i} but not "
                                 "the other way round")
    faces = np.asarray(topology.faces)
    sizes = np.asarray(topology.face_sizes)
    count: dict[tuple[int, int], int] = {}
    for f, (row, n) in enumerate(zip(faces, sizes)):
        cyc = row[:n]
        if n < 3 or np.any(cyc < 0) or np.any(row[n:] != -1):
            raise ValueError(f"topology.faces: face {f} is malformed: {row.tolist()} (size {n})")
        for a, b in zip(cyc, np.roll(cyc, -1)):
            if b not in nb[a]:
                raise ValueError(f"topology.faces: face {f} steps from {a} to {b}, which are "
                                 "not neighbours")
            e = (min(a, b), max(a, b))
            count[e] = count.get(e, 0) + 1
    edges = {tuple(e) for e in mesh_edges(topology).tolist()}
    bad = [e for e in edges if count.get(e, 0) != 2]
    if bad or set(count) != edges:
        raise ValueError(f"topology: expected a closed mesh (every edge on two faces), got "
                         f"{len(bad)} edges on fewer or more")
    chi = v - len(edges) + len(faces)
    if chi != 2:
        raise ValueError(f"topology: expected Euler characteristic V - E + F = 2, got {chi}")


def vertex_normals(
    points: Float[Array, "V 3"], neighbours: Int[Array, "V 3"]
) -> Float[Array, "V 3"]:
    """The unit normal at every vertex: the normal of the plane through its three neighbours,
    pointing outwards (Heap 1998, §6.2.6, §6.3.1). Pure JAX; a degenerate neighbourhood gives
    a zero normal."""
    p1, p2, p3 = points[neighbours[:, 0]], points[neighbours[:, 1]], points[neighbours[:, 2]]
    n = jnp.cross(p2 - p1, p3 - p1)
    length = jnp.linalg.norm(n, axis=-1, keepdims=True)
    return jnp.where(length > 0, n / jnp.where(length > 0, length, 1.0), 0.0)
