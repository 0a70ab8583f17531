"""Reading the community's small text formats (.pts, .asf): one place that opens them."""

from __future__ import annotations

import os


def malformed(path, kind: str, message: str) -> ValueError:
    """The error for a malformed `kind` file (".pts", ".asf"), naming the path."""
    return ValueError(f"{path}: malformed {kind} file: {message}")


def read_lines(path, kind: str) -> list[str]:
    """The lines of a UTF-8 (BOM allowed) text file; `FileNotFoundError` if it is missing,
    `ValueError` naming the path if it is not UTF-8 text."""
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such {kind} file")
    try:
        with open(path, encoding="utf-8-sig") as f:
            return f.read().splitlines()
    except UnicodeDecodeError as exc:
        raise malformed(path, kind, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from None
