"""Sub-meshes: a face region cut out of a full character mesh, and the way back
(mirrors crates/faceret/src/io/region.rs).

A `Region` holds the sub-mesh (vertices in ascending full-mesh order, so relative order and
landmark order are kept) and `to_full`, the full-mesh index of each region vertex.

`pieces` lists a file's meshes as its user sees them (glTF meshes, OBJ objects/groups);
`select_part` is what the commands that work on one character mesh (`fit`, `landmarks`) call
to get it: the part named on the command line, or the mesh that carries the morph targets.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import FaceretError
from .mesh import Mesh, Part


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


def _triangle_parts(mesh: Mesh) -> NDArray[np.int64]:
    """Part index of each triangle (-1 where no part covers it)."""
    owner = np.full(mesh.triangle_count, -1, np.int64)
    for j, part in enumerate(mesh.parts):
        owner[part.first_triangle : part.first_triangle + part.triangle_count] = j
    return owner


def subset_triangles(mesh: Mesh, keep: NDArray[np.bool_], context: str) -> Region:
    """The region made of the triangles where `keep` is true, with the vertices they use."""
    if not keep.any():
        raise FaceretError(f"{context}: the mesh has no triangles")
    tris = mesh.triangles[keep]
    to_full = np.unique(tris).astype(np.int64)
    remap = np.full(mesh.vertex_count, -1, np.int64)
    remap[to_full] = np.arange(to_full.size)
    owner = _triangle_parts(mesh)[keep]
    parts: list[Part] = []
    for j, part in enumerate(mesh.parts):
        rows = np.flatnonzero(owner == j)
        if rows.size:
            parts.append(Part(part.name, part.material, int(rows[0]), int(rows.size)))
    if len(mesh.morph_names):
        deltas = mesh.morph_deltas[:, to_full]
    else:
        deltas = np.zeros((0, to_full.size, 3), np.float32)
    sub = Mesh(
        positions=mesh.positions[to_full],
        triangles=remap[tris],
        parts=parts,
        morph_names=list(mesh.morph_names),
        morph_deltas=deltas,
    )
    sub.validate(context)
    return Region(mesh=sub, to_full=to_full)


def part_matches(part: Part, names: list[str]) -> bool:
    """Whether one of `names` equals the part's name, its object or group component (of an OBJ
    `object/group` name; a name without `/` is all object), its material, or for a glTF
    primitive its mesh's name (`mesh{i}` for an unnamed one) or its node's name. Exact match."""
    obj, _, group = part.name.partition("/")
    mesh = part.gltf.mesh_label if part.gltf else None
    node = part.gltf.node_name if part.gltf else None
    return any(
        n == part.name
        or (n != "" and n in (obj, group))
        or n == part.material
        or n == mesh
        or (node is not None and n == node)
        for n in names
    )


def available_names(mesh: Mesh) -> list[str]:
    """glTF mesh and node names, then part names and materials, each once, in file order."""
    out: list[str] = []
    if any(p.gltf for p in mesh.parts):
        for piece in pieces(mesh):
            for n in (piece.name, piece.node):
                if n is not None and n not in out:
                    out.append(n)
    for part in mesh.parts:
        for n in (part.name, part.material):
            if n is not None and n not in out:
                out.append(n)
    return out


def select_parts(mesh: Mesh, names: str | Iterable[str]) -> Region:
    """The triangles of every part matching one of `names` (see `part_matches`) and the
    vertices they use. Fails, listing the mesh's part names and materials, when none matches."""
    wanted = [names] if isinstance(names, str) else list(names)
    keep = np.zeros(mesh.triangle_count, bool)
    for part in mesh.parts:
        if part_matches(part, wanted):
            keep[part.first_triangle : part.first_triangle + part.triangle_count] = True
    if not keep.any():
        have = available_names(mesh)
        listed = ", ".join(repr(n) for n in have) if have else "(the mesh has no parts)"
        raise FaceretError(
            f"face region: no mesh, node, part or material named "
            f"{', '.join(repr(n) for n in wanted)}; the file has {listed}"
        )
    return subset_triangles(mesh, keep, "face region")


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


def select_component(mesh: Mesh, vertex: int | None = None) -> Region:
    """The connected component containing `vertex`, or the one with the most vertices
    (ties: the one with the smallest vertex index)."""
    labels = vertex_components(mesh)
    if vertex is None:
        used = np.zeros(mesh.vertex_count, bool)
        used[mesh.triangles.ravel()] = True
        counts = np.bincount(labels[used], minlength=mesh.vertex_count)
        label = int(np.argmax(counts))
    else:
        if not 0 <= vertex < mesh.vertex_count:
            raise FaceretError(
                f"face region: vertex {vertex} is past the last vertex "
                f"({mesh.vertex_count} vertices)"
            )
        if not (mesh.triangles == vertex).any():
            raise FaceretError(f"face region: vertex {vertex} belongs to no triangle")
        label = int(labels[vertex])
    keep = labels[mesh.triangles[:, 0]] == label
    return subset_triangles(mesh, keep, "face region")


