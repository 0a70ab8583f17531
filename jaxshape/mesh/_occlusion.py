r"""Self-occlusion of mesh vertices by the mesh's own facets (Heap 1998, §6.3.3, eqs 6.19-6.20).

In a view's frame (`View.to_frame`: `(x, y, depth)`, depth growing away from the camera), a
facet `F = {x_{f_1}, ..., x_{f_k}}` occludes a vertex `x_v` when

`x_min < x_v < x_max`, `y_min < y_v < y_max`, `z_v > z_min` and `v ∉ F`,

with the minima and maxima over the facet's vertices (eq 6.20): the vertex lies inside the
facet's image-plane bounding box and further from the camera than the facet's nearest
point. The bounding box over-estimates occlusion, which the thesis prefers to a miss. The
image-plane test is the same in view-frame or pixel coordinates (the projection scales by
`k > 0` and shifts), so it runs in the view frame.

Vectorised as in the thesis's "brute force", but in one pass: all vertices against all facets
as a `(V, F)` boolean array reduced over `F`, optionally in chunks of vertices
(`lax.map`) to bound memory on large meshes. Facets are a simplex mesh's faces, `(F, K)`
vertex cycles padded with -1 (the padding is masked out).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from .._validation import ArrayIn, Checked, check_points, check_positive_int
from ._camera import _check_view
from ._topology import SimplexTopology


def facet_boxes(
    frame_points: Float[Array, "V 3"], faces: Int[Array, "F K"]
) -> tuple[Float[Array, "F 3"], Float[Array, "F 3"]]:
    """Each facet's bounding box in the view frame, `(lo, hi)` (eq 6.20), padding masked."""
    valid = faces >= 0
    p = frame_points[jnp.where(valid, faces, 0)]  # (F, K, 3)
    inf = jnp.asarray(jnp.inf, frame_points.dtype)
    lo = jnp.min(jnp.where(valid[..., None], p, inf), axis=1)
    hi = jnp.max(jnp.where(valid[..., None], p, -inf), axis=1)
    return lo, hi


def _occluded_block(points, ids, lo, hi, faces):
    x, y, z = points[:, 0, None], points[:, 1, None], points[:, 2, None]
    inside = (x > lo[:, 0]) & (x < hi[:, 0]) & (y > lo[:, 1]) & (y < hi[:, 1]) & (z > lo[:, 2])
    member = jnp.any(faces[None, :, :] == ids[:, None, None], axis=-1)  # (C, F)
    return jnp.any(inside & ~member, axis=1)


def occluded_vertices(
    frame_points: Float[Array, "V 3"],
    faces: Int[Array, "F K"],
    *,
    chunk_size: int | None = None,
) -> Bool[Array, " V"]:
    """Which vertices some facet occludes (eq 6.19), from view-frame coordinates.

    Pure JAX, no checks: `jit` / `vmap` it (over poses, say). `chunk_size` (static) processes
    that many vertices at a time.

    **Arguments:**
    - `frame_points`: `(V, 3)` vertices in the view frame `(x, y, depth)`.
    - `faces`: `(F, K)` int facet vertex cycles, padded with -1.
    - `chunk_size`: optional number of vertices per block.

    **Returns:** `(V,)` bool, True where the vertex is occluded.
    """
    n = frame_points.shape[0]
    lo, hi = facet_boxes(frame_points, faces)
    ids = jnp.arange(n, dtype=faces.dtype)
    if chunk_size is None or chunk_size >= n:
        return _occluded_block(frame_points, ids, lo, hi, faces)
    n_chunks = -(-n // chunk_size)
    pad = n_chunks * chunk_size - n
    # Padding rows: NaN coordinates fail every comparison; id -2 belongs to no facet.
    pts = jnp.concatenate([frame_points, jnp.full((pad, 3), jnp.nan, frame_points.dtype)])
    pid = jnp.concatenate([ids, jnp.full((pad,), -2, ids.dtype)])
    out = lax.map(
        lambda a: _occluded_block(a[0], a[1], lo, hi, faces),
        (pts.reshape(n_chunks, chunk_size, 3), pid.reshape(n_chunks, chunk_size)),
    )
    return out.reshape(-1)[:n]


def vertex_visibility(
    points: ArrayIn,
    topology: Checked,
    view: Checked = None,
    *,
    chunk_size: int | None = None,
) -> Bool[Array, " V"]:
    """Which vertices of a posed mesh no facet occludes in a view (Heap 1998, eqs 6.19-6.20).

    **Arguments:**
    - `points`: `(V, 3)` world coordinates of the mesh vertices.
    - `topology`: the mesh's `SimplexTopology` (its `faces` are the facets).
    - `view`: the `View` (default: the identity view, depth = world z).
    - `chunk_size`: optional number of vertices tested per block (>= 1).

    **Returns:** `(V,)` bool, True where the vertex is visible.
    """
    if not isinstance(topology, SimplexTopology):
        raise ValueError(f"topology: expected a SimplexTopology, got {type(topology).__name__}")
    points = check_points(points, "points", rank=2, dims=(3,), n_landmarks=topology.n_vertices)
    view = _check_view(view)
    if chunk_size is not None:
        chunk_size = check_positive_int(chunk_size, "chunk_size")
    frame = view.to_frame(points.astype(jnp.float32))
    return ~occluded_vertices(frame, topology.faces, chunk_size=chunk_size)
