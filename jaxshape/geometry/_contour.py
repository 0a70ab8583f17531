"""Contour geometry: normals, signed area, arc-length resampling of polylines."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float

from .._validation import check_positive_int


def signed_area(points: Float[Array, "N 2"]) -> Float[Array, ""]:
    """Shoelace signed area of a closed polygon: positive when its vertices run
    counter-clockwise in the (x, y) axes as given (with y pointing down, clockwise on screen)."""
    x, y = points[:, 0], points[:, 1]
    return 0.5 * jnp.sum(x * jnp.roll(y, -1) - jnp.roll(x, -1) * y)


def check_parts(parts, n_points: int) -> tuple[tuple[int, int], ...] | None:
    """Validate a `parts` argument: None, or consecutive `(start, stop)` index ranges that
    tile `0..n_points` (each at least 2 landmarks). Returns it as a tuple of int pairs."""
    if parts is None:
        return None
    try:
        out = tuple((int(a), int(b)) for a, b in parts)
    except (TypeError, ValueError):
        raise ValueError(
            f"parts: expected a sequence of (start, stop) pairs, got {parts!r}"
        ) from None
    edge = 0
    for a, b in out:
        if a != edge or b - a < 2:
            raise ValueError(
                f"parts: expected consecutive ranges of >= 2 landmarks tiling 0..{n_points}, "
                f"got {out!r}"
            )
        edge = b
    if edge != n_points:
        raise ValueError(f"parts: the ranges end at {edge}, expected {n_points}; got {out!r}")
    return out


def _tangents(points, closed: bool):
    if closed:
        return jnp.roll(points, -1, axis=-2) - jnp.roll(points, 1, axis=-2)
    inner = points[..., 2:, :] - points[..., :-2, :]
    first = points[..., 1:2, :] - points[..., :1, :]
    last = points[..., -1:, :] - points[..., -2:-1, :]
    return jnp.concatenate([first, inner, last], axis=-2)


def contour_tangents(points, closed: bool = True, parts=None):
    """The (unnormalised) tangents `x_{i+1} - x_{i-1}` of a contour `(..., N, d)`, or of each
    of its `parts` (static `(start, stop)` ranges, each its own contour, closed or open as
    `closed` says)."""
    if parts is None:
        return _tangents(points, closed)
    return jnp.concatenate([_tangents(points[..., a:b, :], closed) for a, b in parts], axis=-2)


def contour_normals(
    points: Float[Array, "*batch N 2"], closed: bool = True, parts=None
) -> Float[Array, "*batch N 2"]:
    """Unit normals of a 2D contour at its landmarks (any leading batch axes).

    The tangent at landmark `i` is `x_{i+1} - x_{i-1}` (wrapping round when `closed`; one-sided
    at the ends of an open contour) and the normal is the tangent turned by -90°:
    `n = (t_y, -t_x) / |t|`. For a closed contour of positive `signed_area` it points outwards.
    A landmark whose neighbours coincide gets a zero normal rather than NaN. With `parts`
    (static `(start, stop)` ranges tiling the landmarks, e.g. the four outlines of the
    49-landmark lamp), each range is a contour of its own.
    """
    tangent = contour_tangents(points, closed, parts)
    tx, ty = tangent[..., 0], tangent[..., 1]
    # Written without a norm reduction, which XLA on CPU runs as a kernel of its own
    # rather than fusing it with the elementwise work around it.
    length2 = tx * tx + ty * ty
    positive = length2 > 0
    inv = jnp.where(positive, lax.rsqrt(jnp.where(positive, length2, 1.0)), 0.0)
    return jnp.stack([ty * inv, -tx * inv], axis=-1)


def resample_polyline(
    points: Float[Array, "M d"], n_points: int, closed: bool = True
) -> Float[Array, "n d"]:
    """`n_points` points equally spaced by arc length along a polyline (2D or 3D).

    The first output point is the first vertex. A closed polyline includes the segment from
    the last vertex back to the first and its points are spaced `L / n`; an open one ends at
    its last vertex, spacing `L / (n - 1)`. Repeated vertices (zero-length segments) are fine.
    `n_points` is static (a Python int).
    """
    n_points = check_positive_int(n_points, "n_points")
    if np.ndim(points) != 2 or np.shape(points)[0] < 1:
        raise ValueError(f"points: expected a polyline of shape (M, d) with M >= 1, got shape "
                         f"{np.shape(points)}")
    pts = jnp.concatenate([points, points[:1]]) if closed else points
    seg = jnp.linalg.norm(pts[1:] - pts[:-1], axis=-1)
    cum = jnp.concatenate([jnp.zeros(1, seg.dtype), jnp.cumsum(seg)])
    total = cum[-1]
    denom = n_points if closed else max(n_points - 1, 1)
    targets = total * jnp.arange(n_points, dtype=seg.dtype) / denom
    idx = jnp.clip(jnp.searchsorted(cum, targets, side="right") - 1, 0, seg.shape[0] - 1)
    frac = (targets - cum[idx]) / jnp.where(seg[idx] > 0, seg[idx], 1.0)
    frac = jnp.clip(frac, 0.0, 1.0)[:, None]
    return pts[idx] * (1.0 - frac) + pts[idx + 1] * frac
