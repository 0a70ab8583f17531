r"""Scaled orthographic cameras, a view seen in a mirror, and their calibration (Heap 1998,
§6.3, eq. 6.5 and "simply by discarding the z-coordinates"; §6.5.1 stereo with a mirror).

A `View` maps a world point `X` to the image by a scaled orthographic projection

`X_img = k (Q X)_{xy} + c`,

`Q` a 3x3 orthogonal matrix (`det Q = +1` for a direct view, `-1` for a view seen in a
mirror: §6.5.1, "one of the transformations also included a reflection"), `k > 0` pixels per
world unit and `c` the image position of the world origin. `Q X` is the point in the view's
frame, `(x, y, z)`: image x to the right, image y *down* (the project's pixel convention),
and `z = (Q X)_z` the *depth*, growing *away from the camera* (the camera looks along the
view frame's +z axis, at `z = -∞`). So a smaller depth is nearer the camera, and the
occlusion test of eqs 6.19-6.20 ("occluded if `z_v > z_min`") reads literally.

The default view is the identity: the thesis's camera, which projects by discarding `z`.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from .._validation import (
    ArrayIn,
    Checked,
    as_float_array,
    check_finite,
    check_points,
    check_positive_float,
)


class View(eqx.Module):
    """A scaled orthographic view of the world (see the module docstring).

    **Fields:**
    - `rotation`: `(3, 3)` orthogonal `Q`, world -> view frame (det ±1).
    - `scale`: scalar `k > 0`, image pixels per world unit.
    - `offset`: `(2,)` `c`, the image position of the world origin.
    """

    rotation: Float[Array, "3 3"]
    scale: Float[Array, ""]
    offset: Float[Array, "2"]

    @classmethod
    def create(cls, rotation=None, scale=1.0, offset=(0.0, 0.0)) -> View:
        """A view from plain numbers; checks that `rotation` is orthogonal and `scale > 0`.

        **Arguments:**
        - `rotation`: `(3, 3)` orthogonal matrix (default identity: discard `z`).
        - `scale`: pixels per world unit (> 0).
        - `offset`: `(2,)` image position of the world origin.

        **Returns:** a `View`.
        """
        q = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
        if q.shape != (3, 3) or not np.all(np.isfinite(q)):
            raise ValueError(f"rotation: expected a finite (3, 3) matrix, got shape {q.shape}")
        err = float(np.max(np.abs(q @ q.T - np.eye(3))))
        if err > 1e-4:
            raise ValueError(f"rotation: expected an orthogonal matrix (Q Qᵀ = I), got "
                             f"max |Q Qᵀ - I| = {err:.3g}")
        k = check_positive_float(scale, "scale")
        c = np.asarray(offset, dtype=np.float64)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"offset: expected 2 finite numbers, got {np.asarray(offset)!r}")
        return cls(jnp.asarray(q, jnp.float32), jnp.asarray(k, jnp.float32),
                   jnp.asarray(c, jnp.float32))

    @property
    def direction(self) -> Float[Array, "3"]:
        """The world direction the camera looks along (depth grows along it): `Q`'s third row."""
        return self.rotation[2]

    @property
    def reflected(self) -> Array:
        """Whether the view is seen in a mirror (`det Q < 0`)."""
        return jnp.linalg.det(self.rotation) < 0

    def to_frame(self, points: Float[Array, "*batch 3"]) -> Float[Array, "*batch 3"]:
        """World points in the view frame, `Q X`: `(x, y, depth)`, unscaled."""
        return points @ self.rotation.T

    def project(self, points: Float[Array, "*batch 3"]) -> Float[Array, "*batch 2"]:
        """World points to image pixels: `k (Q X)_{xy} + c`."""
        return self.scale * self.to_frame(points)[..., :2] + self.offset

    def depth(self, points: Float[Array, "*batch 3"]) -> Float[Array, "*batch"]:
        """The depth `(Q X)_z` of world points (larger = further from the camera)."""
        return points @ self.rotation[2]

    def project_vectors(self, vectors: Float[Array, "*batch 3"]) -> Float[Array, "*batch 2"]:
        """World displacements to image displacements (no offset): `k (Q v)_{xy}`."""
        return self.scale * (vectors @ self.rotation[:2].T)

    def unproject_movement(self, movement: Float[Array, "*batch 2"]) -> Float[Array, "*batch 3"]:
        """An image-plane movement `(dx, dy)` (px) as a world movement whose depth component
        in this view's frame is zero: `Qᵀ (dx / k, dy / k, 0)`."""
        return (movement / self.scale) @ self.rotation[:2]

    def image_plane_projector(self) -> Float[Array, "3 3"]:
        """`Qᵀ diag(1, 1, 0) Q`: the world-frame projector onto the view's image plane."""
        q = self.rotation[:2]
        return q.T @ q


