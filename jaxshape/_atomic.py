"""Atomic file replacement: a file is either the old one or the complete new one, never half.

Every writer in jaxshape (`jaxshape.io`, the figures, the video writer) goes through
`atomic_write` or `atomic_path`, so an interrupted or failed save (a full disk, an exception
while serialising, Ctrl-C) never destroys a good file already there. It sits at the bottom of
the package, beside `_validation`, so every layer may use it.
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Iterator

_MODES = ("w", "wb", "wt")


def _default_file_mode() -> int:
    # mkstemp creates files 0600; give the new file what `open(path, "w")` would have given it.
    # Reading the umask means setting it, so restore it at once.
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[str]:
    """Write `path` atomically through a file name: yield the name of a temporary file in
    the same folder (for writers that want a name, such as `cv2.VideoWriter`), and on
    success `os.replace` it onto `path`.

    On any exception inside the block the temporary file is removed, the exception propagates
    and an existing file at `path` is left untouched. The temporary file lives in the target's
    folder so the final rename never crosses file systems; `suffix` is its extension (some
    writers choose the format from it). A replaced file keeps its permission bits; a new one
    gets the usual `0o666 & ~umask`.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"{path}: cannot write, folder {directory} does not exist")
    if os.path.isdir(path):
        raise IsADirectoryError(f"{path}: cannot write, it is a folder")
    try:
        file_mode = stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        file_mode = _default_file_mode()
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=suffix, dir=directory)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, file_mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    _fsync_directory(directory)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator:
    """Write `path` atomically: yield a temporary file in the same folder (`atomic_path`), and
    on success flush, `fsync` and `os.replace` it onto `path`.

    On any exception inside the block the temporary file is removed, the exception propagates
    and an existing file at `path` is left untouched.

    **Arguments:**
    - `path`: the file to create or replace.
    - `mode`: `"wb"` (binary, default), or `"w"` / `"wt"` (UTF-8 text with `"\\n"` newlines).

    **Returns:** a context manager yielding the open temporary file object.
    """
    if mode not in _MODES:
        raise ValueError(f"mode: expected one of {_MODES}, got {mode!r}")
    with atomic_path(path) as tmp:
        text = {} if "b" in mode else {"encoding": "utf-8", "newline": "\n"}
        with open(tmp, mode, **text) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())


def _fsync_directory(directory: str) -> None:
    # Makes the rename itself durable on POSIX; not possible (nor needed) everywhere.
    if os.name != "posix":
        return
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
