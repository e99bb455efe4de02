"""One error type; messages name the file (and line, for text formats) and the problem."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any, TypeVar

T = TypeVar("T")


class FaceretError(ValueError):
    """Bad input: a broken file, a mesh or landmark set that cannot be used."""


def file_error(path: str | Path, message: str, line: int | None = None) -> FaceretError:
    where = f"{path}:{line}" if line is not None else f"{path}"
    return FaceretError(f"{where}: {message}")


def config_from_json(cls: type[T], d: dict[str, Any], what: str) -> T:
    """A configuration dataclass from its JSON form (lists become tuples); unknown keys are
    refused, so a checkpoint of another version says so instead of training differently."""
    known = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(d) - known)
    if unknown:
        raise FaceretError(f"{what}: unknown keys {unknown}")
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return cls(**kw)
