"""Sub-meshes: a face region cut out of a full character mesh, and the way back. The pieces
and regions are the faceret library's (`faceret::io::region` through `faceret_py`), so `fit`
cuts a character out of a file exactly as `faceret run` finds it again.

A `Region` holds the sub-mesh (vertices in ascending full-mesh order, so relative order and
landmark order are kept) and `to_full`, the full-mesh index of each region vertex.

`pieces` lists a file's meshes as its user sees them (glTF meshes, OBJ objects/groups);
`select_part` is what the commands that work on one character mesh (`fit`, `landmarks`) call
to get it: the part named on the command line, or the mesh that carries the morph targets.
It stays here, with `PartChoice` and `vertex_components`: they are the trainer's own (what
`fit` says it picked, landmark indices between a file and its part, the anchored method's
floating pieces), built on the library's pieces and regions.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import FaceretError
from .mesh import Mesh
from .native import library, mesh_arg, mesh_from_dict, translated


@dataclass
class Region:
    """A sub-mesh and, for each of its vertices, the vertex index in the full mesh (ascending)."""

    mesh: Mesh
    to_full: NDArray[np.int64]  # (R,)

    def write_back(
        self, full_positions: ArrayLike, region_positions: ArrayLike
    ) -> NDArray[np.float32]:
        """A copy of `full_positions` (..., V, 3) with the region's vertices replaced by
        `region_positions` (..., R, 3); leading (frame) dimensions broadcast."""
        full = np.array(full_positions, dtype=np.float32, copy=True)
        region = np.asarray(region_positions, dtype=np.float32)
        if full.ndim < 2 or full.shape[-1] != 3:
            raise FaceretError(f"write_back: full positions must be (..., V, 3), got {full.shape}")
        if region.ndim < 2 or region.shape[-2:] != (self.to_full.size, 3):
            raise FaceretError(
                f"write_back: region positions must be (..., {self.to_full.size}, 3), "
                f"got {region.shape}"
            )
        if self.to_full.size and self.to_full[-1] >= full.shape[-2]:
            raise FaceretError(
                f"write_back: the region refers to vertex {int(self.to_full[-1])} but the full "
                f"mesh has {full.shape[-2]} vertices"
            )
        try:
            full[..., self.to_full, :] = region
        except ValueError as e:
            raise FaceretError(f"write_back: shapes {full.shape} and {region.shape}: {e}") from None
        return full

    def full_to_region(self, full_index: int) -> int | None:
        """The region index of a full-mesh vertex, or None when the region lacks it."""
        i = int(np.searchsorted(self.to_full, full_index))
        if i < self.to_full.size and int(self.to_full[i]) == full_index:
            return i
        return None

    def to_region(self, full_positions: ArrayLike) -> NDArray[np.float32]:
        """The region's vertices of `full_positions` (..., V, 3)."""
        return np.asarray(full_positions, np.float32)[..., self.to_full, :]


def _region(found: tuple[dict[str, Any], NDArray[np.int64]]) -> Region:
    mesh, to_full = found
    return Region(mesh=mesh_from_dict(mesh), to_full=to_full)


@translated
def select_parts(mesh: Mesh, names: str | Iterable[str]) -> Region:
    """The triangles of every part one of `names` matches (its name, the object or group of an
    OBJ `object/group` name, its material, a glTF primitive's mesh or node name; exactly) and
    the vertices they use. Fails, listing what the file has, when none matches."""
    wanted = [names] if isinstance(names, str) else list(names)
    return _region(library().select_parts(mesh_arg(mesh), wanted))


@translated
def matching_parts(mesh: Mesh, names: Sequence[str]) -> list[int]:
    """The indices of the parts `select_parts` takes for `names`."""
    return list(library().matching_parts(mesh_arg(mesh), list(names)))


@translated
def select_component(mesh: Mesh, vertex: int | None = None) -> Region:
    """The connected component containing `vertex`, or the one with the most vertices
    (ties: the one with the smallest vertex index)."""
    if vertex is not None and not 0 <= vertex < 2**32:
        raise FaceretError(
            f"face region: vertex {vertex} is past the last vertex ({mesh.vertex_count} vertices)"
        )
    return _region(library().select_component(mesh_arg(mesh), vertex))


@dataclass
class Piece:
    """One mesh of a file as its user sees it: a glTF mesh as one node instances it (all its
    primitives), or an OBJ object/group (all its material runs). `Piece` of region.rs, with
    how many of its morph targets move it."""

    name: str  # glTF: the mesh's name (`mesh{i}` without one); OBJ: the `object/group` name
    node: str | None  # glTF: the instancing node's name, if it has one
    parts: list[int] = field(default_factory=list)  # indices into Mesh.parts
    vertices: int = 0  # glTF: the primitives' vertex counts summed; OBJ: the vertices used
    triangles: int = 0
    morph_targets: list[int] = field(default_factory=list)  # glTF: the mesh's own, in order
    moving_targets: int = 0  # of `morph_targets`, those that move one of its vertices


@translated
def pieces(mesh: Mesh) -> list[Piece]:
    """The pieces of a mesh in file order (see `Piece`)."""
    return [Piece(**p) for p in library().pieces(mesh_arg(mesh))]


@translated
def face_piece(mesh: Mesh) -> int | None:
    """The piece a face most likely is: the one whose vertices the most morph targets move
    (then the most vertices, then the first). None when the file has a single piece or none
    that a morph target moves: the whole mesh is meant."""
    found: int | None = library().face_piece(mesh_arg(mesh))
    return found


