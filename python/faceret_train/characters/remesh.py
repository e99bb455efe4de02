"""Re-meshing a blendshape rig to a target vertex count: deformation-sensitive quadric decimation
by half-edge collapses, so the result keeps a subset of the original vertices.

Every step removes one vertex `u` by collapsing it onto a neighbour `v`, which keeps its
position. The new mesh's vertices are therefore original vertices, and the rest shape, every
expression shape and every landmark carry over by plain vertex correspondence: no projection
onto the surface, which would be ambiguous where the rims of the mouth and eye slits touch.

The collapse cost is Garland & Heckbert's quadric error, summed over poses (the rest shape and
rest + each morph target, after Mohr & Gleicher's deformation-sensitive decimation), so the
mesh stays dense where the expressions deform it. Boundaries are kept: a boundary vertex only
slides along a boundary edge, interior edges between two boundary vertices never collapse (that
would bridge a slit), boundary edges carry extra constraint planes, and no boundary loop drops
below `min_loop` vertices. Each collapse must keep the mesh manifold (link condition), flip no
triangle in any pose and leave no sliver in the rest pose. Protected vertices (the landmarks)
are never removed. The result is deterministic; `seed` jitters the costs for another topology.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from ..core.errors import FaceretError


@dataclass
class Decimation:
    """`kept`: the surviving original vertex indices, ascending (new vertex i is `kept[i]`);
    `triangles`: the new triangles in new indices, original winding."""

    kept: NDArray[np.int64]
    triangles: NDArray[np.int64]

    @property
    def vertex_count(self) -> int:
        return int(self.kept.size)


def unique_edges(triangles: NDArray[np.integer], vertex_count: int) -> NDArray[np.int64]:
    """(E, 2) unique undirected edges (low, high), sorted."""
    t = np.asarray(triangles, np.int64)
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    n = max(int(vertex_count), 1)
    keys = np.unique(e[:, 0] * n + e[:, 1])
    return np.stack([keys // n, keys % n], axis=1)


def boundary_edges(triangles: NDArray[np.integer], vertex_count: int) -> NDArray[np.int64]:
    """(B, 2) directed boundary edges (a, b) as they run in their one triangle."""
    t = np.asarray(triangles, np.int64)
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    n = max(int(vertex_count), 1)
    low = np.minimum(directed[:, 0], directed[:, 1])
    high = np.maximum(directed[:, 0], directed[:, 1])
    keys = low * n + high
    uniq, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return directed[counts[inverse] == 1]


def boundary_loops(triangles: NDArray[np.integer], vertex_count: int) -> list[list[int]]:
    """The boundary's connected components (vertex lists), largest first."""
    edges = boundary_edges(triangles, vertex_count)
    adjacency: dict[int, list[int]] = {}
    for a, b in edges.tolist():
        adjacency.setdefault(a, []).append(b)
        adjacency.setdefault(b, []).append(a)
    seen: set[int] = set()
    loops: list[list[int]] = []
    for start in sorted(adjacency):
        if start in seen:
            continue
        seen.add(start)
        loop = [start]
        stack = [start]
        while stack:
            x = stack.pop()
            for y in adjacency[x]:
                if y not in seen:
                    seen.add(y)
                    loop.append(y)
                    stack.append(y)
        loops.append(loop)
    loops.sort(key=lambda loop: (-len(loop), loop[0]))
    return loops


def _scatter_rows(
    out: NDArray[np.float64], index: NDArray[np.int64], rows: NDArray[np.float64]
) -> None:
    """out[index[i]] += rows[i] (repeated indices summed), by sorting and np.add.reduceat."""
    if index.size == 0:
        return
    order = np.argsort(index, kind="stable")
    sorted_index = index[order]
    starts = np.flatnonzero(np.r_[True, sorted_index[1:] != sorted_index[:-1]])
    out[sorted_index[starts]] += np.add.reduceat(rows[order], starts, axis=0)


def _plane_rows(plane: NDArray[np.float64], weight: NDArray[np.float64]) -> NDArray[np.float64]:
    """(n, K, 4) planes and (n, K) weights → (n, K·16) flat weighted outer products."""
    kp = weight[..., None, None] * plane[..., :, None] * plane[..., None, :]
    return kp.reshape(plane.shape[0], -1)


