"""Wavefront OBJ: read by the faceret library (`faceret::io::obj` through `faceret_py`, the
engine's reader), written here.

The reader keeps the file's own vertex order and count (landmark indices refer to it),
fan-splits polygons into triangles `(0, i, i + 1)` and records `o`/`g`/`usemtl` runs as
`Part`s; texture coordinates, normals, smoothing groups, material libraries, lines and points
are ignored. The writer stays in Python: it writes the trainer's own meshes (parts included)
from numpy arrays, which the engine's OBJ frame writer (`faceret::output::obj`) does not take.
(The ICT-FaceKit import's polygon reader is `characters/obj_polygons.py`.)
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .atomic import write_text_atomic
from .errors import FaceretError, file_error
from .mesh import Mesh, Part
from .native import library, limit, mesh_from_dict, translated

# the most parts (runs of faces under one object, group and material) a file may have
MAX_PARTS = limit("OBJ_MAX_PARTS", 10_000)


@translated
def parse_obj(text: str | bytes, path: str | Path) -> Mesh:
    """Parse OBJ text (bytes that are not UTF-8 replaced); `path` names it in errors."""
    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    return mesh_from_dict(library().parse_obj(data, Path(path)))


@translated
def load_obj(path: str | Path) -> Mesh:
    """An OBJ file as a triangle mesh in the file's own vertex order."""
    return mesh_from_dict(library().load_obj(Path(path)))


def _same_file(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _format_rows(prefix: str, rows: NDArray[np.generic], fmt: str) -> str:
    if rows.shape[0] == 0:
        return ""
    line = prefix + " " + " ".join([fmt] * rows.shape[1])
    template = "\n".join([line] * rows.shape[0]) + "\n"
    return template % tuple(rows.ravel().tolist())


def write_obj(
    path: str | Path,
    mesh_or_positions: Mesh | ArrayLike,
    triangles: ArrayLike | None = None,
    *,
    inputs: Iterable[str | Path] = (),
) -> None:
    """Write a triangle OBJ atomically (temp file in the same folder, then `os.replace`).

    `mesh_or_positions` is a `Mesh` (its triangles and parts are written unless `triangles` is
    given) or a (V, 3) position array with `triangles` (T, 3), 0-based. Coordinates are written
    with 9 significant digits, so float32 positions read back exactly. `inputs` are the paths the
    caller read from: writing over one of them is refused.
    """
    target = Path(path)
    for src in inputs:
        if _same_file(target, Path(src)):
            raise file_error(path, "refusing to overwrite an input file")
    parts: list[Part] = []
    if isinstance(mesh_or_positions, Mesh):
        positions = np.asarray(mesh_or_positions.positions, np.float64)
        if triangles is None:
            tris = np.asarray(mesh_or_positions.triangles, np.int64)
            parts = list(mesh_or_positions.parts)
        else:
            tris = np.asarray(triangles, np.int64)
    else:
        positions = np.asarray(mesh_or_positions, np.float64)
        if triangles is None:
            raise FaceretError(f"{path}: write_obj needs triangles with a position array")
        tris = np.asarray(triangles, np.int64)
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise file_error(path, f"positions must be (V, 3), got {positions.shape}")
    if tris.size == 0:
        tris = tris.reshape(0, 3)
    if tris.ndim != 2 or tris.shape[1] != 3:
        raise file_error(path, f"triangles must be (T, 3), got {tris.shape}")
    if tris.size and (tris.min() < 0 or tris.max() >= positions.shape[0]):
        raise file_error(path, f"a triangle refers past the last vertex ({positions.shape[0]})")
    if not np.isfinite(positions).all():
        raise file_error(path, "positions are not all finite")
    # float32 values are written as their shortest 9-digit form
    chunks = ["# written by faceret\n", _format_rows("v", positions.astype(np.float32), "%.9g")]
    runs: list[tuple[Part | None, int, int]] = []
    covered = 0
    for part in sorted(parts, key=lambda p: p.first_triangle):
        if part.first_triangle > covered:
            runs.append((None, covered, part.first_triangle))
        start = max(part.first_triangle, covered)
        end = part.first_triangle + part.triangle_count
        if end > start:
            runs.append((part, start, end))
            covered = end
    if covered < tris.shape[0]:
        runs.append((None, covered, tris.shape[0]))
    obj_name, group, material = "", "", None
    for run_part, start, end in runs:
        if run_part is not None:
            o, _, g = run_part.name.partition("/")
            if o != obj_name:
                chunks.append(f"o {o}\n")
                obj_name = o
            if g != group:
                chunks.append(f"g {g}\n")
                group = g
            if run_part.material is not None and run_part.material != material:
                chunks.append(f"usemtl {run_part.material}\n")
                material = run_part.material
        chunks.append(_format_rows("f", tris[start:end] + 1, "%d"))
    write_text_atomic(target, "".join(chunks))


__all__ = ["MAX_PARTS", "load_obj", "parse_obj", "write_obj"]