@translated
def select_piece(mesh: Mesh, piece: Piece) -> Region:
    """The region of one piece."""
    return _region(library().select_piece(mesh_arg(mesh), piece.name, list(piece.parts)))


def vertex_components(mesh: Mesh) -> NDArray[np.int64]:
    """Component label of every vertex (the smallest vertex index of its component);
    vertices on no triangle are their own component."""
    parent = np.arange(mesh.vertex_count, dtype=np.int64)
    t = mesh.triangles
    u = np.concatenate([t[:, 0], t[:, 1]])
    v = np.concatenate([t[:, 1], t[:, 2]])
    while True:
        pu = parent[u]
        pv = parent[v]
        lo = np.minimum(pu, pv)
        hi = np.maximum(pu, pv)
        diff = lo != hi
        if not diff.any():
            return parent
        np.minimum.at(parent, hi[diff], lo[diff])  # hook roots onto smaller roots
        while True:  # pointer jumping until every vertex points at its root
            nxt = parent[parent]
            if np.array_equal(nxt, parent):
                break
            parent = nxt


@dataclass
class PartChoice:
    """What `select_part` picked. `mesh` is the character mesh to work on; `description` says
    what was picked, for the user; `region` maps its vertices to the file's (None: the whole
    file). Landmark files hold the file's vertex indices (docs/training.md): `to_part` and
    `to_file` convert."""

    mesh: Mesh
    description: str
    region: Region | None = None
    label: str = ""  # e.g. "mesh 'AvatarHead'", for messages

    def to_file(self, part_indices: ArrayLike) -> NDArray[np.int64]:
        """File vertex indices of vertices of `mesh`."""
        idx = np.asarray(part_indices, np.int64)
        return idx if self.region is None else self.region.to_full[idx]

    def to_part(self, file_indices: Sequence[int], context: str) -> list[int]:
        """Vertices of `mesh` for file vertex indices; an error naming `context` for one that
        is not in the part."""
        if self.region is None:
            return [int(i) for i in file_indices]
        out: list[int] = []
        for i in file_indices:
            r = self.region.full_to_region(int(i)) if int(i) >= 0 else None
            if r is None:
                raise FaceretError(
                    f"{context}: landmark vertex {i} is not in {self.label} (landmark files "
                    "hold the vertex indices of the whole file)"
                )
            out.append(r)
        return out


def _counts(vertices: int, targets: int) -> str:
    shown = f"{vertices:,} vertices"
    if targets:
        shown += f", {targets:,} morph target" + ("s" if targets > 1 else "")
    return shown


def _restrict_targets(sub: Mesh, full: Mesh, parts: list[int]) -> Mesh:
    """A glTF selection keeps the morph targets its meshes have (not every merged name)."""
    sources = [full.parts[p].gltf for p in parts]
    if not sources or any(s is None for s in sources):
        return sub
    keep = sorted({t for s in sources if s is not None for t in s.targets})
    sub.morph_names = [sub.morph_names[t] for t in keep]
    sub.morph_deltas = np.ascontiguousarray(sub.morph_deltas[keep])
    return sub


def select_part(
    mesh: Mesh,
    names: str | Sequence[str] | None,
    file: str | Path,
    option: str = "--part",
) -> PartChoice:
    """The character mesh in `mesh` (read from `file`): the parts `names` match (glTF mesh or
    node, OBJ object or group, material, as `faceret tables --part`), or without names the
    piece that carries the morph targets (`face_piece`), or the whole file when it has one
    mesh or none with moving targets. The description names what was picked and, for a
    default pick among several meshes, the others and the `option` that picks another."""
    name = Path(file).name
    found = pieces(mesh)
    if names:
        wanted = [names] if isinstance(names, str) else list(names)
        region = select_parts(mesh, wanted)
        chosen = matching_parts(mesh, wanted)
        sub = _restrict_targets(region.mesh, mesh, chosen)
        kind = "mesh" if all(w in {p.name for p in found} for w in wanted) else "part"
        label = f"{kind} " + ", ".join(repr(w) for w in wanted)
        counts = _counts(sub.vertex_count, len(sub.morph_names))
        return PartChoice(sub, f"using {label} ({counts}) of {name}", region, label)
    pick = face_piece(mesh)
    if pick is None:
        counts = _counts(mesh.vertex_count, len(mesh.morph_names))
        if len(found) == 1:
            label = f"mesh '{found[0].name}'"
            return PartChoice(mesh, f"using {label} ({counts}) of {name}", None, label)
        what = f"all {len(found)} meshes" if found else "all"
        reason = "; none has morph targets that move it" if len(found) > 1 else ""
        return PartChoice(mesh, f"using {what} of {name} ({counts}){reason}", None, name)
    piece = found[pick]
    region = select_piece(mesh, piece)
    sub = _restrict_targets(region.mesh, mesh, piece.parts)
    label = f"mesh '{piece.name}'"
    others = [
        f"'{p.name}' ({_counts(p.vertices, p.moving_targets)})"
        for i, p in enumerate(found)
        if i != pick
    ]
    shown = ", ".join(others[:8]) + (f" and {len(others) - 8} more" if len(others) > 8 else "")
    description = (
        f"using {label} ({_counts(sub.vertex_count, len(sub.morph_names))}) of {name}, the one "
        f"with the morph targets; other meshes: {shown} ({option} NAME picks another)"
    )
    return PartChoice(sub, description, region, label)


__all__ = [
    "PartChoice",
    "Piece",
    "Region",
    "face_piece",
    "matching_parts",
    "pieces",
    "select_component",
    "select_part",
    "select_parts",
    "select_piece",
    "vertex_components",
]
