"""Silhouettes to landmarks: the automatic training data of Heap (1998), §4.1 and §4.4.4.

"The image was thresholded and the hand outline extracted using a simple boundary-finding
algorithm. 100 landmarks were positioned at equal intervals around the boundary." Each frame
goes through

1. a grey (or colour-difference) channel in `[0, 1]`;
2. a binary mask: Otsu's threshold or a fixed one, then optional morphological opening
   (removes specks) and closing (fills pin-holes; off by default, as it would also close the
   narrow gaps between fingers that Chapter 5 is about);
3. the largest connected object's outer boundary (`cv2.findContours`, every boundary pixel);
4. sub-pixel refinement: each boundary pixel moves along the boundary normal to where the
   bilinearly interpolated image crosses the threshold;
5. `n_landmarks` points equally spaced by arc length, from a documented start point, in one
   direction (clockwise on screen, i.e. positive `geometry.signed_area` with y down).

**Start point and direction.** Every contour runs clockwise on screen, so contour normals
turned by -90° point outwards (as `geometry.contour_normals` expects).

- An object entering from one image edge (`entry="bottom"`, the default: a hand whose
  forearm is cut by the bottom of the frame) gives an *open* contour, as the IMM hands are:
  the boundary running along the entry edge (the cut) is dropped, and the contour runs from
  one end of the cut round the object to the other. Going clockwise on screen, it starts
  where the boundary leaves the entry edge: for `"bottom"` the left end of the cut, then up
  the left side, round the top, down to the right end of the cut (for `"top"` the right
  end, for `"left"` the top end, for `"right"` the bottom end). The two ends lie on the centre
  line of the edge's outermost pixel row or column (e.g. `y = H - 1`).
- An object not touching the border (`entry=None`) gives a *closed* contour starting where
  the ray from the object's centroid in direction `start_direction` (default straight down,
  `(0, 1)`) leaves the boundary for the last time (the outermost crossing); a shape whose
  centroid is outside it and whose ray misses it starts at the boundary point farthest along
  that direction. The point moves continuously with the shape unless the ray's outermost
  crossing changes branch. In a sequence, `follow_start=True` instead starts each frame at
  the boundary point nearest the previous good frame's start.

**Status per frame** (`STATUSES`): `"ok"` (landmarks valid); `"empty"` (no object of at least
`min_area` pixels, or, with Otsu's threshold, no two grey levels `OTSU_MIN_CONTRAST` apart);
`"cut"` (the object touches an image border other than the entry edge, touches the entry
edge in more than one place, or touches any border when `entry=None`); `"detached"` (`entry`
is an edge but the object does not reach it). Failed frames are kept in the result with
`valid = False` and NaN landmarks, never dropped.

OpenCV and NumPy, not jit-able: a few milliseconds a 320x240 frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import NamedTuple

import cv2
import equinox as eqx
import numpy as np

from .._validation import ArrayIn, check_positive_int

STATUSES = ("ok", "empty", "cut", "detached")
ENTRY_EDGES = ("bottom", "top", "left", "right")
CHANNELS = ("grey", "red_minus_green", "blue", "green", "red")
POLARITIES = ("bright", "dark")
OTSU_MIN_CONTRAST = 0.1
"""Otsu's method always splits a frame in two, even a plain or noisy empty one: when the two
classes' mean grey levels differ by less than this (in `[0, 1]` units) the frame has no
object (`"empty"`)."""

# Sub-pixel search along the normal, in pixels from the boundary pixel's centre (outwards
# positive): the threshold crossing of a boundary pixel lies within about (-0.5, 1) of it.
_OFFSETS = np.arange(-1.5, 2.0 + 1e-9, 0.25)
_TANGENT_SPAN = 2  # the tangent at chain point i is p[i+2] - p[i-2]


class Silhouette(NamedTuple):
    """One frame's silhouette boundary and landmarks.

    **Fields:**
    - `landmarks`: `(N, 2)` float64 `(x, y)` pixel coordinates (pixel `(col, row)` centred on
      integer `(x, y)`), equally spaced by arc length along `contour`; all NaN unless
      `status == "ok"`.
    - `contour`: `(M, 2)` float64 dense sub-pixel boundary the landmarks were placed on,
      from the start point in the landmarks' direction (open for an entering object: the cut
      is not part of it). For `"cut"` and `"detached"` frames the whole closed boundary (for
      inspection), unrotated; `(0, 2)` for `"empty"`.
    - `status`: one of `STATUSES`.
    - `closed`: whether the landmarks form a closed contour (`entry=None`) or an open one
      (`entry` an edge); failed frames say which they would have been.
    - `threshold`: the threshold used, in `[0, 1]` units of the channel (NaN when Otsu found
      no object).
    - `area`: the object's area in pixels (0 when empty).
    """

    landmarks: np.ndarray
    contour: np.ndarray
    status: str
    closed: bool
    threshold: float
    area: int


class Silhouettes(NamedTuple):
    """Landmarks from a sequence of frames, one row per frame, failed frames included.

    **Fields:**
    - `landmarks`: `(E, N, 2)` float32, NaN rows where `valid` is False.
    - `valid`: `(E,)` bool, `status == "ok"`.
    - `status`: `E` strings from `STATUSES`.
    - `frame_index`: `(E,)` int64, the index of each frame in the input (or in the video).
    - `contours`: `E` dense boundaries (`Silhouette.contour`).
    - `closed`: whether the landmarks are closed contours (`entry=None`) or open ones.

    `shapes` is the training set for `PDM.fit` / `HPDM.fit`: the valid rows only. The
    landmarks are *not* put into correspondence: they sit at equal arc-length intervals and
    so 'slide' round the boundary as its length changes, as in the thesis (§4.4.4).
    """

    landmarks: np.ndarray
    valid: np.ndarray
    status: tuple
    frame_index: np.ndarray
    contours: tuple
    closed: bool

    @property
    def shapes(self) -> np.ndarray:
        """`(E_ok, N, 2)` float32: the landmarks of the `"ok"` frames, in frame order."""
        return self.landmarks[self.valid]

    def counts(self) -> dict:
        """How many frames have each status (every status in `STATUSES`, zeros included)."""
        return {s: sum(1 for t in self.status if t == s) for s in STATUSES}


# ------------------------------------------------------------------------ channels, masks


def _check_choice(value, name: str, choices) -> None:
    if value not in choices:
        raise ValueError(f"{name}: expected one of {choices}, got {value!r}")


def to_channel(frame: ArrayIn, channel: str = "grey") -> np.ndarray:
    """The single channel a silhouette is thresholded in, as float32 in `[0, 1]`.

    **Arguments:**
    - `frame`: `(H, W)` grey or `(H, W, 3)` colour image, uint8 (0-255) or float in `[0, 1]`.
      Colour frames are taken as BGR, the order OpenCV reads them in.
    - `channel`: `"grey"` (OpenCV's BGR-to-grey weights; a grey frame is used as it is),
      `"red_minus_green"` (`(R - G) / 2 + 1/2`: skin against a green or grey background, as in
      the IMM photos), or one colour plane: `"blue"`, `"green"`, `"red"`.

    **Returns:** `(H, W)` float32 in `[0, 1]`.
    """
    _check_choice(channel, "channel", CHANNELS)
    arr = np.asarray(frame)
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[2] != 3):
        raise ValueError(
            f"frame: expected an (H, W) grey or (H, W, 3) BGR image, got shape {arr.shape}"
        )
    if arr.shape[0] < 2 or arr.shape[1] < 2:
        raise ValueError(f"frame: expected at least 2x2 pixels, got shape {arr.shape}")
    if arr.dtype == np.uint8:
        img = arr.astype(np.float32) * np.float32(1.0 / 255.0)
    elif np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.bool_):
        img = arr.astype(np.float32)
        if not np.all(np.isfinite(img)):
            raise ValueError("frame: expected finite values, got NaN or infinite pixels")
    else:
        raise ValueError(f"frame: expected uint8 or float pixels, got dtype {arr.dtype}")
    if img.ndim == 2:
        if channel != "grey":
            raise ValueError(f"channel: {channel!r} needs a colour (H, W, 3) frame, got grey")
        return np.ascontiguousarray(img)
    if channel == "grey":
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if channel == "red_minus_green":
        return np.clip(0.5 * (img[:, :, 2] - img[:, :, 1]) + 0.5, 0.0, 1.0)
    return np.ascontiguousarray(img[:, :, {"blue": 0, "green": 1, "red": 2}[channel]])


def _threshold_value(img: np.ndarray, threshold) -> float:
    """The threshold in `[0, 1]`; NaN when Otsu finds no two classes (see `OTSU_MIN_CONTRAST`)."""
    if isinstance(threshold, str):
        if threshold != "otsu":
            raise ValueError(f"threshold: expected 'otsu' or a number in (0, 1), got {threshold!r}")
        u8 = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
        t, _ = cv2.threshold(u8, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        above = u8 > t
        if above.all() or not above.any():
            return float("nan")
        contrast = (float(u8[above].mean()) - float(u8[~above].mean())) / 255.0
        if contrast < OTSU_MIN_CONTRAST:
            return float("nan")
        # cv2 keeps pixels > t; on the [0, 1] scale that is > (t + 1/2) / 255
        return float((t + 0.5) / 255.0)
    try:
        t = float(threshold)
    except (TypeError, ValueError):
        raise ValueError(
            f"threshold: expected 'otsu' or a number in (0, 1), got {threshold!r}"
        ) from None
    if not (0.0 < t < 1.0):
        raise ValueError(f"threshold: expected 'otsu' or a number in (0, 1), got {threshold!r}")
    return t


def _disc(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


class _Mask(NamedTuple):
    mask: np.ndarray  # uint8 (H, W), 1 on the largest object only
    threshold: float
    area: int
    centroid: np.ndarray  # (2,) float64 (x, y)


def _mask(img: np.ndarray, threshold, open_radius: int, close_radius: int,
          min_area: int) -> _Mask:
    t = _threshold_value(img, threshold)
    if np.isnan(t):
        return _Mask(np.zeros(img.shape, np.uint8), t, 0, np.full(2, np.nan))
    binary = (img > t).astype(np.uint8)
    if open_radius > 0:
        binary = cv2.morphologyEx(binary, cv2.MORPH_OPEN, _disc(open_radius))
    if close_radius > 0:
        binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, _disc(close_radius))
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if n <= 1:
        return _Mask(np.zeros_like(binary), t, 0, np.full(2, np.nan))
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = int(np.argmax(areas)) + 1
    area = int(stats[best, cv2.CC_STAT_AREA])
    if area < min_area:
        return _Mask(np.zeros_like(binary), t, 0, np.full(2, np.nan))
    return _Mask((labels == best).astype(np.uint8), t, area, centroids[best].astype(np.float64))


class _Options(eqx.Module):
    """The silhouette options and their defaults (the module docstring and `extract_silhouette`
    say what each does); the first six are `silhouette_mask`'s."""

    threshold: str | float = "otsu"
    channel: str = "grey"
    polarity: str = "bright"
    open_radius: int = 1
    close_radius: int = 0
    min_area: int = 100
    entry: str | None = "bottom"
    subpixel: bool = True
    start_direction: tuple | np.ndarray = (0.0, 1.0)  # a unit ndarray once checked


_OPTION_FIELDS = tuple(f.name for f in dataclasses.fields(_Options))
_MASK_OPTIONS = _OPTION_FIELDS[:6]


def _options(options: dict, allowed: tuple = _OPTION_FIELDS) -> _Options:
    """`options` over the defaults, checked: a ValueError naming an unknown keyword or a bad
    value."""
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise ValueError(f"{', '.join(unknown)}: unexpected keyword; expected one of "
                         f"{', '.join(allowed)}")
    o = dataclasses.replace(_Options(), **options)
    if o.entry is not None:
        _check_choice(o.entry, "entry", ENTRY_EDGES + (None,))
    _check_choice(o.channel, "channel", CHANNELS)
    _check_choice(o.polarity, "polarity", POLARITIES)
    if not isinstance(o.threshold, str):
        _threshold_value(np.zeros((1, 1), np.float32), o.threshold)  # validate the number
    elif o.threshold != "otsu":
        raise ValueError(f"threshold: expected 'otsu' or a number in (0, 1), got {o.threshold!r}")
    direction = np.asarray(o.start_direction, dtype=np.float64)
    if direction.shape != (2,) or not np.all(np.isfinite(direction)) or not direction.any():
        raise ValueError(
            f"start_direction: expected a non-zero finite (dx, dy), got {o.start_direction!r}"
        )
    return dataclasses.replace(
        o, open_radius=check_positive_int(o.open_radius, "open_radius", minimum=0),
        close_radius=check_positive_int(o.close_radius, "close_radius", minimum=0),
        min_area=check_positive_int(o.min_area, "min_area"), subpixel=bool(o.subpixel),
        start_direction=direction / np.linalg.norm(direction),
    )


def _channel_mask(frame, o: _Options) -> tuple[np.ndarray, _Mask, float]:
    """Steps 1-3: the channel (inverted for a dark object), the largest object's mask, and
    the threshold in the channel's own units."""
    img = to_channel(frame, o.channel)
    if o.polarity == "dark":
        img = 1.0 - img
    m = _mask(img, o.threshold, o.open_radius, o.close_radius, o.min_area)
    return img, m, (m.threshold if o.polarity == "bright" else 1.0 - m.threshold)


def silhouette_mask(frame: ArrayIn, threshold: str | float = "otsu",
                    **options) -> tuple[np.ndarray, float]:
    """The binary mask of the largest object in a frame (steps 1-3 of the module docstring).

    **Arguments:**
    - `frame`: `(H, W)` or `(H, W, 3)` BGR, uint8 or float in `[0, 1]` (see `to_channel`).
    - `threshold`: `"otsu"` (Otsu's method on the channel, default) or a fixed level in
      `(0, 1)`; the object is the pixels above it (below it for `polarity="dark"`).
    - `options`, keywords:
      - `channel`: see `to_channel` (default `"grey"`).
      - `polarity`: `"bright"` object on a dark background (default, as the thesis's hand on
        a black surface) or `"dark"`.
      - `open_radius`, `close_radius`: radii in pixels of the elliptical structuring
        elements of a morphological opening, then closing (0: none; defaults 1 and 0).
      - `min_area`: an object smaller than this many pixels counts as no object (default
        100).

    **Returns:** `(mask, threshold)`: `(H, W)` bool, True on the largest object only (all
    False when there is none), and the threshold used in the channel's `[0, 1]` units (NaN
    when Otsu's classes are under `OTSU_MIN_CONTRAST` apart: no object).
    """
    _, m, t = _channel_mask(frame, _options({"threshold": threshold, **options}, _MASK_OPTIONS))
    return m.mask.astype(bool), t


# ------------------------------------------------------------------------ contour geometry


def _signed_area(p: np.ndarray) -> float:
    # as geometry.signed_area: positive clockwise on screen (y down)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _normals(p: np.ndarray, closed: bool) -> np.ndarray:
    """Unit outward normals of a clockwise-on-screen chain: the tangent turned by -90°."""
    k = _TANGENT_SPAN
    if closed:
        t = np.roll(p, -k, axis=0) - np.roll(p, k, axis=0)
    else:
        idx = np.arange(len(p))
        t = p[np.minimum(idx + k, len(p) - 1)] - p[np.maximum(idx - k, 0)]
    n = np.stack([t[:, 1], -t[:, 0]], axis=-1)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    return np.where(length > 0, n / np.where(length > 0, length, 1.0), 0.0)


def _refine(img: np.ndarray, t: float, p: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Move each boundary pixel centre along its normal to the threshold crossing of the
    bilinearly interpolated image nearest half a pixel outwards (where a pixel-exact edge
    would be); points with no crossing within a pixel of that move half a pixel out."""
    d = _OFFSETS.astype(np.float32)
    xy = p[:, None, :] + d[None, :, None] * normals[:, None, :]
    mx = np.ascontiguousarray(xy[..., 0], dtype=np.float32)
    my = np.ascontiguousarray(xy[..., 1], dtype=np.float32)
    v = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) - t
    inside = v >= 0
    cross = inside[:, :-1] & ~inside[:, 1:]
    v0, v1 = v[:, :-1], v[:, 1:]
    frac = np.clip(v0 / np.where(cross, v0 - v1, 1.0), 0.0, 1.0)
    pos = d[:-1][None, :] + frac * (d[1] - d[0])
    score = np.where(cross, np.abs(pos - 0.5), np.inf)
    j = np.argmin(score, axis=1)
    rows = np.arange(len(p))
    ok = score[rows, j] <= 1.0
    offset = np.where(ok, pos[rows, j], 0.5)
    return p + offset[:, None] * normals


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Maximal cyclic runs of True: `(first, last)` index pairs (`last` may be < `first`
    when a run wraps round)."""
    n = len(flags)
    if flags.all():
        return [(0, n - 1)]
    if not flags.any():
        return []
    shift = int(np.argmin(flags))  # a False entry: start there so no run wraps
    f = np.roll(flags, -shift)
    d = np.diff(np.concatenate([[0], f.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return [(int((s + shift) % n), int((e + shift) % n)) for s, e in zip(starts, ends)]


def _edge_flags(chain: np.ndarray, shape: tuple[int, int]) -> dict:
    h, w = shape
    x, y = chain[:, 0], chain[:, 1]
    return {"bottom": y == h - 1, "top": y == 0, "left": x == 0, "right": x == w - 1}


def _resample(points: np.ndarray, n: int, closed: bool) -> np.ndarray:
    """NumPy twin of `geometry.resample_polyline` (no per-frame JAX dispatch)."""
    pts = np.concatenate([points, points[:1]]) if closed else points
    seg = np.linalg.norm(pts[1:] - pts[:-1], axis=-1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    denom = n if closed else max(n - 1, 1)
    targets = cum[-1] * np.arange(n) / denom
    idx = np.clip(np.searchsorted(cum, targets, side="right") - 1, 0, len(seg) - 1)
    frac = (targets - cum[idx]) / np.where(seg[idx] > 0, seg[idx], 1.0)
    frac = np.clip(frac, 0.0, 1.0)[:, None]
    out = pts[idx] * (1.0 - frac) + pts[idx + 1] * frac
    if not closed:
        out[-1] = points[-1]  # exactly, not to rounding
    return out


def _ray_start(contour: np.ndarray, origin: np.ndarray, direction: np.ndarray):
    """`(segment index, point)`: the outermost crossing of the ray `origin + s direction`,
    `s > 0`, with the closed polyline; else the vertex farthest along `direction`."""
    a = contour
    b = np.roll(contour, -1, axis=0)
    e = b - a
    w = a - origin
    denom = direction[0] * e[:, 1] - direction[1] * e[:, 0]
    safe = np.where(np.abs(denom) > 1e-12, denom, 1.0)
    s = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / safe
    u = (w[:, 0] * direction[1] - w[:, 1] * direction[0]) / safe
    hit = (np.abs(denom) > 1e-12) & (s > 0) & (u >= 0) & (u < 1)
    if hit.any():
        i = int(np.argmax(np.where(hit, s, -np.inf)))
        return i, origin + s[i] * direction
    i = int(np.argmax(contour @ direction))
    return i, contour[i].copy()


def _nearest_on_polyline(contour: np.ndarray, q: np.ndarray):
    """`(segment index, point)`: the nearest point to `q` on the closed polyline."""
    a = contour
    e = np.roll(contour, -1, axis=0) - a
    ee = np.sum(e * e, axis=1)
    u = np.clip(np.sum((q - a) * e, axis=1) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
    proj = a + u[:, None] * e
    i = int(np.argmin(np.sum((proj - q) ** 2, axis=1)))
    return i, proj[i]


def _start_at(contour: np.ndarray, i: int, point: np.ndarray) -> np.ndarray:
    """The closed polyline re-started at `point`, which lies on segment `i`."""
    rolled = np.roll(contour, -(i + 1), axis=0)
    return np.concatenate([point[None, :], rolled])


# ------------------------------------------------------------------------ extraction


def _failed(n: int, status: str, t: float, area: int, contour=None, closed=True):
    contour = np.zeros((0, 2)) if contour is None else contour
    return Silhouette(np.full((n, 2), np.nan), contour, status, closed, t, area)


def _extract(frame, n_landmarks: int, o: _Options, previous_start=None) -> Silhouette:
    img, m, t_out = _channel_mask(frame, o)
    closed = o.entry is None
    if m.area == 0:
        return _failed(n_landmarks, "empty", t_out, 0, closed=closed)
    found, _ = cv2.findContours(m.mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    chain = max(found, key=len).reshape(-1, 2).astype(np.float64)
    if _signed_area(chain) < 0:
        chain = chain[::-1].copy()
    flags = _edge_flags(chain, img.shape)
    entry = o.entry
    others = np.zeros(len(chain), bool)
    for edge, f in flags.items():
        if edge != entry:
            others |= f

    def refined(points, is_closed):
        if not o.subpixel or len(points) < 3:
            return points
        return _refine(img, m.threshold, points, _normals(points, is_closed))

    if others.any():
        return _failed(n_landmarks, "cut", t_out, m.area, refined(chain, True), closed)
    if entry is None:
        contour = refined(chain, True)
        if previous_start is not None:
            i, p = _nearest_on_polyline(contour, previous_start)
        else:
            i, p = _ray_start(contour, m.centroid, o.start_direction)
        contour = _start_at(contour, i, p)
        lm = _resample(contour, n_landmarks, closed=True)
        return Silhouette(lm, contour, "ok", True, t_out, m.area)
    runs = _runs(flags[entry])
    if not runs:
        return _failed(n_landmarks, "detached", t_out, m.area, refined(chain, True), False)
    if len(runs) > 1:
        return _failed(n_landmarks, "cut", t_out, m.area, refined(chain, True), False)
    first, last = runs[0]
    # clockwise on screen the chain runs along the cut from `first` to `last`; the open
    # contour leaves the edge at `last` and comes back at `first`
    n_chain = len(chain)
    order = (last + np.arange((first - last) % n_chain + 1)) % n_chain
    points = chain[order]
    if len(points) < 3:
        return _failed(n_landmarks, "detached", t_out, m.area, refined(chain, True), False)
    if o.subpixel:
        normals = _normals(points, False)
        # the two ends sit on the edge row/column: move them along it, outwards
        along = np.array([1.0, 0.0]) if entry in ("top", "bottom") else np.array([0.0, 1.0])
        for end in (0, -1):
            s = np.sign(normals[end] @ along) or (1.0 if end else -1.0)
            normals[end] = s * along
        points = _refine(img, m.threshold, points, normals)
    lm = _resample(points, n_landmarks, closed=False)
    return Silhouette(lm, points, "ok", False, t_out, m.area)


def extract_silhouette(frame: ArrayIn, n_landmarks: int = 100, **options) -> Silhouette:
    """Landmarks on the boundary of the largest object in one frame (Heap 1998, §4.1).

    See the module docstring for the steps, the start point, the direction and the status.

    **Arguments:**
    - `frame`: `(H, W)` grey or `(H, W, 3)` BGR image, uint8 or float in `[0, 1]`.
    - `n_landmarks`: how many landmarks (default 100, the thesis's).
    - `options`, keywords:
      - `entry`: the image edge the object enters from (`"bottom"`, the default, `"top"`,
        `"left"`, `"right"`): an open contour with the cut left out; or `None`: a free
        object, closed contour.
      - `threshold` (default `"otsu"`), `channel` (`"grey"`), `polarity` (`"bright"`),
        `open_radius` (1), `close_radius` (0), `min_area` (100): as `silhouette_mask`.
      - `subpixel`: refine the boundary to the threshold crossing (default True); False
        keeps the boundary pixels' centres.
      - `start_direction`: `(dx, dy)` of the ray that picks a closed contour's start
        (default `(0, 1)`, straight down).

    **Returns:** a `Silhouette`.
    """
    n_landmarks = check_positive_int(n_landmarks, "n_landmarks", minimum=3)
    return _extract(frame, n_landmarks, _options(options))


def extract_silhouettes(
    frames: Iterable,
    n_landmarks: int = 100,
    *,
    follow_start: bool = False,
    progress: bool = False,
    **options,
) -> Silhouettes:
    """`extract_silhouette` over a sequence: the automatic training data of §4.4.4.

    **Arguments:**
    - `frames`: a `(E, H, W)` / `(E, H, W, 3)` array or any iterable of frames (e.g.
      `image.iter_frames(path)`), read once, in order.
    - `n_landmarks`, `options`: as `extract_silhouette`.
    - `follow_start`: for closed contours (`entry=None`), start each frame at the boundary
      point nearest the previous `"ok"` frame's start instead of the ray rule (so the start
      cannot jump to another branch of the ray).
    - `progress`: show a tqdm progress bar.

    **Returns:** a `Silhouettes` with one row per frame; `frame_index` counts from 0.

    **Raises:** `ValueError` when `frames` holds no frame.
    """
    n_landmarks = check_positive_int(n_landmarks, "n_landmarks", minimum=3)
    o = _options(options)
    if progress:
        from tqdm.auto import tqdm

        total = len(frames) if hasattr(frames, "__len__") else None
        frames = tqdm(frames, total=total, desc="silhouettes", unit="frame")
    follow = follow_start and o.entry is None
    results = []
    previous = None
    for frame in frames:
        s = _extract(frame, n_landmarks, o, previous if follow else None)
        if s.status == "ok":
            previous = s.landmarks[0]
        results.append(s)
    if not results:
        raise ValueError("frames: expected at least one frame, got none")
    landmarks = np.stack([r.landmarks for r in results]).astype(np.float32)
    status = tuple(r.status for r in results)
    return Silhouettes(
        landmarks=landmarks,
        valid=np.array([s == "ok" for s in status]),
        status=status,
        frame_index=np.arange(len(results), dtype=np.int64),
        contours=tuple(r.contour for r in results),
        closed=o.entry is None,
    )


def _polyline_segments(contour, points, closed: bool):
    """Checked `points` `(K, 2)` and the polyline's segments: starts `a` and vectors `e`."""
    c = np.asarray(contour, dtype=np.float64)
    q = np.asarray(points, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or len(c) < 2:
        raise ValueError(f"contour: expected an (M, 2) polyline, M >= 2, got shape {c.shape}")
    if q.ndim != 2 or q.shape[1] != 2:
        raise ValueError(f"points: expected shape (K, 2), got {q.shape}")
    if closed:
        c = np.concatenate([c, c[:1]])
    return q, c[:-1], c[1:] - c[:-1]


def arc_length_positions(contour: ArrayIn, points: ArrayIn, closed: bool = False) -> np.ndarray:
    """The arc-length position along a polyline of each point's nearest point on it.

    For checking landmark spacing (and for measuring how landmarks 'slide'): with
    equally spaced landmarks the differences of the returned positions are all equal.

    **Arguments:**
    - `contour`: `(M, 2)` polyline; `closed` adds the segment from its last vertex back.
    - `points`: `(K, 2)` points.

    **Returns:** `(K,)` float64 distances from the polyline's first vertex.
    """
    q, a, e = _polyline_segments(contour, points, closed)
    seg = np.linalg.norm(e, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    ee = np.where(seg > 0, seg**2, 1.0)
    u = np.clip(np.einsum("kmd,md->km", q[:, None, :] - a[None], e) / ee, 0.0, 1.0)
    proj = a[None] + u[..., None] * e[None]
    i = np.argmin(np.sum((proj - q[:, None, :]) ** 2, axis=-1), axis=1)
    rows = np.arange(len(q))
    return cum[i] + u[rows, i] * seg[i]


def distance_to_polyline(points: ArrayIn, contour: ArrayIn, closed: bool = True) -> np.ndarray:
    """The distance from each point to a polyline (closed by default): `(K,)` float64."""
    q, a, e = _polyline_segments(contour, points, closed)
    ee = np.sum(e * e, axis=1)
    ee = np.where(ee > 0, ee, 1.0)
    out = np.empty(len(q))
    for s in range(0, len(q), 256):  # bounded memory for long polylines
        qs = q[s:s + 256]
        u = np.clip(np.einsum("kmd,md->km", qs[:, None, :] - a[None], e) / ee, 0.0, 1.0)
        proj = a[None] + u[..., None] * e[None]
        out[s:s + 256] = np.sqrt(np.min(np.sum((proj - qs[:, None, :]) ** 2, axis=-1), axis=1))
    return out