def _check_view(view, name: str = "view") -> View:
    if view is None:
        return View.create()
    if not isinstance(view, View):
        raise ValueError(f"{name}: expected a jaxshape.mesh.View, got {type(view).__name__}")
    return view


def check_views(views, name: str = "views") -> tuple[View, ...]:
    """`None` (the identity view), one `View`, or a non-empty sequence of them, as a tuple."""
    if views is None or isinstance(views, View):
        return (_check_view(views, name),)
    try:
        views = tuple(views)
    except TypeError:
        raise ValueError(f"{name}: expected a View or a sequence of Views, got "
                         f"{type(views).__name__}") from None
    if not views:
        raise ValueError(f"{name}: expected at least one View, got an empty sequence")
    return tuple(_check_view(v, f"{name}[{i}]") for i, v in enumerate(views))


def reflection_matrix(normal: ArrayIn) -> Float[Array, "3 3"]:
    """The Householder reflection `I - 2 m mᵀ` about the plane through the origin with unit
    normal `m` (normalised here)."""
    m = np.asarray(normal, dtype=np.float64)
    if m.shape != (3,) or not np.all(np.isfinite(m)) or np.linalg.norm(m) == 0:
        raise ValueError(f"normal: expected a non-zero finite 3-vector, got {np.asarray(normal)!r}")
    m = m / np.linalg.norm(m)
    return jnp.asarray(np.eye(3) - 2.0 * np.outer(m, m), jnp.float32)


def mirror_view(view: Checked, normal: ArrayIn, point: ArrayIn) -> View:
    """The view of the same camera into a plane mirror: the reflected scene seen directly.

    A plane mirror through `point` with unit normal `m` shows the camera the world reflected
    about that plane, `X_m = H X + 2 (p·m) m` with `H = I - 2 m mᵀ` (Heap 1998, §6.5.1,
    Fig. 6.10). So the mirrored view is `Q' = Q H` (`det Q' = -det Q`: a reflection), with
    the same scale, and offset `c' = c + 2 k (p·m) (Q m)_{xy}`. Depth in the mirrored view is
    measured along the reflected ray (up to a constant, which the occlusion test ignores).

    **Arguments:**
    - `view`: the direct view (`None`: the identity view).
    - `normal`: `(3,)` the mirror plane's normal (world frame; any length).
    - `point`: `(3,)` a point on the mirror plane.

    **Returns:** the mirrored `View`.
    """
    view = _check_view(view)
    h = reflection_matrix(normal)
    m = np.asarray(normal, dtype=np.float64)
    m = m / np.linalg.norm(m)
    p = np.asarray(point, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"point: expected 3 finite coordinates, got {np.asarray(point)!r}")
    shift = jnp.asarray(2.0 * float(p @ m) * m, jnp.float32)
    return View(view.rotation @ h, view.scale, view.offset + view.project_vectors(shift))


def mirror_stereo_rig(
    image_shape: tuple[int, int],
    *,
    scale: float = 1.0,
    mirror_angle_deg: float = 45.0,
    separation: float | None = None,
) -> tuple[View, View]:
    """A one-camera stereo rig with a mirror beside the object (Heap 1998, §6.5.1, Fig. 6.10).

    The camera looks straight down the world +z axis (the identity rotation), and the world
    origin appears at the centre of the image's left half. A plane mirror stands to the
    right (+x) of the origin, its normal `(cos a, 0, sin a)` at `a = mirror_angle_deg` from
    the image plane, placed so that the reflection of the world origin appears `separation`
    pixels to the right (default: half the image width, the centre of the right half). At
    `a = 45°` the mirror shows the object from the side, looking along world -x: the two
    views' image planes are perpendicular.

    **Arguments:**
    - `image_shape`: `(height, width)` of the combined image.
    - `scale`: pixels per world unit (> 0).
    - `mirror_angle_deg`: the mirror's tilt, in (0, 90) degrees.
    - `separation`: image distance (px) from the object to its reflection (> 0).

    **Returns:** `(direct, mirrored)` views.
    """
    if len(image_shape) != 2:
        raise ValueError(f"image_shape: expected (height, width), got {image_shape!r}")
    height, width = (check_positive_float(v, "image_shape") for v in image_shape)
    k = check_positive_float(scale, "scale")
    a = check_positive_float(mirror_angle_deg, "mirror_angle_deg")
    if not a < 90.0:
        raise ValueError(f"mirror_angle_deg: expected an angle in (0, 90), got {a}")
    sep = width / 2.0 if separation is None else check_positive_float(separation, "separation")
    direct = View.create(np.eye(3), k, (width / 4.0, height / 2.0))
    rad = np.deg2rad(a)
    m = np.array([np.cos(rad), 0.0, np.sin(rad)])
    # The origin's reflection is 2 d m for a mirror through p with p·m = d; its image lies
    # 2 d cos(a) k px to the right.
    d = sep / (2.0 * k * np.cos(rad))
    return direct, mirror_view(direct, m, d * m)


