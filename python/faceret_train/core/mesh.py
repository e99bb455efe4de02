"""The in-memory mesh and animation every loader produces: crates/faceret/src/mesh.rs's, as numpy
arrays (`native.mesh_from_dict` fills them from the library's)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import FaceretError


@dataclass(frozen=True)
class GltfSource:
    """The glTF node, mesh and primitive a part was read from (mirrors `GltfSource` in
    crates/faceret/src/mesh.rs): positions = transform · POSITION, deltas = its linear part ·
    target POSITION, so a world-space offset d goes back into the file as linear⁻¹ · d."""

    node: int
    node_name: str | None
    mesh: int
    mesh_name: str | None
    primitive: int
    skin: int | None
    first_vertex: int  # the primitive's vertices: first_vertex .. + vertex_count of the file
    vertex_count: int
    transform: tuple[float, ...]  # 16 numbers, column-major as glTF writes matrices
    targets: tuple[int, ...]  # per morph target of the glTF mesh: its index in morph_names

    @property
    def mesh_label(self) -> str:
        """The mesh's name, or `mesh{index}` when it has none."""
        return self.mesh_name or f"mesh{self.mesh}"

    def matrix(self) -> NDArray[np.float64]:
        """`transform` as a 4×4 matrix acting on column vectors."""
        return np.asarray(self.transform, np.float64).reshape(4, 4).T


@dataclass
class Part:
    """A named run of triangles: an OBJ object/group/material run or a glTF primitive."""

    name: str
    material: str | None
    first_triangle: int
    triangle_count: int
    gltf: GltfSource | None = None  # where a glTF primitive came from (None for OBJ)


@dataclass
class Mesh:
    """Triangle mesh in the file's own vertex order, with optional morph targets."""

    positions: NDArray[np.float32]  # (V, 3)
    triangles: NDArray[np.int64]  # (T, 3)
    parts: list[Part] = field(default_factory=list)
    morph_names: list[str] = field(default_factory=list)
    morph_deltas: NDArray[np.float32] = field(
        default_factory=lambda: np.zeros((0, 0, 3), np.float32)
    )  # (M, V, 3)

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def triangle_count(self) -> int:
        return int(self.triangles.shape[0])

    def validate(self, context: str) -> None:
        """Non-empty, finite, indices in range, morph targets the size of the mesh."""
        if self.vertex_count == 0:
            raise FaceretError(f"{context}: the mesh has no vertices")
        if self.triangle_count == 0:
            raise FaceretError(f"{context}: the mesh has no triangles")
        bad = np.flatnonzero(~np.isfinite(self.positions).all(axis=1))
        if bad.size:
            raise FaceretError(f"{context}: vertex {bad[0]} has a non-finite coordinate")
        if self.triangles.min() < 0 or self.triangles.max() >= self.vertex_count:
            raise FaceretError(
                f"{context}: a triangle refers past the last vertex ({self.vertex_count} vertices)"
            )
        if len(self.morph_names) and self.morph_deltas.shape[1:] != (self.vertex_count, 3):
            raise FaceretError(f"{context}: morph targets do not match the vertex count")

    def blend(self, weights: NDArray[np.float32]) -> NDArray[np.float32]:
        """Rest positions plus weighted morph targets; `weights` is (M,) or (F, M)."""
        w = np.asarray(weights, np.float32)
        return self.positions + np.tensordot(w, self.morph_deltas, axes=(-1, 0))

    def edges(self) -> NDArray[np.int64]:
        """Unique undirected edges (low, high) of the triangulation, sorted."""
        t = self.triangles
        e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        e = e[e[:, 0] != e[:, 1]]
        e = np.sort(e, axis=1).astype(np.int64)
        # One int64 key per edge: 1-D unique is far faster than unique(axis=0).
        n = max(self.vertex_count, 1)
        keys = np.unique(e[:, 0] * n + e[:, 1])
        return np.stack([keys // n, keys % n], axis=1)


@dataclass
class Animation:
    """Frames at a fixed rate: morph weights (`curve_names` + `weights`) or vertex `shapes`."""

    name: str
    fps: float
    curve_names: list[str] | None = None
    weights: NDArray[np.float32] | None = None  # (F, K)
    shapes: NDArray[np.float32] | None = None  # (F, V, 3)

    @property
    def frame_count(self) -> int:
        if self.weights is not None:
            return int(self.weights.shape[0])
        if self.shapes is not None:
            return int(self.shapes.shape[0])
        return 0
