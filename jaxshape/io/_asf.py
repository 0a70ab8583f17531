"""IMM "AAM Shape File" (`.asf`) landmark files (Stegmann's AAM-API; the IMM data sets).

After `#` comment lines: the number of points, then one line per point
`<path#> <type> <x rel.> <y rel.> <point#> <connects from> <connects to>` with x and y
relative to the image width and height, then the host image's file name.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import numpy as np
from jaxtyping import Float, Int

from ._text import malformed, read_lines


class AsfShape(NamedTuple):
    """One shape read from an `.asf` file.

    **Fields:**
    - `points`: `(N, 2)` float64 `(x, y)`, in pixels when `image_size` is known, otherwise the
      same as `relative`.
    - `relative`: `(N, 2)` float64 coordinates relative to the image width and height.
    - `path_id`: `(N,)` the path (contour) each point belongs to.
    - `point_type`: `(N,)` the point type column as written (in the IMM data: 0 outer edge,
      1 inner edge, ...; see Stegmann's AAM-API documentation).
    - `connects_from`, `connects_to`: `(N,)` indices of each point's neighbours along its path.
    - `host_image`: the image file name the file names, or `None`.
    - `image_size`: `(width, height)` used to make `points` pixels, or `None` when `points`
      are relative.
    """

    points: Float[np.ndarray, "N 2"]
    relative: Float[np.ndarray, "N 2"]
    path_id: Int[np.ndarray, " N"]
    point_type: Int[np.ndarray, " N"]
    connects_from: Int[np.ndarray, " N"]
    connects_to: Int[np.ndarray, " N"]
    host_image: str | None
    image_size: tuple[int | float, int | float] | None


def _fail(path, message: str):
    return malformed(path, ".asf", message)


def _host_image_size(asf_path, host_image: str | None) -> tuple[int, int] | None:
    if host_image is None:
        return None
    image_path = os.path.join(os.path.dirname(os.path.abspath(asf_path)), host_image)
    if not os.path.isfile(image_path):
        return None
    import cv2  # only here: reading .asf without an image needs no OpenCV

    image = cv2.imread(image_path, cv2.IMREAD_UNCHANGED)
    if image is None:
        return None
    height, width = image.shape[:2]
    return int(width), int(height)


def read_asf(
    path: str | os.PathLike, image_size: tuple[int | float, int | float] | None = None
) -> AsfShape:
    """Read an IMM `.asf` shape file.

    **Arguments:**
    - `path`: the `.asf` file.
    - `image_size`: `(width, height)` in pixels to scale the relative coordinates by. When
      `None`, the host image named in the file is looked for beside it and its size read with
      OpenCV; when that fails too, `points` stay relative (and `image_size` is `None`).

    **Returns:** an `AsfShape`.

    **Raises:** `FileNotFoundError` when there is no such file; `ValueError` naming the file,
    the line and what is wrong when it is malformed (a point count that disagrees with the
    point lines, a line without 7 columns, a neighbour index out of range, ...).
    """
    if image_size is not None and not (
        len(image_size) == 2 and all(np.isfinite(v) and v > 0 for v in image_size)
    ):
        raise ValueError(f"image_size: expected (width, height), both > 0, got {image_size!r}")
    raw = read_lines(path, ".asf")
    lines = [
        (i + 1, line.strip())
        for i, line in enumerate(raw)
        if line.strip() and not line.strip().startswith("#")
    ]
    if not lines:
        raise _fail(path, "no point count (the file has only comments)")
    lineno, count = lines[0]
    try:
        n = int(count)
    except ValueError:
        raise _fail(path, f"line {lineno} should be the number of points, got {count!r}") from None
    if n < 0:
        raise _fail(path, f"line {lineno}: negative number of points {n}")
    body = lines[1 : 1 + n]
    rest = lines[1 + n :]
    if len(body) < n:
        raise _fail(path, f"the header says {n} points, the file has {len(body)} point lines")

    ints = np.empty((n, 5), dtype=np.int64)  # path, type, point#, from, to
    relative = np.empty((n, 2), dtype=np.float64)
    for k, (lineno, line) in enumerate(body):
        tokens = line.split()
        if len(tokens) != 7:
            raise _fail(
                path,
                f"line {lineno} should have 7 columns <path#> <type> <x rel.> <y rel.> "
                f"<point#> <connects from> <connects to>, got {len(tokens)}: {line!r}",
            )
        try:
            ints[k] = [int(tokens[i]) for i in (0, 1, 4, 5, 6)]
            relative[k] = [float(tokens[2]), float(tokens[3])]
        except ValueError:
            raise _fail(path, f"line {lineno} has a non-numeric column: {line!r}") from None
        if not np.all(np.isfinite(relative[k])):
            raise _fail(path, f"line {lineno} has a non-finite coordinate: {line!r}")
        if ints[k, 2] != k:
            raise _fail(path, f"line {lineno}: point number {ints[k, 2]}, expected {k}")
        for name, value in (("connects from", ints[k, 3]), ("connects to", ints[k, 4])):
            if not 0 <= value < n:
                raise _fail(path, f"line {lineno}: '{name}' {value} is not a point in 0..{n - 1}")

    if len(rest) > 1:
        raise _fail(path, f"line {rest[1][0]}: unexpected content after the host image line")
    host_image = rest[0][1] if rest else None

    if image_size is not None:
        size = (image_size[0], image_size[1])
    else:
        size = _host_image_size(path, host_image)
    points = relative * np.asarray(size, dtype=np.float64) if size is not None else relative.copy()
    return AsfShape(
        points=points,
        relative=relative,
        path_id=ints[:, 0].copy(),
        point_type=ints[:, 1].copy(),
        connects_from=ints[:, 3].copy(),
        connects_to=ints[:, 4].copy(),
        host_image=host_image,
        image_size=size,
    )
