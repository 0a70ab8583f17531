"""The file layer's internal API: what the commands, the demo, the figures and the
benchmarks share with it, declared in one place. Not a user's API (that is `jaxshape.io`).

- `atomic_write(path, mode="wb")`: open a temporary file beside `path` for writing and
  `os.replace` it onto `path` when the block succeeds, so a failed or interrupted save never
  leaves half a file or harms the file already there.
"""

from .._atomic import atomic_write

__all__ = ["atomic_write"]
