"""Landmark pooling tables (paper §III-B) in the form the network consumes, computed by the
faceret library (`faceret::tables` through `faceret_py`; crates/faceret/src/tables.rs defines
them): the trainer exports exactly the tables the engine computes on load.

`tests/vectors/` keeps the tables of fixed meshes, so a change of the definition is seen.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .native import edges_arg, library, limit, points_arg, translated

# The most neighbours one vertex may have (MAX_NEIGHBOURS in tables.rs, which explains it):
# real face meshes stay far below (the ICT-FaceKit head: 32, the demo pair: 8), while one huge
# fan-split polygon would make the padded tables quadratic in the mesh.
MAX_NEIGHBOURS = limit("MAX_NEIGHBOURS", 256)


@dataclass
class NeighborTable:
    """Row i: i itself, then its neighbours ascending, padded with (i, 0.0) to `width`."""

    indices: NDArray[np.int64]  # (N, width)
    weights: NDArray[np.float32]  # (N, width)

    @property
    def width(self) -> int:
        return int(self.indices.shape[1])

    @staticmethod
    @translated
    def from_edges(n: int, edges: NDArray[np.int64]) -> NeighborTable:
        """From unique undirected (low, high) edges; Kipf weights 1/sqrt((d_i+1)(d_j+1)).
        Refuses a node with more than `MAX_NEIGHBOURS` neighbours (before allocating)."""
        indices, weights = library().neighbor_table(int(n), edges_arg(edges))
        return NeighborTable(indices=indices, weights=weights)


@dataclass
class PoolingTables:
    landmarks: NDArray[np.int64]  # (K,)
    assignment: NDArray[np.int64]  # (V,) region of each vertex; also the unpooling map
    region_sizes: NDArray[np.int64]  # (K,)
    pool_weights: NDArray[np.float32]  # (V,) 1/|region of v|
    pooled_adjacency: NDArray[np.int64]  # (E, 3) sorted (row, col, count) of P A Pᵀ
    mesh_neighbors: NeighborTable
    pooled_neighbors: NeighborTable

    @staticmethod
    @translated
    def compute(
        positions: NDArray[np.float32], edges: NDArray[np.int64], landmarks: NDArray[np.int64]
    ) -> PoolingTables:
        """All tables of a rest mesh (`positions`, unique (low, high) `edges` as from
        `Mesh.edges`) and its landmarks; fails when a landmark is past the mesh or a region
        would be empty (two landmarks on one vertex)."""
        t = library().pooling_tables(
            points_arg(positions), edges_arg(edges), [int(i) for i in np.ravel(landmarks)]
        )
        return PoolingTables(
            landmarks=t["landmarks"],
            assignment=t["assignment"],
            region_sizes=t["region_sizes"],
            pool_weights=t["pool_weights"],
            pooled_adjacency=t["pooled_adjacency"],
            mesh_neighbors=NeighborTable(*t["mesh_neighbors"]),
            pooled_neighbors=NeighborTable(*t["pooled_neighbors"]),
        )


@translated
def assign_regions(
    positions: NDArray[np.float32], edges: NDArray[np.int64], landmarks: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Nearest landmark per vertex in f64 (x, y, z summed in order). Exact ties (coincident
    inner-lip landmarks of a closed mouth) go to the landmark fewer mesh edges away, then to
    the lower landmark index."""
    return library().assign_regions(
        points_arg(positions), edges_arg(edges), [int(i) for i in np.ravel(landmarks)]
    )


__all__ = ["MAX_NEIGHBOURS", "NeighborTable", "PoolingTables", "assign_regions"]
