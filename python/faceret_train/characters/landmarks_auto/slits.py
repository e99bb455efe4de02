"""The mouth and eye slits: the template's slits drawn onto the mesh's open ones, corner to corner,
and the side of an open slit each vertex is on (`slit_sides`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from ..remesh import boundary_edges, boundary_loops
from .geometry import F64, I64, edges_of
from .surface import Surface


def _ordered_loop(loop: I64, directed: dict[int, int]) -> I64 | None:
    """The loop's vertices in boundary order, or None where the boundary is not one cycle."""
    start = int(loop[0])
    order = [start]
    while len(order) <= len(loop):
        nxt = directed.get(order[-1])
        if nxt is None:
            return None
        if nxt == start:
            break
        order.append(nxt)
    return np.asarray(order, np.int64) if len(order) == len(loop) else None


def _adjacency(triangles: I64, n: int) -> sparse.csr_matrix:
    e = edges_of(triangles, n)
    ones = np.ones(len(e), bool)
    a = sparse.csr_matrix((ones, (e[:, 0], e[:, 1])), shape=(n, n))
    return (a + a.T).tocsr()


def _grow(adjacency: sparse.csr_matrix, seeds: list[I64], rings: int) -> I64:
    """Multi-source breadth-first labels: each vertex within `rings` edges of a seed set takes
    the index of the set that reaches it first (ties to the first set), −1 elsewhere."""
    label = np.full(adjacency.shape[0], -1, np.int64)
    fronts = []
    for k, seed in enumerate(seeds):
        free = seed[label[seed] < 0]
        label[free] = k
        fronts.append(free)
    for _ in range(rings):
        new_fronts = []
        for k, front in enumerate(fronts):
            reach = np.unique(adjacency[front].indices) if front.size else front
            reach = reach[label[reach] < 0]
            label[reach] = k
            new_fronts.append(reach)
        fronts = new_fronts
    return label


def _arc_parameters(
    points: F64, adjacency: sparse.csr_matrix, order: I64, rings: int = 4
) -> tuple[NDArray[np.bool_], F64, I64]:
    """Per vertex of an ordered slit loop: on the upper arc?, and its arc-length position from
    the right corner (smallest x) to the left one (largest x), 0..1; and per mesh vertex near
    the slit its side, +1 upper (lip or lid), −1 lower, 0 neither. Which arc is upper is read
    from the surface beyond it (`rings` edges), not the rim itself: a lip that curls inwards
    (ICT's) hangs its rim below the other's."""
    xy = points[order, :2]
    right, left = int(np.argmin(xy[:, 0])), int(np.argmax(xy[:, 0]))
    n = len(order)
    t = np.zeros(n)
    arcs = []
    for a, b, reverse in ((right, left, False), (left, right, True)):
        idx = [(a + k) % n for k in range((b - a) % n + 1)]
        seg = np.linalg.norm(np.diff(xy[idx], axis=0), axis=1)
        u = np.r_[0.0, np.cumsum(seg)] / max(float(seg.sum()), 1e-30)
        t[idx] = 1.0 - u if reverse else u
        arcs.append(np.asarray(idx[1:-1], np.int64))
    label = _grow(adjacency, [order[arcs[0]], order[arcs[1]]], rings)
    heights = [points[label == k, 1].mean() if (label == k).any() else 0.0 for k in (0, 1)]
    first_is_upper = heights[0] >= heights[1]
    upper = np.zeros(n, bool)
    upper[arcs[0] if first_is_upper else arcs[1]] = True
    upper[[right, left]] = True  # the corners belong to both arcs; t is 0 or 1 there anyway
    side = np.zeros(len(points), np.int64)
    side[label == 0] = 1 if first_is_upper else -1
    side[label == 1] = -1 if first_is_upper else 1
    return upper, t, side


def _arc_point(
    points: F64, order: I64, upper_arc: NDArray[np.bool_], t: F64, upper: bool, at: float
) -> F64:
    sel = np.flatnonzero(upper_arc == upper)
    corners = [int(np.argmin(t)), int(np.argmax(t))]
    sel = np.union1d(sel, corners)
    if sel.size < 2:
        sel = np.arange(len(order))
    ts = t[sel]
    o = np.argsort(ts)
    xy = points[order[sel[o]], :2]
    return np.array([np.interp(at, ts[o], xy[:, 0]), np.interp(at, ts[o], xy[:, 1])])


def paired_slits(
    template_points: F64, template_triangles: I64, target_points: F64, target_triangles: I64
) -> list[tuple[I64, F64]]:
    """Each template slit (mouth, eyes: boundary loops but the outer one) with the target's slit
    nearest to it of a similar size: (template rim vertices, their goals in the front view), a
    goal the target rim's point at the same arc-length position between the corners, so the
    corners meet the corners."""
    t_loops = _slit_loops(template_triangles, len(template_points))
    x_loops = _slit_loops(target_triangles, len(target_points))
    t_dir = {int(a): int(b) for a, b in boundary_edges(template_triangles, len(template_points))}
    t_adj = _adjacency(template_triangles, len(template_points))
    x_adj = _adjacency(target_triangles, len(target_points))
    x_dir = {int(a): int(b) for a, b in boundary_edges(target_triangles, len(target_points))}
    out: list[tuple[I64, F64]] = []
    used: set[int] = set()
    for loop in t_loops:
        centre = template_points[loop].mean(axis=0)
        extent = float(np.ptp(template_points[loop, 0]))
        best, best_d = -1, 0.5
        for k, x_loop in enumerate(x_loops):
            x_extent = float(np.ptp(target_points[x_loop, 0]))
            dist = float(np.linalg.norm(target_points[x_loop].mean(axis=0) - centre))
            if k not in used and 0.4 < x_extent / extent < 2.5 and dist < best_d:
                best, best_d = k, dist
        if best < 0:
            continue
        t_order = _ordered_loop(loop, t_dir)
        x_order = _ordered_loop(x_loops[best], x_dir)
        if t_order is None or x_order is None:
            continue
        used.add(best)
        t_upper, t_t, _ = _arc_parameters(template_points, t_adj, t_order)
        x_upper, x_t, _ = _arc_parameters(target_points, x_adj, x_order)
        goals = np.array(
            [
                _arc_point(target_points, x_order, x_upper, x_t, bool(up), float(at))
                for up, at in zip(t_upper, t_t, strict=True)
            ]
        )
        out.append((t_order, goals))
    return out


def _slit_loops(triangles: I64, n: int) -> list[I64]:
    """The boundary loops of a face except its largest (the outer rim)."""
    loops = boundary_loops(triangles, n)
    return [np.asarray(loop, np.int64) for loop in loops[1:]]


def slit_sides(surface: Surface) -> I64:
    """Per vertex: +1 above an open slit (upper lip or lid), −1 below, 0 away from slits."""
    n = len(surface.positions)
    directed = {int(a): int(b) for a, b in boundary_edges(surface.triangles, n)}
    adjacency = _adjacency(surface.triangles, n)
    side = np.zeros(n, np.int64)
    for loop in _slit_loops(surface.triangles, n):
        order = _ordered_loop(loop, directed)
        if order is None or len(order) < 4:
            continue
        _, _, near = _arc_parameters(surface.positions, adjacency, order)
        side[side == 0] = near[side == 0]
    return side
