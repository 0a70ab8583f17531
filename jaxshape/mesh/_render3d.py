"""Synthetic silhouette images of a posed mesh, in one view or several (a camera and its
mirror image, Heap 1998, §6.5.1, Fig. 6.10), with ground truth for the 3D tracker.

Drawing runs in OpenCV on NumPy (not jit-able): every projected triangle of
`topology.triangles` is filled, so their union is the silhouette, 8x8 supersampled for
anti-aliasing. Clutter (random lines and blobs behind the object) is drawn by the same helper
as `jaxshape.image.render_shape`, and the rendering keywords (`background`, `foreground`,
`blur`, `noise`, `clutter`) are `render_shape`'s, with its defaults. Randomness comes from the
`jax.random` key only: same key, same image.
"""

from __future__ import annotations

import jax
import numpy as np

from .._validation import Checked, check_key, check_points, numpy_generator
from ..image.internal import (
    SUPERSAMPLE,
    CanvasStyle,
    canvas_style,
    check_size,
    draw_clutter,
    fill_polygons,
    finish_canvas,
)
from ._camera import check_views
from ._topology import SimplexTopology


def _render(rng: np.random.Generator, points, topology, views, size: tuple[int, int],
            style: CanvasStyle) -> np.ndarray:
    if not isinstance(topology, SimplexTopology):
        raise ValueError(f"topology: expected a SimplexTopology, got {type(topology).__name__}")
    pts = check_points(points, "points_world", rank=2, dims=(3,),
                       n_landmarks=topology.n_vertices)
    height, width = size
    canvas = np.full((height * SUPERSAMPLE, width * SUPERSAMPLE), style.background, np.float32)
    draw_clutter(rng, canvas, style.clutter, (height, width))
    tris = np.asarray(topology.triangles)
    for view in views:
        image_pts = np.asarray(view.project(pts), np.float64)
        # One polygon per call: fillPoly alternates the fill where polygons overlap.
        for poly in image_pts[tris]:
            fill_polygons(canvas, [poly], style.foreground, closed=True)
    return finish_canvas(canvas, (height, width), style, rng)


def _still(key, points, topology, views: tuple, shape, style: dict) -> np.ndarray:
    rng = numpy_generator(key)
    return _render(rng, points, topology, views, check_size(shape, "shape"), canvas_style(style))


def render_mesh_silhouette(
    key,
    points_world,
    topology: Checked,
    view: Checked = None,
    shape: tuple[int, int] = (240, 320),
    **style,
) -> np.ndarray:
    """A grey image of a posed mesh's silhouette in one view: every projected triangle
    filled with `foreground` over `background` (intensities in [0, 1]), anti-aliased; then
    optional clutter behind it, a Gaussian blur of `blur` px, additive Gaussian noise of s.d.
    `noise`, clipping to [0, 1].

    **Arguments:**
    - `key`: a `jax.random` key (clutter and noise).
    - `points_world`: `(V, 3)` mesh vertices, world frame.
    - `topology`: the `SimplexTopology` (its `triangles` are filled).
    - `view`: the `View` (default identity: discard z), or a sequence of them drawn into the
      same image (as `render_views_silhouette`).
    - `shape`: `(height, width)` of the image.
    - `style`: the keywords `background` (default 0.1), `foreground` (0.9), `blur` (1.0),
      `noise` (0.0) and `clutter` (0: the number of random lines / blobs behind the
      object), as `jaxshape.image.render_shape`.

    **Returns:** `(height, width)` float32 NumPy image, indexed `[row = y, col = x]`.
    """
    return _still(key, points_world, topology, check_views(view, "view"), shape, style)


def render_views_silhouette(key, points_world, topology: Checked, views: Checked,
                            shape: tuple[int, int] = (240, 640), **style) -> np.ndarray:
    """One image holding the mesh's silhouette in several views: a camera and its mirror
    image side by side (Heap 1998, §6.5.1, Fig. 6.10; `mirror_stereo_rig`). As
    `render_mesh_silhouette`, with `views` a sequence of `View`s drawn into the same image.

    **Returns:** `(height, width)` float32 NumPy image.
    """
    return _still(key, points_world, topology, check_views(views), shape, style)


def render_sequence(key, points_world, topology: Checked, views: Checked = None,
                    shape: tuple[int, int] = (240, 320), **style) -> np.ndarray:
    """Frames of a moving mesh: `(T, V, 3)` posed vertices (e.g. `posed_trajectory` of a
    ground-truth track) drawn as `render_views_silhouette` does, frame `t` with the key
    `jax.random.fold_in(key, t)` (so a frame does not depend on how many follow). The
    rendering keywords (`background`, `foreground`, `blur`, `noise`, `clutter`) are
    `render_mesh_silhouette`'s.

    **Returns:** `(T, height, width)` float32 NumPy frames for `track3d`.
    """
    key = check_key(key)
    pts = np.asarray(points_world)
    if pts.ndim != 3:
        raise ValueError(f"points_world: expected shape (T, V, 3), got {pts.shape}")
    views, size, style = check_views(views), check_size(shape, "shape"), canvas_style(style)
    return np.stack([
        _render(numpy_generator(jax.random.fold_in(key, t)), p, topology, views, size, style)
        for t, p in enumerate(pts)
    ])
