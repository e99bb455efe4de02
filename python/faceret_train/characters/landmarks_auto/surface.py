"""The surface landmarks go on (step 2): vertices welded by position, small separate pieces
dropped, the optional part kept."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...core.errors import FaceretError
from ...core.mesh import Mesh
from ...core.region import Region, vertex_components
from ...core.region import select_part as shared_select_part
from .geometry import F64, I64, boundary_mask, vertex_normals

# components smaller than this share of the largest one's area are not the face
MIN_COMPONENT_AREA = 0.1


@dataclass
class Surface:
    """The registration target: welded vertices (each with a file vertex index), triangles,
    normals, boundary flags; positions in faceret's axes (`rotation` applied)."""

    positions: F64
    triangles: I64
    normals: F64
    boundary: NDArray[np.bool_]
    to_file: I64  # each welded vertex's (lowest) vertex index in the file
    rotation: F64
    dropped_components: int = 0

    def rotated(self, rotation: F64) -> Surface:
        """The same surface in other axes (`rotation` relative to the file's)."""
        turn = rotation @ self.rotation.T
        return Surface(
            self.positions @ turn.T,
            self.triangles,
            self.normals @ turn.T,
            self.boundary,
            self.to_file,
            rotation,
            self.dropped_components,
        )


def select_part(mesh: Mesh, part: str | None) -> Region:
    """The face part of `mesh`: the parts `part` names, else the mesh that carries the morph
    targets — the same pick as `fit` (`faceret_train.core.region.select_part`)."""
    choice = shared_select_part(mesh, part, "the mesh", "--part")
    if choice.region is None:
        return Region(mesh=mesh, to_full=np.arange(mesh.vertex_count, dtype=np.int64))
    return choice.region


def build_surface(positions: F64, triangles: I64, to_file: I64, rotation: F64) -> Surface:
    """Weld by position, keep the large components, compute normals and boundary flags."""
    p = np.asarray(positions, np.float64)
    diag = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    if not diag > 0:
        raise FaceretError("the mesh has no extent (all vertices at one point)")
    keys = np.round(p / (1e-6 * diag)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    welded_tris = inverse[np.asarray(triangles, np.int64)]
    ok = (
        (welded_tris[:, 0] != welded_tris[:, 1])
        & (welded_tris[:, 1] != welded_tris[:, 2])
        & (welded_tris[:, 0] != welded_tris[:, 2])
    )
    welded_tris = welded_tris[ok]
    wp = p[first]
    # the lowest file index of each welded vertex
    lowest = np.full(len(first), np.iinfo(np.int64).max, np.int64)
    np.minimum.at(lowest, inverse, np.asarray(to_file, np.int64))
    if len(welded_tris) == 0:
        raise FaceretError("the mesh has no triangles with an area")
    labels = vertex_components(
        Mesh(positions=wp.astype(np.float32), triangles=welded_tris.astype(np.int64))
    )
    tri_label = labels[welded_tris[:, 0]]
    area = 0.5 * np.linalg.norm(
        np.cross(
            wp[welded_tris[:, 1]] - wp[welded_tris[:, 0]],
            wp[welded_tris[:, 2]] - wp[welded_tris[:, 0]],
        ),
        axis=1,
    )
    comp, comp_of_tri = np.unique(tri_label, return_inverse=True)
    comp_area = np.bincount(comp_of_tri, weights=area)
    big = comp_area >= MIN_COMPONENT_AREA * comp_area.max()
    keep_tri = big[comp_of_tri]
    used = np.unique(welded_tris[keep_tri])
    remap = np.full(len(wp), -1, np.int64)
    remap[used] = np.arange(used.size)
    tris = remap[welded_tris[keep_tri]]
    sp = wp[used] @ rotation.T
    return Surface(
        positions=sp,
        triangles=tris,
        normals=vertex_normals(sp, tris),
        boundary=boundary_mask(tris, used.size),
        to_file=lowest[used],
        rotation=rotation,
        dropped_components=int((~big).sum()),
    )
