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
    # x and y apart: a reduction over a trailing axis of 2 is slow in NumPy
    abx, aby = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    apx = points[:, 0, None] - a[None, :, 0]
    apy = points[:, 1, None] - a[None, :, 1]
    den = abx * abx + aby * aby
    t = xp.clip((apx * abx + apy * aby) / xp.where(den > 0, den, 1.0), 0.0, 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    return xp.sqrt(xp.min(dx * dx + dy * dy, axis=1))


def _nearest_on_polyline(points: np.ndarray, polyline: np.ndarray, closed: bool) -> np.ndarray:
    """`point_to_polyline` for NumPy inputs, exact but pruned, so a dense outline of
    thousands of points costs about a millisecond instead of `M x K` segment projections.

    The segments are cut into blocks of about `√K` consecutive ones, each bounded by a
    circle (centre `c`, radius `r`: every point of its segments lies within `r` of `c`). A
    point's distance to a block is at least `|p - c| - r` and its distance to the polyline
    at most `min over blocks of |p - c| + r`, so only blocks whose lower bound does not
    exceed that upper bound are measured, segment by segment."""
    p = np.asarray(points, np.float64)
    v = np.asarray(polyline, np.float64)
    if len(v) < 256:  # few segments: measure them all
        return point_to_polyline(p, v, closed)
    a = v if closed else v[:-1]
    b = np.roll(v, -1, axis=0) if closed else v[1:]
    n_seg = len(a)
    size = max(4, int(np.ceil(np.sqrt(n_seg))))
    n_blk = -(-n_seg // size)
    idx = np.minimum(np.arange(n_blk * size), n_seg - 1).reshape(n_blk, size)
    ex = np.concatenate([a[idx, 0], b[idx, 0]], axis=1)  # (n_blk, 2 size) endpoints
    ey = np.concatenate([a[idx, 1], b[idx, 1]], axis=1)
    cx, cy = ex.mean(axis=1), ey.mean(axis=1)
    radius = np.sqrt((ex - cx[:, None]) ** 2 + (ey - cy[:, None]) ** 2).max(axis=1)
    dc = np.sqrt((p[:, 0, None] - cx[None]) ** 2 + (p[:, 1, None] - cy[None]) ** 2)
    upper = (dc + radius).min(axis=1)
    rows, blocks = np.nonzero(dc - radius <= upper[:, None] + 1e-9)
    seg = idx[blocks]  # (pairs, size)
    ax, ay = a[seg, 0], a[seg, 1]
    abx, aby = b[seg, 0] - ax, b[seg, 1] - ay
    apx, apy = p[rows, 0, None] - ax, p[rows, 1, None] - ay
    den = abx * abx + aby * aby
    t = np.clip((apx * abx + apy * aby) / np.where(den > 0, den, 1.0), 0.0, 1.0)
    dx, dy = apx - t * abx, apy - t * aby
    dist = np.sqrt((dx * dx + dy * dy).min(axis=1))
    out = np.full(len(p), np.inf)
    np.minimum.at(out, rows, dist)
    return out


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
      forearm cut below the image) are left out of the outline-to-shape half, and no
      point is put across the gap they leave.

    The outline-to-shape half samples the outline every 0.5 px of arc length, so it averages
    over the boundary by length however densely the outline was given.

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
    runs = [np.concatenate([outline, outline[:1]]) if outline_closed else outline]
    if height is not None:
        check_positive_float(height, "height")
        keep = outline[:, 1] <= height - 1
        if keep.any() and not keep.all():
            runs = _inside_runs(outline, keep, outline_closed)
    dense = _densify(outline, outline_closed)
    forward = _nearest_on_polyline(shape, dense, outline_closed)
    backward = _nearest_on_polyline(
        np.concatenate([_by_length(r) for r in runs]), shape, closed)
    return float(0.5 * (np.mean(forward) + np.mean(backward)))


def _inside_runs(outline: np.ndarray, keep: np.ndarray, closed: bool) -> list[np.ndarray]:
    """The pieces of `outline` whose points are kept, each a run of consecutive points (a
    closed outline's last and first runs joined): the gap where it leaves the frame is not
    boundary, so no point is placed across it."""
    idx = np.flatnonzero(keep)
    breaks = np.flatnonzero(np.diff(idx) != 1) + 1
    pieces = np.split(idx, breaks)
    if closed and len(pieces) > 1 and pieces[0][0] == 0 and pieces[-1][-1] == len(keep) - 1:
        pieces = [np.concatenate([pieces[-1], pieces[0]])] + pieces[1:-1]
    return [outline[p] for p in pieces]


def _by_length(points: np.ndarray, step: float = 0.5) -> np.ndarray:
    """Points `step` px apart by arc length along an open polyline, its ends included (the
    outline-to-shape half of the distance then averages over the boundary by length,
    however densely the outline was given)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return points[:1].astype(np.float32)
    q = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.stack([np.interp(q, s, points[:, 0]), np.interp(q, s, points[:, 1])], 1
                    ).astype(np.float32)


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



def contour_errors(shapes: ArrayIn, outlines, *, closed: bool = False,
                   outline_closed: bool = True, height: float | None = None) -> np.ndarray:
    """Per-frame `contour_distance` of tracked shapes `(T, N, 2)` to `T` true outlines (NaN
    where a frame's shape is not finite). Returns `(T,)` float64."""
    shapes = np.asarray(shapes, np.float32)
    if shapes.ndim != 3 or shapes.shape[1] < 2 or shapes.shape[2] != 2:
        raise ValueError(f"shapes: expected (T, N, 2) tracked shapes with N >= 2, got shape "
                         f"{shapes.shape}")
    if len(outlines) != shapes.shape[0]:
        raise ValueError(f"outlines: expected one outline per tracked frame "
                         f"({shapes.shape[0]}), got {len(outlines)}")
    return np.array([contour_distance(s, c, closed=closed, outline_closed=outline_closed,
                                      height=height)
                     for s, c in zip(shapes, outlines)], np.float64)


def tracking_summary(errors: ArrayIn, fitness: ArrayIn, changes: ArrayIn, threshold: float
                     ) -> dict:
    """A tracked sequence's numbers as a JSON-ready dict: median and mean error, the
    fraction tracked within `threshold` (`tracked_fraction`), the mean fitness, and per
    sudden change at `changes` the frames to recover (`recovery_frames`; None: not
    recovered), the fraction recovered and the median recovery."""
    e = np.asarray(errors, np.float64)
    rec = recovery_frames(e, changes, threshold)
    finite = np.isfinite(e).any()
    return {"median_error_px": float(np.nanmedian(e)) if finite else None,
            "mean_error_px": float(np.nanmean(e)) if finite else None,
            "tracked_fraction": tracked_fraction(e, threshold),
            "mean_fitness": float(np.nanmean(np.asarray(fitness, np.float64))),
            "recovery_frames": [None if np.isnan(r) else int(r) for r in rec],
            "recovered_fraction": float(np.mean(np.isfinite(rec))) if len(rec) else None,
            "median_recovery_frames": float(np.nanmedian(rec)) if np.isfinite(rec).any()
            else None}