def _plane_quadrics(x: NDArray[np.float64], triangles: NDArray[np.int64]) -> NDArray[np.float64]:
    """(V, K·16): each vertex's sum of its triangles' area-weighted planes, per pose
    (`x` is (V, K, 3))."""
    p0 = x[triangles[:, 0]]
    cross = _cross(x[triangles[:, 1]] - p0, x[triangles[:, 2]] - p0)  # (T, K, 3)
    length = np.sqrt((cross * cross).sum(-1))
    normal = cross / np.maximum(length, 1e-30)[..., None]
    plane = np.concatenate([normal, -(normal * p0).sum(-1, keepdims=True)], axis=-1)
    rows = _plane_rows(plane, 0.5 * length)
    q = np.zeros((x.shape[0], rows.shape[1]))
    for c in range(3):
        _scatter_rows(q, triangles[:, c], rows)
    return q


def _boundary_quadrics(
    x: NDArray[np.float64], triangles: NDArray[np.int64], weight: float
) -> NDArray[np.float64]:
    """(V, K·16): planes through each boundary edge, perpendicular to its triangle, weighted
    by `weight` · edge length², added to both ends."""
    v, k = x.shape[:2]
    q = np.zeros((v, k * 16))
    edges = boundary_edges(triangles, v)
    if edges.size == 0:
        return q
    t = np.asarray(triangles, np.int64)
    directed = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    third = np.concatenate([t[:, 2], t[:, 0], t[:, 1]])
    lookup = {(a, b): c for (a, b), c in zip(directed.tolist(), third.tolist(), strict=True)}
    opposite = np.array([lookup[(a, b)] for a, b in edges.tolist()], np.int64)
    pa = x[edges[:, 0]]
    e = x[edges[:, 1]] - pa
    m = _cross(e, _cross(e, x[opposite] - pa))
    m /= np.maximum(np.sqrt((m * m).sum(-1)), 1e-30)[..., None]
    plane = np.concatenate([m, -(m * pa).sum(-1, keepdims=True)], axis=-1)
    rows = _plane_rows(plane, weight * (e * e).sum(-1))
    for end in range(2):
        _scatter_rows(q, edges[:, end], rows)
    return q


