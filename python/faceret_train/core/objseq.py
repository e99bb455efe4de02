"""A folder of OBJ frames as one vertex animation (mirrors crates/faceret/src/io/objseq.rs).

Files ending in `.obj` (any case) are ordered naturally (`frame_2` before `frame_10`); every frame
must have the first frame's vertex count and triangles. The first frame is the mesh.
"""

from __future__ import annotations

import functools
import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FaceretError, file_error
from .mesh import Animation, Mesh
from .obj import load_obj

_CHUNK = re.compile(r"[0-9]+|[^0-9]+")


def natural_cmp(a: str, b: str) -> int:
    """Compare names with runs of ASCII digits taken as numbers (`frame_2` < `frame_10`),
    everything else by code point; ties (`frame_01` vs `frame_1`) fall back to plain string
    order. Same order as the Rust reader's `natural_cmp`."""
    xa = _CHUNK.findall(a)
    xb = _CHUNK.findall(b)
    for ca, cb in zip(xa, xb, strict=False):
        if ca[0] in _ASCII_DIGITS and cb[0] in _ASCII_DIGITS:
            na, nb = ca.lstrip("0"), cb.lstrip("0")
            order = (len(na) > len(nb)) - (len(na) < len(nb)) or (na > nb) - (na < nb)
        else:
            order = (ca > cb) - (ca < cb)
        if order:
            return order
    if len(xa) != len(xb):
        return -1 if len(xa) < len(xb) else 1
    return (a > b) - (a < b)


_ASCII_DIGITS = frozenset("0123456789")


def natural_key(name: str) -> Any:
    """Sort key for `natural_cmp`."""
    return functools.cmp_to_key(natural_cmp)(name)


def obj_sequence_files(folder: str | Path) -> list[Path]:
    """The folder's `.obj` files in natural order."""
    root = Path(folder)
    try:
        files = [p for p in root.iterdir() if p.suffix.lower() == ".obj" and p.is_file()]
    except OSError as e:
        raise file_error(root, f"cannot list the folder ({e.strerror or e})") from None
    return sorted(files, key=lambda p: natural_key(p.name))


def load_obj_sequence(folder: str | Path, fps: float = 30.0) -> tuple[Mesh, Animation]:
    """Load every OBJ frame in `folder`: the first frame's mesh and an (F, V, 3) animation."""
    root = Path(folder)
    if not (math.isfinite(fps) and fps > 0):
        raise FaceretError(f"{root}: the frame rate must be positive, got {fps!r}")
    files = obj_sequence_files(root)
    if not files:
        raise file_error(root, "no .obj files in the folder")
    first = load_obj(files[0])
    shapes = np.empty((len(files), first.vertex_count, 3), np.float32)
    shapes[0] = first.positions
    for f, path in enumerate(files[1:], start=1):
        frame = load_obj(path)
        if frame.vertex_count != first.vertex_count:
            raise file_error(
                path,
                f"frame has {frame.vertex_count} vertices but {files[0].name} has "
                f"{first.vertex_count}",
            )
        if frame.triangles.shape != first.triangles.shape or not np.array_equal(
            frame.triangles, first.triangles
        ):
            raise file_error(
                path,
                f"frame's triangles ({frame.triangle_count}) differ from {files[0].name}'s "
                f"({first.triangle_count})",
            )
        shapes[f] = frame.positions
    animation = Animation(name=root.resolve().name or str(root), fps=float(fps), shapes=shapes)
    return first, animation


__all__ = ["load_obj_sequence", "natural_cmp", "natural_key", "obj_sequence_files"]
