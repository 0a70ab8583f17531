"""Tracking errors against ground truth (Heap 1998, Chapter 5 reports fitness only; the
reproduction adds landmark error, REPRODUCTION.md fig5_5).

Automatically placed landmarks slide along the boundary from frame to frame (§4.5), so a
per-landmark error mixes sliding with misfit. The error used here is a *contour distance*:
the mean distance from the tracked landmarks to the true outline, averaged with the mean
distance from the true outline's points (those inside the image) to the tracked contour. It
is zero exactly when the two curves coincide and is in pixels.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import ArrayIn, check_finite, check_positive_float


def point_to_polyline(
    points: Float[Array | np.ndarray, "M 2"],
    polyline: Float[Array | np.ndarray, "K 2"],
    closed: bool = False,
) -> Float[Array | np.ndarray, " M"]:
    """The distance from each point to the nearest point of a polyline (its segments, and
    the closing one when `closed`), in one vectorised pass over `M x K` segments. Written
    once for both array libraries: JAX arrays in (jit-able, `closed` static), JAX out;
    NumPy in, NumPy out (no compilation per outline length, for per-frame evaluation)."""
    xp = jnp if isinstance(points, jax.Array) or isinstance(polyline, jax.Array) else np
    a = polyline if closed else polyline[:-1]
    b = xp.roll(polyline, -1, axis=0) if closed else polyline[1:]
    ab = b - a
    ap = points[:, None, :] - a[None]
    den = xp.sum(ab * ab, axis=-1)
    t = xp.clip(xp.sum(ap * ab[None], axis=-1) / xp.where(den > 0, den, 1.0), 0.0, 1.0)
    d = ap - t[..., None] * ab[None]
    return xp.sqrt(xp.min(xp.sum(d * d, axis=-1), axis=1))


def contour_distance(
    shape: ArrayIn,
    outline: ArrayIn,
    *,
    closed: bool = False,
    outline_closed: bool = True,
    height: float | None = None,
) -> float:
    """The symmetric mean contour distance (module docstring) between a tracked shape and a
    true outline, in px.

    **Arguments:**
    - `shape`: `(N, 2)` tracked landmarks (image px); `closed`: whether they form a closed
      contour.
    - `outline`: `(K, 2)` the true boundary, densely sampled (`outline_closed`: closed).
    - `height`: when given, outline points below `y = height - 1` (outside the frame, e.g. a
      forearm cut below the image) are left out of the outline-to-shape half.

    **Returns:** the distance (a Python float; NaN if `shape` has a non-finite landmark).
    """
    shape = np.asarray(shape, np.float32)
    outline = np.asarray(outline, np.float32)
    for name, arr in (("shape", shape), ("outline", outline)):
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 2:
            raise ValueError(f"{name}: expected (n, 2) points with n >= 2, got {arr.shape}")
    check_finite(outline, "outline")
    if not np.all(np.isfinite(shape)):
        return float("nan")
    inside = outline
    if height is not None:
        check_positive_float(height, "height")
        keep = outline[:, 1] <= height - 1
        inside = outline[keep] if keep.any() else outline
    dense = _densify(outline, outline_closed)
    forward = point_to_polyline(shape, dense, outline_closed)
    backward = point_to_polyline(_densify(inside, False), shape, closed)
    return float(0.5 * (np.mean(forward) + np.mean(backward)))


def _densify(points: np.ndarray, closed: bool, step: float = 2.0) -> np.ndarray:
    """Points at most `step` px apart along a polyline (the outline side of the distance
    then weighs the boundary by length, not by how densely it was given)."""
    pts = np.concatenate([points, points[:1]]) if closed else points
    seg = pts[1:] - pts[:-1]
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step).astype(np.int64))
    which = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n) + 1) / np.repeat(n, n)
    out = pts[which] + seg[which] * frac[:, None]
    return np.concatenate([pts[:1], out]).astype(np.float32)


def tracked_fraction(errors: ArrayIn, threshold: float) -> float:
    """The fraction of frames whose error is at most `threshold` (NaN counts as lost)."""
    e = np.asarray(errors, np.float64)
    check_positive_float(threshold, "threshold")
    if e.ndim != 1 or e.size == 0:
        raise ValueError(f"errors: expected a non-empty (T,) array, got shape {e.shape}")
    return float(np.mean(np.where(np.isfinite(e), e <= threshold, False)))


def recovery_frames(errors: ArrayIn, changes: ArrayIn, threshold: float, hold: int = 3
                    ) -> np.ndarray:
    """For each change at frame `c`, the frames until the error is back at or under
    `threshold` for `hold` consecutive frames (0: never lost it), or NaN if that does not
    happen before the next change (or the end). Returns `(len(changes),)` float64."""
    e = np.asarray(errors, np.float64)
    c = np.asarray(changes, np.int64).reshape(-1)
    check_positive_float(threshold, "threshold")
    if e.ndim != 1:
        raise ValueError(f"errors: expected a (T,) array, got shape {e.shape}")
    good = np.where(np.isfinite(e), e <= threshold, False)
    out = np.full(c.shape, np.nan)
    for i, start in enumerate(c):
        stop = c[i + 1] if i + 1 < len(c) else len(e)
        for f in range(int(start), int(stop) - hold + 1):
            if good[f:f + hold].all():
                out[i] = f - start
                break
    return out