def _max_stretch(poses: NDArray[np.float64], triangles: NDArray[np.int64]) -> NDArray[np.float64]:
    """(K,): per pose, the largest edge length ratio pose / rest over the mesh's edges."""
    e = unique_edges(triangles, poses.shape[1])
    length = np.sqrt(((poses[:, e[:, 0]] - poses[:, e[:, 1]]) ** 2).sum(-1))  # (K, E)
    return (length / np.maximum(length[:1], 1e-30)).max(axis=1)


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cross product over the last axis (np.cross without its per-call overhead)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _quality(
    p0: NDArray[np.float64], p1: NDArray[np.float64], p2: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Triangle normals (unnormalised, length 2·area) and compactness 4√3·area / Σ edge²."""
    n = _cross(p1 - p0, p2 - p0)
    double_area = np.sqrt((n * n).sum(-1))
    s = ((p1 - p0) ** 2).sum(-1) + ((p2 - p1) ** 2).sum(-1) + ((p0 - p2) ** 2).sum(-1)
    return n, 2.0 * np.sqrt(3.0) * double_area / np.maximum(s, 1e-30)


class _Collapser:
    def __init__(
        self,
        poses: NDArray[np.float64],
        triangles: NDArray[np.int64],
        protected: NDArray[np.int64],
        pose_weights: NDArray[np.float64],
        boundary_weight: float,
        regularisation: float,
        min_quality: float,
        max_normal_turn_deg: float,
        min_loop: int,
        jitter: NDArray[np.float64] | None,
    ) -> None:
        self.vertex_count = poses.shape[1]
        v = self.vertex_count
        self.tris: list[list[int]] = triangles.tolist()
        self.alive_tri = np.ones(len(triangles), bool)
        self.alive = np.ones(v, bool)
        self.protected = np.zeros(v, bool)
        self.protected[protected] = True
        self.faces: list[set[int]] = [set() for _ in range(v)]
        for f, (a, b, c) in enumerate(self.tris):
            self.faces[a].add(f)
            self.faces[b].add(f)
            self.faces[c].add(f)
        self.loop_of = np.full(v, -1, np.int64)
        loops = boundary_loops(triangles, v)
        for i, loop in enumerate(loops):
            self.loop_of[loop] = i
        self.loop_size = [len(loop) for loop in loops]
        self.min_loop = min_loop
        self.min_quality = min_quality
        self.cos_turn = float(np.cos(np.radians(max_normal_turn_deg)))
        self.jitter = jitter
        self.max_stretch = _max_stretch(poses, triangles)

        k = poses.shape[0]
        x = np.ascontiguousarray(poses.transpose(1, 0, 2))  # (V, K, 3)
        self.x = x
        # quadrics vertex-major and flat: a collapse cost is the dot product of Q_u + Q_v with
        # the flat outer products h_v h_vᵀ of v's homogeneous positions in every pose
        q = _plane_quadrics(x, triangles) + _boundary_quadrics(x, triangles, boundary_weight)
        # a small point quadric |y - p_u|² in the rest pose keeps collapses short (and the mesh
        # even) where the surface is flat in every pose
        p = x[:, 0]
        normals, _ = _quality(p[triangles[:, 0]], p[triangles[:, 1]], p[triangles[:, 2]])
        mean_area = 0.5 * float(np.sqrt((normals * normals).sum(-1)).mean())
        point = np.zeros((v, 4, 4))
        point[:, 0, 0] = point[:, 1, 1] = point[:, 2, 2] = 1.0
        point[:, :3, 3] = -p
        point[:, 3, :3] = -p
        point[:, 3, 3] = (p * p).sum(-1)
        q = q.reshape(v, k, 16)
        q[:, 0] += regularisation * mean_area * point.reshape(v, 16)
        q *= pose_weights[None, :, None]
        self.q = np.ascontiguousarray(q.reshape(v, k * 16))
        homo = np.concatenate([x, np.ones((v, k, 1))], axis=-1)
        self.outer = (homo[..., :, None] * homo[..., None, :]).reshape(v, k * 16)
        self.version = np.zeros(v, np.int64)
        self.heap: list[tuple[float, int, int, int]] = []

    # --- topology ------------------------------------------------------------------------
    def neighbours(self, u: int) -> set[int]:
        out: set[int] = set()
        for f in self.faces[u]:
            out.update(self.tris[f])
        out.discard(u)
        return out

    def valid(self, u: int, v: int) -> bool:
        if not (self.alive[u] and self.alive[v]) or self.protected[u]:
            return False
        shared = self.faces[u] & self.faces[v]
        if not shared:
            return False
        if self.loop_of[u] >= 0:
            # a boundary vertex only slides along its boundary, and loops keep a few vertices
            if len(shared) != 1 or self.loop_of[v] != self.loop_of[u]:
                return False
            if self.loop_size[int(self.loop_of[u])] <= self.min_loop:
                return False
        elif len(shared) != 2:
            return False
        # link condition: the common neighbours are exactly the shared triangles' third vertices
        opposite: set[int] = set()
        for f in shared:
            opposite.update(self.tris[f])
        opposite -= {u, v}
        nu = self.neighbours(u)
        nv = self.neighbours(v)
        if (nu & nv) != opposite:
            return False
        # the edges the collapse creates may stretch no more in any pose than the worst edge
        # of the original mesh does (an edge across a slit whose rims touch would)
        fresh = np.fromiter(nu - nv - {v}, np.int64)
        if fresh.size:
            span = self.x[fresh] - self.x[v]  # (n, K, 3)
            length = np.sqrt((span * span).sum(-1))
            if np.any(length > self.max_stretch * length[:, :1]):
                return False
        moved = [f for f in self.faces[u] if f not in shared]
        if not moved:
            return False
        tri = np.array([self.tris[f] for f in moved], np.int64)  # (k, 3)
        x = self.x  # (V, K, 3)
        a, b, c = x[tri[:, 0]], x[tri[:, 1]], x[tri[:, 2]]  # (k, K, 3)
        pv = x[v]
        is_u = tri == u
        a2 = np.where(is_u[:, 0, None, None], pv, a)
        b2 = np.where(is_u[:, 1, None, None], pv, b)
        c2 = np.where(is_u[:, 2, None, None], pv, c)
        n_before, q_before = _quality(a[:, 0], b[:, 0], c[:, 0])
        n_after, q_after = _quality(a2[:, 0], b2[:, 0], c2[:, 0])
        if np.any(q_after < np.minimum(self.min_quality, q_before)):
            return False  # a sliver in the rest pose
        n_before = _cross(b - a, c - a)
        n_after = _cross(b2 - a2, c2 - a2)
        dot = (n_before * n_after).sum(-1)
        norms = np.sqrt((n_before * n_before).sum(-1) * (n_after * n_after).sum(-1))
        return not np.any(dot <= self.cos_turn * norms)  # no flip or sharp turn in any pose

    # --- costs ---------------------------------------------------------------------------
    def push(self, vertices: list[int]) -> None:
        us: list[int] = []
        vs: list[int] = []
        for u in vertices:
            if not self.alive[u] or self.protected[u]:
                continue
            for v in self.neighbours(u):
                us.append(u)
                vs.append(v)
        if not us:
            return
        u_arr = np.asarray(us, np.int64)
        v_arr = np.asarray(vs, np.int64)
        chunk = 2048
        costs = []
        for s in range(0, u_arr.size, chunk):
            uc, vc = u_arr[s : s + chunk], v_arr[s : s + chunk]
            costs.append(np.einsum("ij,ij->i", self.q[uc] + self.q[vc], self.outer[vc]))
        cost = np.maximum(np.concatenate(costs), 0.0)
        if self.jitter is not None:
            cost = cost * self.jitter[u_arr]
        version = self.version[u_arr].tolist()
        heap = self.heap
        for entry in zip(cost.tolist(), us, vs, version, strict=True):
            heapq.heappush(heap, entry)

    def collapse(self, u: int, v: int) -> None:
        for f in list(self.faces[u]):
            tri = self.tris[f]
            if v in tri:
                self.alive_tri[f] = False
                for w in tri:
                    if w != u:
                        self.faces[w].discard(f)
            else:
                tri[tri.index(u)] = v
                self.faces[v].add(f)
        self.faces[u] = set()
        self.alive[u] = False
        if self.loop_of[u] >= 0:
            self.loop_size[int(self.loop_of[u])] -= 1
        self.q[v] += self.q[u]
        touched = [v, *self.neighbours(v)]
        for w in touched:
            self.version[w] += 1
        self.push(touched)

    def run(self, target: int, progress: bool) -> None:
        self.push(list(range(self.vertex_count)))
        remaining = self.vertex_count
        bar = tqdm(
            total=remaining - target, desc="decimate", unit="vtx", disable=not progress, leave=False
        )
        while remaining > target and self.heap:
            _, u, v, stamp = heapq.heappop(self.heap)
            if stamp != self.version[u] or not self.valid(u, v):
                continue
            self.collapse(u, v)
            remaining -= 1
            bar.update(1)
        bar.close()
        if remaining > target:
            raise FaceretError(
                f"decimation: stopped at {remaining} vertices, no valid collapse left "
                f"(target {target}; boundaries, landmarks and triangle quality are kept)"
            )


def decimate(
    poses: NDArray[np.floating],
    triangles: NDArray[np.integer],
    target_vertices: int,
    *,
    protected: NDArray[np.integer] | None = None,
    pose_weights: NDArray[np.floating] | None = None,
    boundary_weight: float = 100.0,
    regularisation: float = 0.1,
    min_quality: float = 0.2,
    max_normal_turn_deg: float = 75.0,
    min_loop: int = 8,
    seed: int | None = None,
    progress: bool = False,
) -> Decimation:
    """Decimate the mesh `triangles` over `poses` ((K, V, 3): rest first, then rest + each
    morph target, or (V, 3) for one pose) to `target_vertices` vertices.

    `protected` vertices are never removed; `pose_weights` (K,) weight each pose's quadric (by
    default 1 each); `seed` scales each vertex's costs by a random factor in [1, 1.25) for an
    alternative topology (None: no jitter).
    """
    x = np.asarray(poses, np.float64)
    if x.ndim == 2:
        x = x[None]
    if x.ndim != 3 or x.shape[2] != 3:
        raise FaceretError(f"decimation: poses must be (K, V, 3), got {x.shape}")
    t = np.asarray(triangles, np.int64)
    v = x.shape[1]
    if t.ndim != 2 or t.shape[1] != 3 or t.size == 0 or t.min() < 0 or t.max() >= v:
        raise FaceretError("decimation: triangles must be (T, 3) indices into the vertices")
    used = np.zeros(v, bool)
    used[t.reshape(-1)] = True
    if not used.all():
        raise FaceretError(
            f"decimation: {int((~used).sum())} vertices belong to no triangle (first "
            f"{int(np.flatnonzero(~used)[0])})"
        )
    edge_use = np.unique(
        np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1),
        axis=0,
        return_counts=True,
    )[1]
    if edge_use.max(initial=0) > 2:
        raise FaceretError("decimation: the mesh is not manifold (an edge has > 2 triangles)")
    prot = np.zeros(0, np.int64) if protected is None else np.asarray(protected, np.int64)
    if prot.size and (prot.min() < 0 or prot.max() >= v):
        raise FaceretError("decimation: a protected vertex is not a vertex of the mesh")
    if not 3 <= target_vertices <= v:
        raise FaceretError(
            f"decimation: target {target_vertices} vertices is not between 3 and {v} (the mesh)"
        )
    if target_vertices < np.unique(prot).size:
        raise FaceretError(
            f"decimation: target {target_vertices} is below the {np.unique(prot).size} "
            "protected vertices"
        )
    w = np.ones(x.shape[0]) if pose_weights is None else np.asarray(pose_weights, np.float64)
    if w.shape != (x.shape[0],) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise FaceretError(f"decimation: pose_weights must be {x.shape[0]} non-negative numbers")
    jitter = None
    if seed is not None:
        jitter = 1.0 + 0.25 * np.random.default_rng(seed).random(v)
    c = _Collapser(
        x,
        t,
        prot,
        w,
        boundary_weight,
        regularisation,
        min_quality,
        max_normal_turn_deg,
        min_loop,
        jitter,
    )
    c.run(int(target_vertices), progress)
    kept = np.flatnonzero(c.alive).astype(np.int64)
    new_index = np.full(v, -1, np.int64)
    new_index[kept] = np.arange(kept.size)
    tris = new_index[np.asarray(c.tris, np.int64)[c.alive_tri]]
    if (tris < 0).any():  # pragma: no cover - a bookkeeping bug, not bad input
        raise FaceretError("decimation: internal error (a triangle refers to a removed vertex)")
    return Decimation(kept=kept, triangles=tris)


def nearest_distinct(
    points: NDArray[np.floating], candidates: NDArray[np.floating]
) -> NDArray[np.int64]:
    """For each point in order, the nearest candidate not yet taken (ties: lowest index)."""
    c = np.asarray(candidates, np.float64)
    if len(points) > len(c):
        raise FaceretError(f"{len(points)} points but only {len(c)} candidate vertices")
    taken = np.zeros(len(c), bool)
    out = np.empty(len(points), np.int64)
    for i, p in enumerate(np.asarray(points, np.float64)):
        d = np.sum((c - p) ** 2, axis=1)
        d[taken] = np.inf
        j = int(np.argmin(d))
        taken[j] = True
        out[i] = j
    return out


def edge_stretch(
    rest: NDArray[np.floating], posed: NDArray[np.floating], triangles: NDArray[np.integer]
) -> tuple[float, float]:
    """(max edge length ratio posed / rest, max edge elongation posed − rest) over the edges."""
    e = unique_edges(triangles, len(rest))
    r = np.asarray(rest, np.float64)
    p = np.asarray(posed, np.float64)
    l0 = np.linalg.norm(r[e[:, 0]] - r[e[:, 1]], axis=1)
    l1 = np.linalg.norm(p[e[:, 0]] - p[e[:, 1]], axis=1)
    return float(np.max(l1 / np.maximum(l0, 1e-12))), float(np.max(l1 - l0))


__all__ = [
    "Decimation",
    "boundary_edges",
    "boundary_loops",
    "decimate",
    "edge_stretch",
    "nearest_distinct",
    "unique_edges",
]
