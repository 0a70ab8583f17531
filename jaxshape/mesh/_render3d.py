"""Synthetic silhouette images of a posed mesh, in one view or several (a camera and its
mirror image, Heap 1998, §6.5.1, Fig. 6.10), with ground truth for the 3D tracker.

Drawing runs in OpenCV on NumPy (not jit-able): every projected triangle of
`topology.triangles` is filled, so their union is the silhouette, 8x8 supersampled for
anti-aliasing. Clutter (random lines and blobs behind the object) is drawn by the same helper
as `jaxshape.image.render_shape`. Randomness comes from the integer `seed` only.
"""

from __future__ import annotations

import numpy as np

from .._validation import Checked, check_points
from ..image.internal import SUPERSAMPLE, check_canvas, draw_clutter, fill_polygons, finish_canvas
from ._camera import check_views
from ._topology import SimplexTopology


def _render(points, topology, views, shape, background, foreground, blur, noise, clutter, seed):
    if not isinstance(topology, SimplexTopology):
        raise ValueError(f"topology: expected a SimplexTopology, got {type(topology).__name__}")
    pts = check_points(points, "points_world", rank=2, dims=(3,),
                       n_landmarks=topology.n_vertices)
    height, width, blur, noise, clutter = check_canvas(shape, blur, noise, clutter, background,
                                                       foreground, name="shape")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    canvas = np.full((height * SUPERSAMPLE, width * SUPERSAMPLE), float(background),
                     np.float32)
    draw_clutter(rng, canvas, clutter, (height, width))
    tris = np.asarray(topology.triangles)
    for view in views:
        image_pts = np.asarray(view.project(pts), np.float64)
        polygons = list(image_pts[tris])
        # One polygon per call: fillPoly alternates the fill where polygons overlap.
        for poly in polygons:
            fill_polygons(canvas, [poly], float(foreground), closed=True)
    return finish_canvas(canvas, (height, width), blur, noise, rng)


def render_mesh_silhouette(
    points_world,
    topology: Checked,
    view: Checked = None,
    shape: tuple[int, int] = (240, 320),
    *,
    background: float = 0.1,
    foreground: float = 0.9,
    blur: float = 1.0,
    noise: float = 0.0,
    clutter: int = 0,
    seed: int = 0,
) -> np.ndarray:
    """A grey image of a posed mesh's silhouette in one view: every projected triangle
    filled with `foreground` over `background` (intensities in [0, 1], as
    `jaxshape.image.render_shape`), anti-aliased; then optional clutter behind it, a
    Gaussian blur of `blur` px, additive Gaussian noise of s.d. `noise`, clipping to [0, 1].

    **Arguments:**
    - `points_world`: `(V, 3)` mesh vertices, world frame.
    - `topology`: the `SimplexTopology` (its `triangles` are filled).
    - `view`: the `View` (default identity: discard z).
    - `shape`: `(height, width)` of the image.
    - `background`, `foreground`, `blur`, `noise`: as above.
    - `clutter`: the number of random lines / blobs behind the object.
    - `seed`: integer seed of the clutter and noise.

    **Returns:** `(height, width)` float32 NumPy image, indexed `[row = y, col = x]`.
    """
    return _render(points_world, topology, check_views(view, "view"), shape, background,
                   foreground, blur, noise, clutter, seed)


def render_views_silhouette(
    points_world,
    topology: Checked,
    views: Checked,
    shape: tuple[int, int] = (240, 640),
    *,
    background: float = 0.1,
    foreground: float = 0.9,
    blur: float = 1.0,
    noise: float = 0.0,
    clutter: int = 0,
    seed: int = 0,
) -> np.ndarray:
    """One image holding the mesh's silhouette in several views: a camera and its mirror
    image side by side (Heap 1998, §6.5.1, Fig. 6.10; `mirror_stereo_rig`). As
    `render_mesh_silhouette`, with `views` a sequence of `View`s drawn into the same image.

    **Returns:** `(height, width)` float32 NumPy image.
    """
    return _render(points_world, topology, check_views(views), shape, background, foreground,
                   blur, noise, clutter, seed)


def render_sequence(
    points_world,
    topology: Checked,
    views: Checked = None,
    shape: tuple[int, int] = (240, 320),
    *,
    seed: int = 0,
    **render,
) -> np.ndarray:
    """Frames of a moving mesh: `(T, V, 3)` posed vertices (e.g. `posed_trajectory` of a
    ground-truth track) drawn as `render_views_silhouette` does, frame `t` with seed
    `seed + t`. Extra keywords (`background`, `foreground`, `blur`, `noise`, `clutter`)
    pass through.

    **Returns:** `(T, height, width)` float32 NumPy frames for `track3d`.
    """
    pts = np.asarray(points_world)
    if pts.ndim != 3:
        raise ValueError(f"points_world: expected shape (T, V, 3), got {pts.shape}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected a non-negative integer, got {seed!r}")
    unknown = set(render) - {"background", "foreground", "blur", "noise", "clutter"}
    if unknown:
        raise ValueError(f"render: unexpected keyword(s) {sorted(unknown)}; expected "
                         "background, foreground, blur, noise or clutter")
    views = check_views(views)
    return np.stack([
        _render(p, topology, views, shape, render.get("background", 0.1),
                render.get("foreground", 0.9), render.get("blur", 1.0),
                render.get("noise", 0.0), render.get("clutter", 0), int(seed) + t)
        for t, p in enumerate(pts)
    ])
