"""The `.pts` landmark format of the ibug / menpo / ASM community.

```
version: 1
n_points: 68
{
357.417253 308.455774
...
}
```

One `x y` line per landmark, x the image column and y the row, in pixels. The values are
returned exactly as written: ibug annotations count pixels from 1 (Matlab style), and menpo
subtracts 1 on import; `read_pts` does not, so reading and writing a file changes nothing.
"""

from __future__ import annotations

import math
import os

import numpy as np
from jaxtyping import Float

from .._atomic import atomic_write
from ._text import malformed, read_lines


def _fail(path, message: str):
    return malformed(path, ".pts", message)


def read_pts(path: str | os.PathLike) -> Float[np.ndarray, "N 2"]:
    """Read a `.pts` landmark file.

    The header before `{` must give `n_points: N` (any whitespace around the colon's value);
    `version:`, when present, must be 1; other header keys (some tools add `image_size_x:` and
    the like) are ignored. Blank lines are ignored anywhere.

    **Arguments:**
    - `path`: the `.pts` file.

    **Returns:** `(N, 2)` float64 array of `(x, y)` = (column, row), as stored in the file.

    **Raises:** `FileNotFoundError` when there is no such file; `ValueError` naming the file,
    the line and what is wrong when it is malformed (no braces, a count different from
    `n_points`, a token that is not a finite number, ...).
    """
    lines = read_lines(path, ".pts")

    numbered = [(i + 1, line.strip()) for i, line in enumerate(lines) if line.strip()]
    opens = [k for k, (_, line) in enumerate(numbered) if line == "{"]
    closes = [k for k, (_, line) in enumerate(numbered) if line == "}"]
    if not opens:
        raise _fail(path, "no line '{' opening the point list")
    if not closes:
        raise _fail(path, "no line '}' closing the point list")
    start, end = opens[0], closes[0]
    if end < start:
        raise _fail(path, f"'}}' on line {numbered[end][0]} comes before '{{'")
    if len(opens) > 1 and opens[1] < end:
        raise _fail(path, f"a second '{{' on line {numbered[opens[1]][0]}")
    if end != len(numbered) - 1:
        lineno = numbered[end + 1][0]
        raise _fail(path, f"unexpected content after '}}' on line {lineno}")

    n_points = None
    for lineno, line in numbered[:start]:
        key, sep, value = line.partition(":")
        if not sep:
            raise _fail(path, f"header line {lineno} is not 'key: value': {line!r}")
        key, value = key.strip().lower(), value.strip()
        if key == "version" and value not in ("1", "1.0"):
            raise _fail(path, f"unsupported version {value!r} on line {lineno} (expected 1)")
        if key == "n_points":
            try:
                n_points = int(value)
            except ValueError:
                message = f"n_points on line {lineno} is not an integer: {value!r}"
                raise _fail(path, message) from None
            if n_points < 0:
                raise _fail(path, f"n_points on line {lineno} is negative: {n_points}")
    if n_points is None:
        raise _fail(path, "the header has no 'n_points:' line")

    body = numbered[start + 1 : end]
    if len(body) != n_points:
        raise _fail(path, f"n_points says {n_points} points, the braces hold {len(body)} lines")
    points = np.empty((n_points, 2), dtype=np.float64)
    for k, (lineno, line) in enumerate(body):
        tokens = line.split()
        if len(tokens) != 2:
            raise _fail(path, f"line {lineno} should be 'x y', got {len(tokens)} tokens: {line!r}")
        for j, token in enumerate(tokens):
            try:
                value = float(token)
            except ValueError:
                raise _fail(path, f"line {lineno}: {token!r} is not a number") from None
            if not math.isfinite(value):
                raise _fail(path, f"line {lineno}: {token!r} is not a finite number")
            points[k, j] = value
    return points


def _format_value(value) -> str:
    # Shortest string that reads back as exactly this value: Python's float repr for float64,
    # numpy's shortest repr of the value's own width for float32 / float16.
    if value.dtype == np.float64:
        return repr(float(value))
    return str(value)


def write_pts(path: str | os.PathLike, points) -> None:
    """Write landmarks as a `.pts` file (atomically: a failed write leaves any old file intact).

    Writes `version: 1`, `n_points: N`, `{`, one `x y` line per point and `}`. Each number is
    the shortest decimal that reads back as exactly the same value, so `read_pts` after
    `write_pts` is bitwise identical for float64 input.

    **Arguments:**
    - `path`: the file to write.
    - `points`: `(N, 2)` array-like of finite `(x, y)` = (column, row); integers are written as
      floats, float32 keeps its own shortest repr.

    **Raises:** `ValueError` for a wrong shape, a non-numeric or a non-finite input (before
    anything is written).
    """
    try:
        arr = np.asarray(points)
    except Exception as exc:
        raise ValueError(
            f"points: expected a numeric (N, 2) array, got {type(points).__name__} ({exc})"
        ) from None
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        raise ValueError(f"points: expected a real numeric array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"points: expected an array of shape (N, 2), got shape {arr.shape}")
    if not np.issubdtype(arr.dtype, np.floating):
        arr = arr.astype(np.float64)
    if not np.all(np.isfinite(arr)):
        bad = int(arr.size - np.count_nonzero(np.isfinite(arr)))
        raise ValueError(f"points: expected finite values, got {bad} NaN or infinite entries")

    lines = ["version: 1", f"n_points: {arr.shape[0]}", "{"]
    lines += [f"{_format_value(x)} {_format_value(y)}" for x, y in arr]
    lines.append("}")
    text = "\n".join(lines) + "\n"
    with atomic_write(path, "w") as f:
        f.write(text)
