"""Landmark pooling tables (paper §III-B) in the form the network consumes; bit-identical to
crates/faceret/src/tables.rs (see that file's header for the definitions)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import FaceretError

# The most neighbours one vertex may have (MAX_NEIGHBOURS in tables.rs, which explains it):
# real face meshes stay far below (the ICT-FaceKit head: 32, the demo pair: 8), while one huge
# fan-split polygon would make the padded tables quadratic in the mesh.
MAX_NEIGHBOURS = 256


@dataclass
class NeighborTable:
    """Row i: i itself, then its neighbours ascending, padded with (i, 0.0) to `width`."""

    indices: NDArray[np.int64]  # (N, width)
    weights: NDArray[np.float32]  # (N, width)

    @property
    def width(self) -> int:
        return int(self.indices.shape[1])

    @staticmethod
    def from_edges(n: int, edges: NDArray[np.int64]) -> NeighborTable:
        """From unique undirected (low, high) edges; Kipf weights 1/sqrt((d_i+1)(d_j+1)).
        Refuses a node with more than `MAX_NEIGHBOURS` neighbours (before allocating)."""
        e = np.asarray(edges, np.int64).reshape(-1, 2)
        if e.size and (e.min() < 0 or e.max() >= n):
            raise FaceretError(f"neighbour table: an edge is not a pair of the {n} nodes")
        degree = np.bincount(e.ravel(), minlength=n)
        over = np.flatnonzero(degree > MAX_NEIGHBOURS)
        if over.size:
            v = int(over[0])
            raise FaceretError(
                f"pooling tables: vertex {v} has {int(degree[v])} neighbours, more than the "
                f"{MAX_NEIGHBOURS} faceret takes (the neighbour tables are padded to the most "
                "neighbours of any vertex): split the huge polygon it is a corner of into "
                "smaller faces"
            )
        directed = np.concatenate([e, e[:, ::-1]])
        order = np.lexsort((directed[:, 1], directed[:, 0]))
        directed = directed[order]
        width = 1 + (int(degree.max()) if n else 0)
        indices = np.repeat(np.arange(n, dtype=np.int64)[:, None], width, axis=1)
        weights = np.zeros((n, width), np.float32)
        deg1 = degree.astype(np.float64) + 1.0
        weights[:, 0] = (1.0 / np.sqrt(deg1 * deg1)).astype(np.float32)
        start = np.concatenate([[0], np.cumsum(degree)[:-1]])
        slot = np.arange(directed.shape[0]) - start[directed[:, 0]] + 1
        rows, cols = directed[:, 0], directed[:, 1]
        indices[rows, slot] = cols
        weights[rows, slot] = (1.0 / np.sqrt(deg1[rows] * deg1[cols])).astype(np.float32)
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
    def compute(
        positions: NDArray[np.float32], edges: NDArray[np.int64], landmarks: NDArray[np.int64]
    ) -> PoolingTables:
        n = int(positions.shape[0])
        lm = np.asarray(landmarks, np.int64)
        if lm.size == 0:
            raise FaceretError("pooling tables: no landmarks")
        if lm.min() < 0 or lm.max() >= n:
            bad = int(lm[(lm < 0) | (lm >= n)][0])
            raise FaceretError(
                f"pooling tables: landmark vertex {bad} is past the mesh ({n} vertices)"
            )
        e = np.asarray(edges, np.int64).reshape(-1, 2)
        if e.size and (e.min() < 0 or e.max() >= n or (e[:, 0] >= e[:, 1]).any()):
            raise FaceretError("pooling tables: edges must be (low, high) pairs of mesh vertices")
        # before the assignment, as in Rust: a vertex with too many neighbours fails fast
        mesh_neighbors = NeighborTable.from_edges(n, e)
        assignment = assign_regions(positions, e, lm)
        sizes = np.bincount(assignment, minlength=lm.size)
        empty = np.flatnonzero(sizes == 0)
        if empty.size:
            k = int(empty[0])
            raise FaceretError(
                f"pooling tables: landmark {k} (vertex {lm[k]}) owns no vertex: "
                "another landmark is the same vertex"
            )
        pool_weights = (1.0 / sizes.astype(np.float64))[assignment].astype(np.float32)
        adjacency = pooled_adjacency(assignment, e)
        upper = adjacency[adjacency[:, 0] < adjacency[:, 1]][:, :2]
        return PoolingTables(
            landmarks=lm,
            assignment=assignment,
            region_sizes=sizes.astype(np.int64),
            pool_weights=pool_weights,
            pooled_adjacency=adjacency,
            mesh_neighbors=mesh_neighbors,
            pooled_neighbors=NeighborTable.from_edges(lm.size, upper),
        )


UNREACHABLE = 2**32 - 1  # hop count standing for "not connected" (u32::MAX in Rust)


def assign_regions(
    positions: NDArray[np.float32], edges: NDArray[np.int64], landmarks: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Nearest landmark per vertex in f64 (x, y, z summed in order). Exact ties (coincident
    inner-lip landmarks of a closed mouth) go to the landmark fewer mesh edges away, then to
    the lower landmark index."""
    p = positions.astype(np.float64)
    a = p[landmarks]
    out = np.empty(p.shape[0], np.int64)
    # tied vertices and their best squared distance: the tied landmarks are found again from
    # it, so memory stays a few bytes a vertex whatever the ties (a million coincident vertices
    # tie every landmark everywhere)
    tied_vertices: list[NDArray[np.int64]] = []
    tied_best: list[NDArray[np.float64]] = []
    chunk = 4096  # bounds the (chunk, K) distance matrix
    for s in range(0, p.shape[0], chunk):
        d = _squared_distances(p[s : s + chunk], a)
        out[s : s + chunk] = np.argmin(d, axis=1)
        best = d.min(axis=1)
        rows = np.flatnonzero((d == best[:, None]).sum(axis=1) > 1)
        if rows.size:
            tied_vertices.append(rows + s)
            tied_best.append(best[rows])
    if tied_vertices:
        _break_ties_by_hops(
            p, edges, landmarks, np.concatenate(tied_vertices), np.concatenate(tied_best), out
        )
    return out