def calibrate_view(
    world_points: ArrayIn, image_points: ArrayIn, *, reflected: bool = False
) -> View:
    """A scaled orthographic view from >= 4 world <-> image correspondences (Heap 1998,
    §6.5.1: calibrated from four reference points located in each view).

    First the affine camera `x_img = A X + t` (`A` 2x3) by least squares; then the nearest
    scaled orthographic `A ≈ k [q1; q2]` with orthonormal rows (the SVD `A = U S Vᵀ` gives
    `[q1; q2] = U Vᵀ`, `k = mean(S)`); `t` is refitted for that `A`. An orthographic image
    cannot tell the depth axis from its opposite, so the third row is `q3 = ±(q1 × q2)`:
    `+` for a direct view (`det Q = +1`), `-` for a view seen in a mirror (`reflected=True`,
    `det Q = -1`).

    **Arguments:**
    - `world_points`: `(n, 3)` reference points, `n >= 4`, not all on one line.
    - `image_points`: `(n, 2)` their image positions (px).
    - `reflected`: whether the view is seen in a mirror.

    **Returns:** the `View`.
    """
    world = check_points(world_points, "world_points", rank=2, dims=(3,))
    image = check_points(image_points, "image_points", rank=2, dims=(2,))
    n = world.shape[0]
    if n < 4:
        raise ValueError(f"world_points: expected at least 4 reference points, got {n}")
    if image.shape[0] != n:
        raise ValueError(f"image_points: expected {n} points like world_points, got shape "
                         f"{tuple(image.shape)}")
    w = np.asarray(world, np.float64)
    x = np.asarray(image, np.float64)
    centred = w - w.mean(axis=0)
    sing = np.linalg.svd(centred, compute_uv=False)
    if sing[1] <= 1e-9 * max(sing[0], 1e-30):
        raise ValueError("world_points: expected points spanning at least a plane, got points "
                         "on one line")
    design = np.concatenate([w, np.ones((n, 1))], axis=1)
    sol, *_ = np.linalg.lstsq(design, x, rcond=None)  # (4, 2)
    a = sol[:3].T  # (2, 3)
    u, s, vt = np.linalg.svd(a, full_matrices=False)
    rows = u @ vt
    k = float(s.mean())
    if not k > 0:
        raise ValueError("image_points: the correspondences give a degenerate (zero) scale")
    third = np.cross(rows[0], rows[1]) * (-1.0 if reflected else 1.0)
    q = np.concatenate([rows, third[None]], axis=0)
    offset = (x - k * w @ rows.T).mean(axis=0)
    return View.create(q, k, offset)


def triangulate(views: Checked, image_points: ArrayIn) -> Float[Array, "N 3"]:
    """World points from their images in two or more non-parallel views (least squares).

    Solves `k_v (Q_v X)_{xy} = x_v - c_v` for every view `v` jointly.

    **Arguments:**
    - `views`: a sequence of `V >= 2` `View`s.
    - `image_points`: `(V, N, 2)` each point's image in each view.

    **Returns:** `(N, 3)` world points.
    """
    views = check_views(views)
    pts = as_float_array(image_points, "image_points")
    if pts.ndim != 3 or pts.shape[0] != len(views) or pts.shape[-1] != 2:
        raise ValueError(f"image_points: expected shape ({len(views)}, N, 2), one image per "
                         f"view, got {tuple(pts.shape)}")
    check_finite(pts, "image_points")
    a = jnp.concatenate([v.scale * v.rotation[:2] for v in views], axis=0)  # (2V, 3)
    rhs = jnp.concatenate([(p - v.offset).T for v, p in zip(views, pts)], axis=0)  # (2V, N)
    sol, *_ = jnp.linalg.lstsq(a, rhs)
    return sol.T


def boundary_vertices(
    normals_world: Float[Array, "V 3"], view: View, max_angle_deg: float = 30.0
) -> Bool[Array, " V"]:
    """Which vertices lie on (or near) the projected model boundary (Heap 1998, §6.3.1).

    A vertex is deemed on the boundary when its unit normal subtends less than
    `max_angle_deg` to the image plane: `|n · d| < sin(max_angle)`, `d` the viewing
    direction. Pure JAX (no checks): use it under `jit` / `vmap`.

    **Arguments:**
    - `normals_world`: `(V, 3)` unit vertex normals (`vertex_normals`), world frame.
    - `view`: the `View`.
    - `max_angle_deg`: the angle (degrees).

    **Returns:** `(V,)` bool.
    """
    sin_max = jnp.sin(jnp.deg2rad(jnp.asarray(max_angle_deg, jnp.float32)))
    length = jnp.linalg.norm(normals_world, axis=-1)
    return (jnp.abs(normals_world @ view.direction) < sin_max * length) & (length > 0)
