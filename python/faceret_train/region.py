"""Sub-meshes: a face region cut out of a full character mesh, and the way back
(mirrors crates/faceret/src/io/region.rs).

A `Region` holds the sub-mesh (vertices in ascending full-mesh order, so relative order and
landmark order are kept) and `to_full`, the full-mesh index of each region vertex.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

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
    `object/group` name; a name without `/` is all object), or its material. Exact match."""
    obj, _, group = part.name.partition("/")
    return any(
        n == part.name or (n != "" and n in (obj, group)) or n == part.material for n in names
    )


def available_names(mesh: Mesh) -> list[str]:
    """Part names and materials, each once, in mesh order."""
    out: list[str] = []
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
            f"face region: no part or material named {', '.join(repr(n) for n in wanted)}; "
            f"the mesh has parts/materials {listed}"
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


__all__ = [
    "Region",
    "available_names",
    "part_matches",
    "select_component",
    "select_parts",
    "subset_triangles",
    "vertex_components",
]
