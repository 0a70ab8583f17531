"""The IMM hand data set (Stegmann & Gomez, IMM/DTU 2002): 40 photos of left hands with 56
hand-placed landmarks each, read from the project's shared data folder."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
from jaxtyping import Float

# shapes.txt stores coordinates divided by the image height (600 px) for both x and y
# (SOURCE.txt beside the data; checked by overlaying the landmarks on the images).
_PIXELS_PER_UNIT = 600.0
_ENV_VAR = "JAXSHAPE_DATA"


class ImmHands(NamedTuple):
    """The IMM hands.

    **Fields:**
    - `shapes`: `(40, 56, 2)` float64 landmarks `(x, y)` in image pixels (800 x 600 images),
      an open contour from one side of the wrist round the five fingers to the other.
    - `image_paths`: the 40 image files, sorted by name; `image_paths[k]` shows `shapes[k]`.
    """

    shapes: Float[np.ndarray, "E N 2"]
    image_paths: list[str]


def default_data_dir() -> Path:
    """The shared real-data folder: `$JAXSHAPE_DATA` when set, otherwise `../shared/data`
    beside the repository root (the folder holding the `jaxshape` package)."""
    env = os.environ.get(_ENV_VAR)
    if env:
        return Path(env)
    import jaxshape

    repo_root = Path(jaxshape.__file__).resolve().parent.parent
    return (repo_root.parent / "shared" / "data").resolve()


def load_imm_hands(root: str | os.PathLike | None = None) -> ImmHands:
    """Load the IMM hand landmarks and the paths of their images.

    **Arguments:**
    - `root`: the `imm_hands` folder (holding `shapes.txt` and `images/`); default
      `default_data_dir() / "imm_hands"`.

    **Returns:** an `ImmHands` with shapes in pixels (`pixel = value * 600`).

    **Raises:** `FileNotFoundError` saying where it looked when the folder, `shapes.txt` or
    `images/` is missing; `ValueError` when `shapes.txt` is malformed or its columns do not
    match the images.
    """
    if root is None:
        root = default_data_dir() / "imm_hands"
        where = f" (set ${_ENV_VAR} to the data folder holding imm_hands/)"
    else:
        where = ""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"IMM hands: looked for the folder {root}, it is missing{where}")
    shapes_file = root / "shapes.txt"
    images_dir = root / "images"
    for needed in (shapes_file, images_dir):
        if not needed.exists():
            raise FileNotFoundError(f"IMM hands: {needed} is missing")

    try:
        table = np.loadtxt(shapes_file, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{shapes_file}: malformed IMM shapes table ({exc})") from None
    rows, n_shapes = table.shape
    if rows % 2 or rows == 0:
        raise ValueError(
            f"{shapes_file}: expected an even number of rows (x rows then y rows), got {rows}"
        )
    if not np.all(np.isfinite(table)):
        raise ValueError(f"{shapes_file}: the table holds NaN or infinite values")
    n_landmarks = rows // 2
    # Rows 0..N-1 are x, N..2N-1 are y; column k is image k: to (E, N, 2).
    shapes = np.stack([table[:n_landmarks].T, table[n_landmarks:].T], axis=-1)
    shapes = shapes * _PIXELS_PER_UNIT

    image_paths = sorted(str(p) for p in images_dir.glob("*.jpg"))
    if len(image_paths) != n_shapes:
        raise ValueError(
            f"{shapes_file}: {n_shapes} shapes (columns) but {images_dir} holds "
            f"{len(image_paths)} .jpg images"
        )
    return ImmHands(shapes=shapes, image_paths=image_paths)