def _squared_distances(q: NDArray[np.float64], a: NDArray[np.float64]) -> NDArray[np.float64]:
    """(len(q), len(a)) squared distances, x, y, z summed in order (as the Rust side)."""
    dx = q[:, None, 0] - a[None, :, 0]
    dy = q[:, None, 1] - a[None, :, 1]
    dz = q[:, None, 2] - a[None, :, 2]
    return dx * dx + dy * dy + dz * dz


def _break_ties_by_hops(
    p: NDArray[np.float64],
    edges: NDArray[np.int64],
    landmarks: NDArray[np.int64],
    vertices: NDArray[np.int64],
    best: NDArray[np.float64],
    out: NDArray[np.int64],
) -> None:
    """Each tied vertex goes to the landmark at its best distance fewest hops away, then the
    lower landmark index: landmarks in index order, one hop-distance array at a time."""
    indptr, neighbors = adjacency_csr(p.shape[0], edges)
    best_hops = np.full(vertices.size, np.iinfo(np.int64).max, np.int64)
    q = p[vertices]
    for k in range(landmarks.size):
        at_best = _squared_distances(q, p[landmarks[k : k + 1]])[:, 0] == best
        if not at_best.any():
            continue
        hops = hop_distances(indptr, neighbors, int(landmarks[k]))[vertices]
        better = at_best & (hops < best_hops)  # strictly: the lower index keeps an equal count
        best_hops[better] = hops[better]
        out[vertices[better]] = k


def adjacency_csr(n: int, edges: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    e = np.asarray(edges, np.int64).reshape(-1, 2)
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    order = np.argsort(src, kind="stable")
    indptr = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n))])
    return indptr, dst[order]


def hop_distances(
    indptr: NDArray[np.int64], neighbors: NDArray[np.int64], source: int
) -> NDArray[np.int64]:
    """Breadth-first edge counts from `source`; UNREACHABLE off its component."""
    n = indptr.size - 1
    dist = np.full(n, UNREACHABLE, np.int64)
    dist[source] = 0
    frontier = np.array([source], np.int64)
    level = 0
    while frontier.size:
        level += 1
        starts, ends = indptr[frontier], indptr[frontier + 1]
        counts = ends - starts
        offsets = np.repeat(starts - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        reached = np.unique(neighbors[offsets])
        frontier = reached[dist[reached] == UNREACHABLE]
        dist[frontier] = level
    return dist


def pooled_adjacency(assignment: NDArray[np.int64], edges: NDArray[np.int64]) -> NDArray[np.int64]:
    """P A Pᵀ for the symmetric 0/1 adjacency of `edges`, as sorted (row, col, count)."""
    ka, kb = assignment[edges[:, 0]], assignment[edges[:, 1]]
    k = int(assignment.max()) + 1 if assignment.size else 1
    keys = np.concatenate([ka * k + kb, kb * k + ka])
    uniq, counts = np.unique(keys, return_counts=True)
    return np.stack([uniq // k, uniq % k, counts], axis=1).astype(np.int64)
