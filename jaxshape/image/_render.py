"""Synthetic test images of a shape (with the landmarks as ground truth), and image pyramids.

Drawing runs in OpenCV on NumPy arrays, so these functions are not jit-able (nor meant to
be: they make data, once, outside the compiled trackers). Randomness (clutter, noise) comes
from the `jax.random` key only: same key, same image.
"""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from .._validation import ArrayIn, check_key, check_positive_float, check_positive_int
from ..geometry import check_parts
from ._profiles import check_xy

# Supersampling factor for anti-aliasing, and OpenCV's fixed-point fraction bits: vertices
# are placed to 1/16 of a supersampled pixel, 1/128 of an output pixel.
_SUPERSAMPLE = 8
_SHIFT = 4


def _to_fixed(points: np.ndarray) -> np.ndarray:
    # Output pixel (col, row) is centred on integer (x, y) and covers +-1/2; supersampled
    # pixel j is centred on (j + 1/2) / s - 1/2, so x maps to (x + 1/2) s - 1/2.
    hi = (points + 0.5) * _SUPERSAMPLE - 0.5
    return np.round(hi * (1 << _SHIFT)).astype(np.int32)


def _fill(canvas: np.ndarray, polygons: list[np.ndarray], value: float, closed: bool,
          thickness: int = 0) -> None:
    pts = [_to_fixed(p).reshape(-1, 1, 2) for p in polygons]
    if thickness <= 0:
        cv2.fillPoly(canvas, pts, float(value), lineType=cv2.LINE_8, shift=_SHIFT)
    else:
        cv2.polylines(canvas, pts, closed, float(value), thickness=thickness * _SUPERSAMPLE,
                      lineType=cv2.LINE_8, shift=_SHIFT)


def _clutter(rng: np.random.Generator, canvas: np.ndarray, count: int, size) -> None:
    height, width = size
    for _ in range(count):
        value = float(rng.uniform(0.0, 1.0))
        if rng.uniform() < 0.5:  # a straight line, 1-3 px wide
            ends = rng.uniform([0, 0], [width, height], size=(2, 2))
            _fill(canvas, [ends], value, closed=False, thickness=int(rng.integers(1, 4)))
        else:  # a blob: a filled ellipse
            centre = rng.uniform([0, 0], [width, height])
            axes = rng.uniform(3.0, 0.15 * max(width, height) + 3.0, size=2)
            angle = rng.uniform(0.0, np.pi)
            t = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
            c, s = np.cos(angle), np.sin(angle)
            local = np.stack([axes[0] * np.cos(t), axes[1] * np.sin(t)], axis=-1)
            blob = centre + local @ np.array([[c, s], [-s, c]])
            _fill(canvas, [blob], value, closed=True)


def check_canvas(size, blur, noise, clutter, background, foreground, name: str = "size"):
    """Validate the canvas settings shared by the renderers; returns
    `(height, width, blur, noise, clutter)`."""
    if len(size) != 2:
        raise ValueError(f"{name}: expected (height, width), got {size!r}")
    height = check_positive_int(size[0], f"{name}[0] (height)")
    width = check_positive_int(size[1], f"{name}[1] (width)")
    blur = check_positive_float(blur, "blur", allow_zero=True)
    noise = check_positive_float(noise, "noise", allow_zero=True)
    clutter = check_positive_int(clutter, "clutter", minimum=0)
    for label, v in (("background", background), ("foreground", foreground)):
        if not (np.isfinite(float(v)) and 0.0 <= float(v) <= 1.0):
            raise ValueError(f"{label}: expected an intensity in [0, 1], got {v!r}")
    return height, width, blur, noise, clutter


def finish_canvas(canvas: np.ndarray, size, blur: float, noise: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Down-sample a supersampled canvas to `size` (area averaging: anti-aliasing), blur it,
    add Gaussian noise and clip to [0, 1]."""
    height, width = size
    image = cv2.resize(canvas, (width, height), interpolation=cv2.INTER_AREA)
    if blur > 0:
        image = cv2.GaussianBlur(image, (0, 0), sigmaX=blur, sigmaY=blur,
                                 borderType=cv2.BORDER_REPLICATE)
    if noise > 0:
        image = image + rng.normal(0.0, noise, image.shape).astype(np.float32)
    return np.clip(image, 0.0, 1.0).astype(np.float32)


def render_shape(
    key,
    shape: ArrayIn,
    size: tuple[int, int] = (240, 320),
    *,
    closed: bool = True,
    blur: float = 1.0,
    noise: float = 0.0,
    contrast: float = 1.0,
    background: float = 0.1,
    foreground: float = 0.9,
    clutter: int = 0,
    parts=None,
) -> np.ndarray:
    """A synthetic grey image of a shape: a filled polygon on a plain dark background.

    The polygon through the landmarks (pixel coordinates, x right, y down; pixel `(col, row)`
    centred on integer `(x, y)`) is filled with intensity
    `background + contrast * (foreground - background)` over `background`, anti-aliased by
    8x8 supersampling (so its boundary passes through the landmarks to ~1/16 px). Behind it,
    `clutter` random straight lines (1-3 px wide) and filled ellipses of random grey levels;
    then a Gaussian blur of standard deviation `blur` px (0: none), additive Gaussian noise of
    standard deviation `noise`, and clipping to `[0, 1]`. An open contour (`closed=False`) is
    drawn as a 2 px wide polyline instead. Runs in OpenCV on NumPy (not jit-able).

    **Arguments:**
    - `key`: a `jax.random` key (clutter and noise).
    - `shape`: `(N, 2)` landmarks, `N >= 2` (`>= 3` for a closed shape).
    - `size`: `(height, width)` of the image.
    - `closed`, `blur`, `noise`, `contrast`, `background`, `foreground`, `clutter`: as above.
    - `parts`: optional `(start, stop)` landmark ranges, each drawn as a polygon of its own
      (their union is filled), e.g. the four outlines of the 49-landmark lamp.

    **Returns:** `(height, width)` float32 NumPy image in `[0, 1]`, indexed `[row, col]`.
    """
    key = check_key(key)
    shape = np.asarray(check_xy(shape, "shape", rank=2), dtype=np.float64)
    if shape.shape[0] < (3 if closed else 2):
        raise ValueError(
            f"shape: expected at least {3 if closed else 2} landmarks, got {shape.shape[0]}"
        )
    height, width, blur, noise, clutter = check_canvas(size, blur, noise, clutter, background,
                                                       foreground)
    contrast = check_positive_float(contrast, "contrast", allow_zero=True)

    seed = np.asarray(jax.random.bits(key, (4,), dtype=jnp.uint32))
    rng = np.random.default_rng([int(s) for s in seed])
    canvas = np.full((height * _SUPERSAMPLE, width * _SUPERSAMPLE), float(background), np.float32)
    _clutter(rng, canvas, clutter, (height, width))
    value = float(background) + contrast * (float(foreground) - float(background))
    parts = check_parts(parts, shape.shape[0])
    pieces = [shape] if parts is None else [shape[a:b] for a, b in parts]
    for piece in pieces:  # one call per polygon: fillPoly alternates fill where they overlap
        _fill(canvas, [piece], value, closed, thickness=0 if closed else 2)
    return finish_canvas(canvas, (height, width), blur, noise, rng)
