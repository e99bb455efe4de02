"""One error type; messages name the file (and line, for text formats) and the problem."""

from __future__ import annotations

from pathlib import Path


class FaceretError(ValueError):
    """Bad input: a broken file, a mesh or landmark set that cannot be used."""


def file_error(path: str | Path, message: str, line: int | None = None) -> FaceretError:
    where = f"{path}:{line}" if line is not None else f"{path}"
    return FaceretError(f"{where}: {message}")
