"""Wavefront OBJ reading and writing (mirrors crates/faceret/src/io/obj.rs).

The reader keeps the file's own vertex order and count (landmark indices refer to it), fan-splits
polygons into triangles `(0, i, i + 1)` and records `o`/`g`/`usemtl` runs as `Part`s.
Texture coordinates, normals, smoothing groups, materials libraries, lines and points are ignored.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .atomic import write_text_atomic
from .errors import FaceretError, file_error
from .mesh import Mesh, Part


@dataclass
class ObjPolygons:
    """What an OBJ file holds before triangulation: polygons as a flat index list.

    Polygon `k` has `sizes[k]` vertices, `indices[offsets[k] : offsets[k] + sizes[k]]` (0-based),
    read from 1-based line `lines[k]`. `part_starts[j]` is the first polygon of part `j`.
    """

    positions: NDArray[np.float64]  # (V, 3), as read (float64, so differences are exact)
    sizes: NDArray[np.int64]  # (P,)
    indices: NDArray[np.int64]  # (sum(sizes),)
    lines: NDArray[np.int64]  # (P,)
    part_names: list[str] = field(default_factory=list)
    part_materials: list[str | None] = field(default_factory=list)
    part_starts: list[int] = field(default_factory=list)

    @property
    def offsets(self) -> NDArray[np.int64]:
        return np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(np.int64)

    def polygon(self, k: int) -> NDArray[np.int64]:
        start = int(self.offsets[k])
        return self.indices[start : start + int(self.sizes[k])]


def _fan_triangles(sizes: NDArray[np.int64], indices: NDArray[np.int64]) -> NDArray[np.int64]:
    """Fan-split every polygon `(0, i, i + 1)`, polygons in file order, a polygon's fan together."""
    if sizes.size == 0:
        return np.zeros((0, 3), np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    per_face = sizes - 2
    face_of_tri = np.repeat(np.arange(sizes.size), per_face)
    first_tri = np.concatenate([[0], np.cumsum(per_face)[:-1]]).astype(np.int64)
    i = np.arange(face_of_tri.size) - first_tri[face_of_tri] + 1  # 1 .. n-2
    base = offsets[face_of_tri]
    return np.stack([indices[base], indices[base + i], indices[base + i + 1]], axis=1)


def _parse_index(token: str, vertex_count: int, path: str | Path, line: int) -> int:
    """One face corner (`v`, `v/vt`, `v//vn`, `v/vt/vn`) → 0-based vertex index.

    Negative indices count back from the vertices read so far; positive ones are checked against
    the final vertex count once the whole file is read (forward references are allowed)."""
    head = token.split("/", 1)[0]
    digits = head[1:] if head[:1] in ("+", "-") else head
    if not (digits.isascii() and digits.isdigit()):
        raise file_error(path, f"bad face vertex '{token}' (no integer index)", line)
    k = int(head)
    if k > 0:
        return k - 1
    if k < 0:
        if vertex_count + k < 0:
            raise file_error(
                path,
                f"face vertex '{token}' refers before the first vertex ({vertex_count} so far)",
                line,
            )
        return vertex_count + k
    raise file_error(path, f"face vertex '{token}': index 0 (OBJ indices start at 1)", line)


def part_name(obj_name: str, group: str) -> str:
    """`object/group`, or "" when the file names neither."""
    return f"{obj_name}/{group}" if obj_name or group else ""


def parse_obj_polygons(text: str, path: str | Path) -> ObjPolygons:
    """Parse OBJ text into untriangulated polygons; errors name `path` and the 1-based line.

    A part starts at a face whenever the (object, group, material) in effect differs from the
    part opened last; `usemtl` with no name means no material. Lines starting with `#` are
    comments, and a trailing `# comment` ends a `v` or `f` line (names may hold `#`), as in
    the Rust reader.
    """
    coords: list[str] = []
    v_lines: list[int] = []
    sizes: list[int] = []
    flat: list[int] = []
    f_lines: list[int] = []
    part_names: list[str] = []
    part_materials: list[str | None] = []
    part_starts: list[int] = []
    state: tuple[str, str, str | None] = ("", "", None)
    open_state: tuple[str, str, str | None] | None = None
    for n, raw in enumerate(text.splitlines(), start=1):
        parts = raw.split()
        if not parts:
            continue
        key = parts[0]
        if "#" in raw and key in ("v", "f", "fo"):
            parts = raw.split("#", 1)[0].split()  # a trailing comment ends the data
        if key == "v":
            if len(parts) < 4:
                raise file_error(path, f"vertex with {len(parts) - 1} coordinates (need 3)", n)
            coords.extend(parts[1:4])
            v_lines.append(n)
        elif key == "f" or key == "fo":
            corners: list[int] | None = None
            if raw.isascii() and "_" not in raw:  # fast path: int() then takes what OBJ does
                try:
                    corners = [int(t.split("/", 1)[0]) - 1 for t in parts[1:]]
                except ValueError:
                    corners = None
                if corners and min(corners) < 0:
                    corners = None  # negative (relative) or zero indices
            if corners is None:
                nv = len(v_lines)
                corners = [_parse_index(t, nv, path, n) for t in parts[1:]]
            flat.extend(corners)
            if len(parts) < 4:
                raise file_error(path, f"face with {len(parts) - 1} vertices (need 3)", n)
            if state != open_state:
                part_names.append(part_name(state[0], state[1]))
                part_materials.append(state[2])
                part_starts.append(len(sizes))
                open_state = state
            sizes.append(len(parts) - 1)
            f_lines.append(n)
        elif key == "o":
            state = (raw.strip()[1:].strip(), state[1], state[2])
        elif key == "g":
            state = (state[0], " ".join(parts[1:]), state[2])
        elif key == "usemtl":
            state = (state[0], state[1], raw.strip()[6:].strip() or None)
        # vt, vn, vp, s, mtllib, l, p, comments and anything unknown are ignored

    if any("_" in c for c in coords):  # Python's float() takes 1_0; OBJ (and Rust) do not
        i = next(i for i, c in enumerate(coords) if "_" in c)
        raise file_error(path, f"bad vertex coordinate '{coords[i]}'", v_lines[i // 3])
    try:
        positions64 = np.array(coords, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        for i in range(len(v_lines)):
            for c in coords[3 * i : 3 * i + 3]:
                try:
                    float(c)
                except ValueError:
                    raise file_error(path, f"bad vertex coordinate '{c}'", v_lines[i]) from None
        raise  # pragma: no cover - np.array failed but every float() succeeded
    bad = np.flatnonzero(~np.isfinite(positions64).all(axis=1))
    if bad.size:
        raise file_error(path, "vertex coordinate is NaN or infinite", v_lines[int(bad[0])])
    big = np.flatnonzero((np.abs(positions64) > np.finfo(np.float32).max).any(axis=1))
    if big.size:
        raise file_error(path, "vertex coordinate overflows 32-bit float", v_lines[int(big[0])])

    sizes_a = np.array(sizes, dtype=np.int64)
    indices = np.array(flat, dtype=np.int64)
    lines = np.array(f_lines, dtype=np.int64)
    nv = positions64.shape[0]
    if indices.size and indices.max() >= nv:
        corner = int(np.flatnonzero(indices >= nv)[0])
        face = int(np.searchsorted(np.cumsum(sizes_a), corner, side="right"))
        raise file_error(
            path,
            f"face vertex {int(indices[corner]) + 1} is past the last vertex ({nv} vertices)",
            int(lines[face]),
        )
    return ObjPolygons(
        positions=positions64,
        sizes=sizes_a,
        indices=indices,
        lines=lines,
        part_names=part_names,
        part_materials=part_materials,
        part_starts=part_starts,
    )


def _read_text(path: str | Path) -> str:
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise file_error(path, f"cannot read the file ({e.strerror or e})") from None
    return data.decode("utf-8", errors="replace")


def load_obj_polygons(path: str | Path) -> ObjPolygons:
    """Read an OBJ file's vertices and untriangulated polygons (see `parse_obj_polygons`)."""
    return parse_obj_polygons(_read_text(path), path)


def polygons_to_mesh(poly: ObjPolygons, path: str | Path) -> Mesh:
    """Fan-split the polygons and turn part runs into `Part`s (empty parts dropped)."""
    triangles = _fan_triangles(poly.sizes, poly.indices)
    tri_before = np.concatenate([[0], np.cumsum(poly.sizes - 2)]).astype(np.int64)
    parts: list[Part] = []
    starts = [*poly.part_starts, int(poly.sizes.size)]
    for j, name in enumerate(poly.part_names):
        first = int(tri_before[starts[j]])
        count = int(tri_before[starts[j + 1]]) - first
        if count > 0:
            parts.append(Part(name, poly.part_materials[j], first, count))
    mesh = Mesh(positions=poly.positions.astype(np.float32), triangles=triangles, parts=parts)
    mesh.validate(str(path))
    return mesh


def parse_obj(text: str, path: str | Path) -> Mesh:
    """Parse OBJ text; `path` names the source in error messages."""
    return polygons_to_mesh(parse_obj_polygons(text, path), path)


def load_obj(path: str | Path) -> Mesh:
    """Load an OBJ file as a triangle mesh in the file's own vertex order."""
    return parse_obj(_read_text(path), path)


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


__all__ = [
    "ObjPolygons",
    "load_obj",
    "load_obj_polygons",
    "parse_obj",
    "parse_obj_polygons",
    "polygons_to_mesh",
    "write_obj",
]
