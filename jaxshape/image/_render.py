"""Synthetic test images of a shape (with the landmarks as ground truth), and image pyramids.

Drawing runs in OpenCV on NumPy arrays, so these functions are not jit-able (nor meant to
be: they make data, once, outside the compiled trackers). Randomness (clutter, noise) comes
from the `jax.random` key only: same key, same image.
"""

from __future__ import annotations

import dataclasses

import cv2
import equinox as eqx
import numpy as np

from .._validation import ArrayIn, check_positive_float, check_positive_int, numpy_generator
from ..geometry.internal import check_parts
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


class CanvasStyle(eqx.Module):
    """How a synthetic frame is drawn: the grey levels in `[0, 1]` of the surface
    (`background`) and of the object (`foreground`), a Gaussian blur of s.d. `blur` px (0:
    none), additive Gaussian noise of s.d. `noise`, and `clutter` random lines and blobs
    behind the object. The defaults are `render_shape`'s and the mesh renderers'; each
    renderer takes these as keywords (`**style`)."""

    background: float = 0.1
    foreground: float = 0.9
    blur: float = 1.0
    noise: float = 0.0
    clutter: int = 0


_DEFAULT_STYLE = CanvasStyle()
_STYLE_FIELDS = tuple(f.name for f in dataclasses.fields(CanvasStyle))


def canvas_style(style: dict, defaults: CanvasStyle = _DEFAULT_STYLE) -> CanvasStyle:
    """A renderer's `**style` keywords over `defaults`, checked: a ValueError naming an
    unknown keyword or a bad value."""
    unknown = sorted(set(style) - set(_STYLE_FIELDS))
    if unknown:
        raise ValueError(f"{', '.join(unknown)}: unexpected keyword; expected one of "
                         f"{', '.join(_STYLE_FIELDS)}")
    s = dataclasses.replace(defaults, **style)
    return CanvasStyle(check_intensity(s.background, "background"),
                       check_intensity(s.foreground, "foreground"),
                       check_positive_float(s.blur, "blur", allow_zero=True),
                       check_positive_float(s.noise, "noise", allow_zero=True),
                       check_positive_int(s.clutter, "clutter", minimum=0))


def check_intensity(v, name: str) -> float:
    """A grey level in `[0, 1]`."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        f = float("nan")
    if not (np.isfinite(f) and 0.0 <= f <= 1.0):
        raise ValueError(f"{name}: expected an intensity in [0, 1], got {v!r}")
    return f


def check_size(size, name: str = "size", minimum: int = 1) -> tuple[int, int]:
    """An image size `(height, width)`, each at least `minimum` pixels."""
    if len(size) != 2:
        raise ValueError(f"{name}: expected (height, width), got {size!r}")
    return (check_positive_int(size[0], f"{name}[0] (height)", minimum=minimum),
            check_positive_int(size[1], f"{name}[1] (width)", minimum=minimum))


def finish_canvas(canvas: np.ndarray, size, style: CanvasStyle,
                  rng: np.random.Generator) -> np.ndarray:
    """Down-sample a supersampled canvas to `size` (area averaging: anti-aliasing), blur and
    add noise as `style` says (`blur_and_noise`), and clip to [0, 1]."""
    height, width = size
    image = cv2.resize(canvas, (width, height), interpolation=cv2.INTER_AREA)
    image = blur_and_noise(image, style.blur, style.noise, rng)
    return np.clip(image, 0.0, 1.0).astype(np.float32)


def blur_and_noise(image: np.ndarray, blur: float, noise: float,
                   rng: np.random.Generator) -> np.ndarray:
    """A float32 frame blurred by a Gaussian of s.d. `blur` px (0: none; replicated border)
    and with Gaussian noise of s.d. `noise` added (drawn from `rng`), not clipped."""
    if blur > 0:
        image = cv2.GaussianBlur(image, (0, 0), sigmaX=blur, sigmaY=blur,
                                 borderType=cv2.BORDER_REPLICATE)
    if noise > 0:
        image = image + rng.normal(0.0, noise, image.shape).astype(np.float32)
    return image


def render_shape(
    key,
    shape: ArrayIn,
    size: tuple[int, int] = (240, 320),
    *,
    closed: bool = True,
    contrast: float = 1.0,
    parts=None,
    **style,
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
    - `closed`, `contrast`: as above.
    - `parts`: optional `(start, stop)` landmark ranges, each drawn as a polygon of its own
      (their union is filled), e.g. the four outlines of the 49-landmark lamp.
    - `style`: the keywords `background` (default 0.1), `foreground` (0.9), `blur` (1.0),
      `noise` (0.0) and `clutter` (0), as above.

    **Returns:** `(height, width)` float32 NumPy image in `[0, 1]`, indexed `[row, col]`.
    """
    rng = numpy_generator(key)
    shape = np.asarray(check_xy(shape, "shape", rank=2), dtype=np.float64)
    if shape.shape[0] < (3 if closed else 2):
        raise ValueError(
            f"shape: expected at least {3 if closed else 2} landmarks, got {shape.shape[0]}"
        )
    height, width = check_size(size)
    style = canvas_style(style)
    contrast = check_positive_float(contrast, "contrast", allow_zero=True)

    canvas = np.full((height * _SUPERSAMPLE, width * _SUPERSAMPLE), style.background, np.float32)
    _clutter(rng, canvas, style.clutter, (height, width))
    value = style.background + contrast * (style.foreground - style.background)
    parts = check_parts(parts, shape.shape[0])
    pieces = [shape] if parts is None else [shape[a:b] for a, b in parts]
    for piece in pieces:  # one call per polygon: fillPoly alternates fill where they overlap
        _fill(canvas, [piece], value, closed, thickness=0 if closed else 2)
    return finish_canvas(canvas, (height, width), style, rng)