@dataclass
class Piece:
    """One mesh of a file as its user sees it: a glTF mesh as one node instances it (all its
    primitives), or an OBJ object/group (all its material runs). Mirrors `Piece` in region.rs."""

    name: str  # glTF: the mesh's name (`mesh{i}` without one); OBJ: the `object/group` name
    node: str | None  # glTF: the instancing node's name, if it has one
    parts: list[int] = field(default_factory=list)  # indices into Mesh.parts
    vertices: int = 0  # glTF: the primitives' vertex counts summed; OBJ: the vertices used
    triangles: int = 0
    morph_targets: list[int] = field(default_factory=list)  # glTF: the mesh's own, in order


def pieces(mesh: Mesh) -> list[Piece]:
    """The pieces of a mesh in file order (see `Piece`)."""
    out: list[Piece] = []
    index: dict[tuple[object, ...], int] = {}
    for p, part in enumerate(mesh.parts):
        src = part.gltf
        key: tuple[object, ...] = ("gltf", src.node, src.mesh) if src else ("obj", part.name)
        if key not in index:
            index[key] = len(out)
            out.append(
                Piece(
                    name=src.mesh_label if src else part.name,
                    node=src.node_name if src else None,
                )
            )
        piece = out[index[key]]
        piece.parts.append(p)
        piece.triangles += part.triangle_count
        if src:
            piece.vertices += src.vertex_count
            piece.morph_targets += [t for t in src.targets if t not in piece.morph_targets]
    for piece in out:
        if piece.vertices == 0:
            piece.vertices = int(_used_vertices(mesh, piece.parts).size)
    return out


def _part_triangles(mesh: Mesh, parts: list[int]) -> NDArray[np.bool_]:
    keep = np.zeros(mesh.triangle_count, bool)
    for p in parts:
        part = mesh.parts[p]
        keep[part.first_triangle : part.first_triangle + part.triangle_count] = True
    return keep


def _used_vertices(mesh: Mesh, parts: list[int]) -> NDArray[np.int64]:
    return np.unique(mesh.triangles[_part_triangles(mesh, parts)]).astype(np.int64)


def moving_targets(mesh: Mesh, piece: Piece) -> int:
    """How many of the piece's morph targets move at least one of its vertices."""
    if not piece.morph_targets:
        return 0
    used = _used_vertices(mesh, piece.parts)
    deltas = mesh.morph_deltas[piece.morph_targets][:, used]
    return int((deltas != 0).any(axis=(1, 2)).sum())


def face_piece(mesh: Mesh, found: list[Piece]) -> int | None:
    """The piece a face most likely is: the one whose vertices the most morph targets move
    (then the most vertices, then the first). None when the file has a single piece or none
    that a morph target moves: the whole mesh is meant. As `face_piece` in region.rs."""
    if len(found) < 2:
        return None
    best: tuple[int, tuple[int, int]] | None = None
    for i, piece in enumerate(found):
        score = (moving_targets(mesh, piece), piece.vertices)
        if score[0] > 0 and (best is None or score > best[1]):
            best = (i, score)
    return None if best is None else best[0]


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
        chosen = [p for p in range(len(mesh.parts)) if part_matches(mesh.parts[p], wanted)]
        sub = _restrict_targets(region.mesh, mesh, chosen)
        kind = "mesh" if all(w in {p.name for p in found} for w in wanted) else "part"
        label = f"{kind} " + ", ".join(repr(w) for w in wanted)
        counts = _counts(sub.vertex_count, len(sub.morph_names))
        return PartChoice(sub, f"using {label} ({counts}) of {name}", region, label)
    pick = face_piece(mesh, found)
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
        f"'{p.name}' ({_counts(p.vertices, moving_targets(mesh, p))})"
        for i, p in enumerate(found)
        if i != pick
    ]
    shown = ", ".join(others[:8]) + (f" and {len(others) - 8} more" if len(others) > 8 else "")
    description = (
        f"using {label} ({_counts(sub.vertex_count, len(sub.morph_names))}) of {name}, the one "
        f"with the morph targets; other meshes: {shown} ({option} NAME picks another)"
    )
    return PartChoice(sub, description, region, label)


def select_piece(mesh: Mesh, piece: Piece) -> Region:
    """The region of one piece."""
    return subset_triangles(mesh, _part_triangles(mesh, piece.parts), f"mesh '{piece.name}'")


__all__ = [
    "PartChoice",
    "Piece",
    "Region",
    "available_names",
    "face_piece",
    "moving_targets",
    "part_matches",
    "pieces",
    "select_component",
    "select_part",
    "select_parts",
    "select_piece",
    "subset_triangles",
    "vertex_components",
]
