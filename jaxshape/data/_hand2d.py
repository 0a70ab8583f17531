"""An articulated 2D hand: silhouettes with ground truth for the automatic training data of
Heap (1998), §4.1, §4.4.4 and §5.1-5.4 (Figs 4.1, 4.20, 5.1).

**Geometry.** A palm (a rounded box: width, height, thickness), four fingers of three
segments (proximal, middle, distal) and a thumb of two, each segment a capsule (a
sphere-swept line: its projection is exactly a 2D stadium), and a forearm that runs off the
bottom of the image. Hand frame: origin at the wrist's centre, `x` across the palm (thumb on
the `-x` side, so on the image's left in the default pose), `y` along the fingers, `z`
towards the camera (the palm faces the camera). Joint angles, in radians:

- `abduction (4,)`: each finger's spread in the palm plane (index, middle, ring, little),
  positive towards the little-finger side. With all zero, neighbouring fingers overlap by
  `HandGeometry.finger_overlap` px, so no background shows between them: spreading them
  opens the webs, closing them makes the webs vanish (Fig 5.1, top row).
- `flexion (4, 3)`: bending at the three joints of each finger, towards the camera; seen
  from the front a bent finger is foreshortened, a fist shows only the knuckles.
- `thumb (3,)`: the thumb's spread from the palm's side in the palm plane, then the bending
  at its two joints towards the palm's centre ("thumb in" lies along or across the palm).
- `yaw`: the hand turning about its long axis; at 90° it is seen side-on and narrows to the
  palm's thickness, all fingers in one outline (Fig 5.1, bottom row).
- `rotation`, `scale`, `x`, `y`: the in-plane pose, the wrist's image position in pixels.

The 3D points are rotated by `yaw`, projected orthographically, then placed by the in-plane
pose. Only the silhouette is drawn: every part has the same grey level.

**Rendering.** The parts are filled as convex polygons (`cv2.fillConvexPoly`, 4 fraction bits)
on an 8x supersampled canvas covering the hand, then box-averaged (`cv2.INTER_AREA`) into the
frame, which gives anti-aliased edges; then optional blur, noise, clutter behind the hand
(randomness from the `jax.random` key only).
Frames are **uint8** `(H, W)` (background 20, hand 217 by default: a bright hand on a dark
surface, as the thesis's camera saw it), default size 320x240.

**Ground truth.** The outline of the union of all parts is traced (`cv2.findContours`) on the
same supersampled mask, which extends 8 px below the image so the forearm is not cut there:
a closed dense polygon in float image pixels (clockwise on screen), accurate to about
1/16 px; the part below the image (and the straight cut 8 px beyond it) is never near the
visible boundary.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from .._validation import check_positive_int, numpy_generator
from ..image.internal import (
    CanvasStyle,
    blur_and_noise,
    canvas_style,
    check_intensity,
    check_size,
)

_SUPERSAMPLE = 8
_SHIFT = 4
_BELOW = 8.0  # the canvas (and the ground-truth outline) reach this far below the image
_CAP_STEPS = 12  # polygon vertices per half circle of a capsule end


class HandGeometry(NamedTuple):
    """Sizes of the hand in pixels at scale 1 (a 320x240 frame).

    **Fields:**
    - `palm_width`, `palm_height`, `palm_thickness`, `palm_corner`: the palm box and the
      radius its corners are rounded with.
    - `finger_lengths`: `(4, 3)` segment lengths, index to little, base to tip.
    - `finger_widths`: `(4,)` finger diameters at the base (segments taper by 6% each).
    - `finger_overlap`: how far neighbouring fingers overlap at zero abduction (px).
    - `finger_rise`: `(4,)` how far each finger's base sits above the palm's top corners.
    - `thumb_lengths`: `(2,)`; `thumb_width`; `thumb_base`: `(x, y)` of its base; `thumb_tilt`:
      how far (radians) the thumb's plane leans out of the palm plane towards the camera.
    - `forearm_width`, `forearm_thickness`.
    """

    palm_width: float = 72.0
    palm_height: float = 64.0
    palm_thickness: float = 26.0
    palm_corner: float = 9.0
    finger_lengths: tuple = ((30.0, 19.0, 15.0), (33.0, 21.0, 16.0), (31.0, 20.0, 15.0),
                             (25.0, 16.0, 13.0))
    finger_widths: tuple = (16.0, 16.5, 15.5, 13.5)
    finger_overlap: float = 1.0
    finger_rise: tuple = (0.0, 2.0, 0.0, -6.0)
    thumb_lengths: tuple = (30.0, 24.0)
    thumb_width: float = 17.0
    thumb_base: tuple = (-27.0, 22.0)
    thumb_tilt: float = 0.7
    forearm_width: float = 58.0
    forearm_thickness: float = 30.0


class HandPose(NamedTuple):
    """The hand's joint angles (radians) and in-plane pose (see the module docstring).

    `HandPose.from_vector(p.to_vector())` round-trips through a flat float64 vector of
    `POSE_SIZE` entries, the form gesture scripts interpolate.
    """

    abduction: tuple = (0.0, 0.0, 0.0, 0.0)
    flexion: tuple = ((0.0,) * 3,) * 4
    thumb: tuple = (0.2, 0.0, 0.0)
    yaw: float = 0.0
    rotation: float = 0.0
    scale: float = 1.0
    x: float = 165.0
    y: float = 218.0

    def to_vector(self) -> np.ndarray:
        return np.concatenate([
            np.asarray(self.abduction, np.float64).reshape(4),
            np.asarray(self.flexion, np.float64).reshape(12),
            np.asarray(self.thumb, np.float64).reshape(3),
            np.array([self.yaw, self.rotation, self.scale, self.x, self.y], np.float64),
        ])

    @classmethod
    def from_vector(cls, v) -> HandPose:
        v = np.asarray(v, np.float64)
        if v.shape != (POSE_SIZE,):
            raise ValueError(f"v: expected a pose vector of shape ({POSE_SIZE},), got {v.shape}")
        return cls(tuple(v[0:4]), tuple(map(tuple, v[4:16].reshape(4, 3))), tuple(v[16:19]),
                   float(v[19]), float(v[20]), float(v[21]), float(v[22]), float(v[23]))


POSE_SIZE = 24


class HandFrame(NamedTuple):
    """One rendered hand.

    **Fields:**
    - `image`: `(H, W)` uint8 frame.
    - `contour`: `(M, 2)` float64 ground-truth outline of the hand and forearm (closed,
      clockwise on screen, image pixels; the forearm is cut 8 px below the image).
    - `tips`: `(5, 2)` float64 image positions of the fingertips (index, middle, ring, little,
      thumb), the far ends of the distal segments' axes.
    """

    image: np.ndarray
    contour: np.ndarray
    tips: np.ndarray


class _Part(NamedTuple):
    a: np.ndarray  # (3,) start of the axis
    b: np.ndarray  # (3,) end
    radius: float


def _finger_parts(g: HandGeometry, pose: HandPose) -> tuple[list[_Part], list[np.ndarray]]:
    widths = np.asarray(g.finger_widths, np.float64)
    lengths = np.asarray(g.finger_lengths, np.float64)
    # base centres: neighbours `overlap` px closer than touching, the set centred on the palm
    gaps = 0.5 * (widths[:-1] + widths[1:]) - g.finger_overlap
    centres = np.concatenate([[0.0], np.cumsum(gaps)])
    centres = centres - 0.5 * (centres[0] + centres[-1]) + 1.0
    corner_y = g.palm_height - g.palm_corner
    parts, tips = [], []
    flexion = np.asarray(pose.flexion, np.float64).reshape(4, 3)
    for i in range(4):
        r = 0.5 * widths[i]
        base = np.array([centres[i], corner_y + g.finger_rise[i] + 0.3 * g.palm_corner, 0.0])
        a = pose.abduction[i]
        e = np.array([np.sin(a), np.cos(a), 0.0])
        z = np.array([0.0, 0.0, 1.0])
        phi, p = 0.0, base
        for k in range(3):
            phi += flexion[i, k]
            q = p + lengths[i, k] * (np.cos(phi) * e + np.sin(phi) * z)
            parts.append(_Part(p, q, r * 0.94**k))
            p = q
        tips.append(p)
    # thumb: spread `tau` from the palm's side (pointing up), leaning out of the palm plane
    tau, f1, f2 = pose.thumb
    up = np.array([-np.sin(tau), np.cos(tau), 0.0])
    inward = np.array([np.cos(tau), np.sin(tau), 0.0])
    tilt = g.thumb_tilt
    up = np.cos(tilt) * up + np.sin(tilt) * np.array([0.0, 0.0, 1.0])
    p = np.array([g.thumb_base[0], g.thumb_base[1], 0.0])
    phi = 0.0
    for k, flex in enumerate((f1, f2)):
        phi += flex
        q = p + g.thumb_lengths[k] * (np.cos(phi) * up + np.sin(phi) * inward)
        parts.append(_Part(p, q, 0.5 * g.thumb_width * 0.92**k))
        p = q
    tips.append(p)
    return parts, tips


class _Projector(NamedTuple):
    yaw: float
    rotation: float
    scale: float
    origin: np.ndarray

    def __call__(self, p3: np.ndarray) -> np.ndarray:
        p3 = np.atleast_2d(p3)
        cy, sy = np.cos(self.yaw), np.sin(self.yaw)
        u = p3[:, 0] * cy + p3[:, 2] * sy  # yaw about the hand's long axis, then drop z
        v = -p3[:, 1]  # image y points down
        cr, sr = np.cos(self.rotation), np.sin(self.rotation)
        x = cr * u - sr * v
        y = sr * u + cr * v
        return self.origin + self.scale * np.stack([x, y], axis=-1)


def _capsule(a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    d = b - a
    length = float(np.hypot(*d))
    ang = np.arctan2(d[1], d[0]) if length > 1e-9 else 0.0
    t = np.linspace(-np.pi / 2, np.pi / 2, _CAP_STEPS + 1)
    cap_b = b + r * np.stack([np.cos(ang + t), np.sin(ang + t)], -1)
    cap_a = a + r * np.stack([np.cos(ang + np.pi + t), np.sin(ang + np.pi + t)], -1)
    return np.concatenate([cap_b, cap_a])


def _palm(g: HandGeometry, proj: _Projector) -> np.ndarray:
    # a sphere-swept box: the corner radius is taken off all three sides first
    c = min(g.palm_corner, 0.5 * g.palm_thickness)
    hw, ht = 0.5 * g.palm_width - c, 0.5 * g.palm_thickness - c
    corners = np.array([[sx * hw, y, sz * ht] for sx in (-1, 1) for y in (c, g.palm_height - c)
                        for sz in (-1, 1)])
    p = proj(corners)
    t = np.linspace(0, 2 * np.pi, 4 * _CAP_STEPS, endpoint=False)
    ring = proj.scale * c * np.stack([np.cos(t), np.sin(t)], -1)
    pts = (p[:, None, :] + ring[None]).reshape(-1, 2)
    return cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)


def _forearm(g: HandGeometry, pose: HandPose, proj: _Projector, y_max: float) -> np.ndarray:
    half = 0.5 * (g.forearm_width * abs(np.cos(pose.yaw))
                  + g.forearm_thickness * abs(np.sin(pose.yaw)))
    flat = proj._replace(yaw=0.0)  # the width above is already the projected one
    top_l, top_r = flat(np.array([[-half, 10.0, 0.0], [half, 10.0, 0.0]]))
    # the forearm points along the hand's "down" axis in the image
    down = proj(np.array([[0.0, -1.0, 0.0]]))[0] - proj(np.array([[0.0, 0.0, 0.0]]))[0]
    down = down / np.hypot(*down)
    if down[1] < 0.2:
        raise ValueError(
            f"pose.rotation: the forearm must run down out of the image, got rotation "
            f"{pose.rotation:.2f} rad (|rotation| < 1.3 rad needed)"
        )
    ends = []
    for top in (top_r, top_l):
        s = (y_max - top[1]) / down[1]
        ends.append(top + max(s, 1.0) * down)
    return np.array([top_l, top_r, ends[0], ends[1]])


def hand_polygons(pose: HandPose, geometry: HandGeometry | None = None,
                  size: tuple[int, int] = (240, 320)) -> tuple[list, np.ndarray]:
    """The hand's convex parts in image pixels: `(polygons, tips)`, a list of `(K, 2)`
    float64 convex polygons (forearm, palm, 14 capsules) and the `(5, 2)` fingertips."""
    geometry = HandGeometry() if geometry is None else geometry
    proj = _Projector(float(pose.yaw), float(pose.rotation), float(pose.scale),
                      np.array([pose.x, pose.y], np.float64))
    parts, tips = _finger_parts(geometry, pose)
    polys = [_forearm(geometry, pose, proj, size[0] - 1 + _BELOW), _palm(geometry, proj)]
    for part in parts:
        a, b = proj(np.stack([part.a, part.b]))
        polys.append(_capsule(a, b, proj.scale * part.radius))
    return polys, proj(np.stack(tips))


_CLUTTER_CONTRAST = 0.4  # how far clutter's grey levels reach from background to hand
_HAND_STYLE = CanvasStyle(background=0.08, foreground=0.85, blur=0.7)  # render_hand's defaults


def clutter_backdrop(key, size: tuple[int, int], count: int, *, background: float = 0.08,
                     level: float = 0.39) -> np.ndarray:
    """A plain surface of grey level `background` with `count` random straight lines (1-3 px)
    and filled ellipses of grey levels between `background` and `level`, anti-aliased:
    `(H, W)` float32. `key`: a `jax.random` key (same key, same surface)."""
    rng = numpy_generator(key)
    size = check_size(size)
    count = check_positive_int(count, "count", minimum=0)
    return _backdrop(rng, size, count, check_intensity(background, "background"),
                     check_intensity(level, "level"))


def _backdrop(rng: np.random.Generator, size: tuple[int, int], count: int, background: float,
              level: float) -> np.ndarray:
    image = np.full(size, background, np.float32)
    _clutter(rng, image, count, background, level)
    return image


def _clutter(rng: np.random.Generator, image: np.ndarray, count: int, low: float,
             high: float) -> None:
    h, w = image.shape
    for _ in range(count):
        value = float(rng.uniform(low, high))
        if rng.uniform() < 0.5:
            p = rng.uniform([0, 0], [w, h], size=(2, 2))
            cv2.line(image, tuple(int(round(c * 16)) for c in p[0]),
                     tuple(int(round(c * 16)) for c in p[1]), value,
                     thickness=int(rng.integers(1, 4)), lineType=cv2.LINE_AA, shift=4)
        else:
            centre = tuple(int(round(c * 16)) for c in rng.uniform([0, 0], [w, h]))
            axes = tuple(int(round(c * 16)) for c in rng.uniform(3, 0.12 * w, size=2))
            cv2.ellipse(image, centre, axes, float(rng.uniform(0, 180)), 0, 360, value, -1,
                        lineType=cv2.LINE_AA, shift=4)


def _clutter_level(style: CanvasStyle, contrast: float) -> float:
    return style.background + contrast * (style.foreground - style.background)


def render_hand(
    key,
    pose: HandPose,
    geometry: HandGeometry | None = None,
    size: tuple[int, int] = (240, 320),
    *,
    clutter_contrast: float = _CLUTTER_CONTRAST,
    backdrop: np.ndarray | None = None,
    **style,
) -> HandFrame:
    """Render one hand silhouette with its ground-truth outline (see the module docstring).

    **Arguments:**
    - `key`: a `jax.random` key for the noise and the clutter (same key, same frame).
    - `pose`: a `HandPose`; `geometry`: a `HandGeometry`.
    - `size`: `(height, width)` of the frame.
    - `clutter_contrast`: how far the clutter's grey levels reach from background to hand
      (so a threshold half-way still separates the hand).
    - `backdrop`: an `(H, W)` float32 surface in `[0, 1]` to draw on instead (e.g. one
      `clutter_backdrop` shared by every frame of a sequence); `background` and `clutter`
      are then not used.
    - `style`: the rendering keywords of `jaxshape.image.render_shape` with the hand's
      defaults: `background` (0.08) and `foreground` (0.85), the grey levels in `[0, 1]` of
      the surface and the hand; `blur` (0.7), the s.d. in pixels of a Gaussian blur (camera
      focus; 0: none); `noise` (0.0), the s.d. of additive Gaussian noise in `[0, 1]` grey
      units; `clutter` (0), how many random lines and ellipses are drawn on the surface,
      behind the hand.

    **Returns:** a `HandFrame` (uint8 image, ground-truth contour, fingertips).
    """
    rng = numpy_generator(key)
    style = canvas_style(style, _HAND_STYLE)
    size = check_size(size, minimum=16)
    level = _clutter_level(style, check_intensity(clutter_contrast, "clutter_contrast"))
    return _draw_hand(rng, pose, geometry, size, style, level, backdrop)


def _draw_hand(rng: np.random.Generator, pose: HandPose, geometry: HandGeometry | None,
               size: tuple[int, int], style: CanvasStyle, clutter_level: float,
               backdrop: np.ndarray | None) -> HandFrame:
    """`render_hand` with checked arguments and a NumPy generator (a sequence's frames share
    one)."""
    geometry = HandGeometry() if geometry is None else geometry
    height, width = size
    if not float(pose.scale) > 0:
        raise ValueError(f"pose.scale: expected a positive scale, got {pose.scale!r}")

    polys, tips = hand_polygons(pose, geometry, (height, width))
    allp = np.concatenate(polys)
    s = _SUPERSAMPLE
    c0, r0 = int(np.floor(allp[:, 0].min())) - 2, int(np.floor(allp[:, 1].min())) - 2
    c1 = int(np.ceil(allp[:, 0].max())) + 3
    r1 = height + int(_BELOW) + 2  # the forearm polygon ends at y = height - 1 + _BELOW
    canvas = np.zeros(((r1 - r0) * s, (c1 - c0) * s), np.uint8)
    offset = np.array([c0, r0], np.float64)
    for p in polys:
        # output pixel (col, row) is centred on integer (x, y); supersampled pixel j is
        # centred on (j + 1/2) / s - 1/2 in output pixels
        hi = ((p - offset) + 0.5) * s - 0.5
        cv2.fillConvexPoly(canvas, np.round(hi * (1 << _SHIFT)).astype(np.int32), 255,
                           lineType=cv2.LINE_8, shift=_SHIFT)
    found, _ = cv2.findContours(canvas, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    chain = max(found, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
    contour = (chain + 0.5) / s - 0.5 + offset
    x, y = contour[:, 0], contour[:, 1]
    if 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
        contour = contour[::-1].copy()

    if backdrop is not None:
        image = np.array(backdrop, dtype=np.float32)
        if image.shape != (height, width):
            raise ValueError(f"backdrop: expected shape {(height, width)}, got {image.shape}")
    else:
        image = _backdrop(rng, size, style.clutter, style.background, clutter_level)
    # paste the hand's coverage where the canvas overlaps the frame
    ia, ib = max(r0, 0), min(r1, height)
    ja, jb = max(c0, 0), min(c1, width)
    if ia < ib and ja < jb:
        sub = canvas[(ia - r0) * s:(ib - r0) * s, (ja - c0) * s:(jb - c0) * s]
        cover = cv2.resize(sub, (jb - ja, ib - ia), interpolation=cv2.INTER_AREA)
        cover = cover.astype(np.float32) * np.float32(1.0 / 255.0)
        region = image[ia:ib, ja:jb]
        image[ia:ib, ja:jb] = region + cover * (style.foreground - region)
    image = blur_and_noise(image, style.blur, style.noise, rng)
    frame = np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)
    return HandFrame(frame, contour, tips)
