"""The demo characters' geometry: the face surface over the canonical disk, the two
triangulations (A a grid, B a jittered ring), the mouth slit cut through them, and the
character they make (`DemoCharacter`: canonical coordinates, lip sides, the mesh)."""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ...core.mesh import Mesh
from .fields import F64, gauss, mouth_line, smoothstep
from .params import FaceParams

# --------------------------------------------------------------------------- the surface


def _map_xy(p: FaceParams, u: F64, v: F64) -> tuple[F64, F64]:
    """The disk onto the face outline: a squarish forehead (superellipse), a tapered jaw, and
    the face below the nose stretched by `chin_stretch`."""
    av = np.clip(np.abs(v), 0.0, 0.999)
    n = np.where(v > 0, 2.6, 2.2)
    widen = (1.0 - av**n) ** (1.0 / n) / np.sqrt(1.0 - av * av)
    taper = 1.0 - p.jaw_taper * np.clip(-v, 0.0, None) ** 1.5
    x = p.half_width * u * widen * taper
    y = p.half_height * (v - p.chin_stretch * np.clip(-0.3 - v, 0.0, None) ** 2)
    return x, y


def _base_z(p: FaceParams, x: F64, y: F64) -> F64:
    rx = 1.12 * p.half_width
    ry = 1.9 * p.half_height
    return p.depth * (np.sqrt(np.clip(1.0 - (x / rx) ** 2 - (y / ry) ** 2, 1e-6, None)) - 1.0)


def _features_z(p: FaceParams, u: F64, v: F64) -> F64:
    au = np.abs(u)
    z = np.zeros_like(u)
    # brow ridge, arched, fading toward the temples
    brow_line = p.brow_v + 0.02 - 0.05 * u**2
    z += p.brow * np.exp(-(((v - brow_line) / 0.09) ** 2)) * np.exp(-((u / 0.6) ** 4))
    # eye sockets and the eyeballs in them
    for side in (-1.0, 1.0):
        z -= 1.4 * gauss(u, v, side * p.eye_u, p.eye_v + 0.015, 0.21, 0.13)
        z += 0.85 * gauss(u, v, side * p.eye_u, p.eye_v, 0.14, 0.08)
    # nose: a bridge rising from the root to the tip, the tip bulb, the wings
    root_v = p.eye_v + 0.06
    t = np.clip((root_v - v) / (root_v - p.nose_tip_v), 0.0, 1.0)
    onset = smoothstep(root_v + 0.12, root_v, v)
    width = (0.07 + 0.07 * t) * p.nose_width
    below_tip = np.clip(p.nose_tip_v - 0.01 - v, 0.0, None)
    height = p.nose * (0.12 * onset + 0.88 * t**1.4)
    z += height * np.exp(-((u / width) ** 2)) * np.exp(-((below_tip / 0.04) ** 2))
    z += 0.18 * p.nose * gauss(u, v, 0.0, p.nose_tip_v, 0.065 * p.nose_width, 0.055)
    for side in (-1.0, 1.0):
        wing_u = side * 0.11 * p.nose_width
        z += 0.3 * p.nose * gauss(u, v, wing_u, p.nose_tip_v - 0.035, 0.065, 0.055)
    # cheekbones and cheeks
    z += p.cheek * (gauss(au, v, 0.55, 0.02, 0.22, 0.16) + 0.4 * gauss(au, v, 0.42, -0.3, 0.2, 0.2))
    # the muzzle (dental arch), the lips, the groove under the lower lip, the chin
    z += 1.3 * np.exp(-((u / 0.5) ** 2) - ((v - p.mouth_v) / 0.3) ** 2)
    lip_profile = np.exp(-((u / (0.97 * p.mouth_w)) ** 4))
    z += 0.8 * p.lips * lip_profile * np.exp(-(((v - p.mouth_v - 0.045) / 0.04) ** 2))
    z += 1.0 * p.lips * lip_profile * np.exp(-(((v - p.mouth_v + 0.055) / 0.05) ** 2))
    z -= 0.3 * gauss(u, v, 0.0, p.mouth_v - 0.16, 0.25, 0.05)
    chin_v = -1.0 + 0.18 / (1.0 + p.chin_stretch)
    z += p.chin * gauss(u, v, 0.0, chin_v, 0.24, 0.12)
    return z


def surface(p: FaceParams, u: F64, v: F64, *, features: bool = True) -> F64:
    """Canonical (u, v) → (N, 3) positions in cm; `features=False` gives the bare skull dome."""
    u = np.asarray(u, np.float64)
    v = np.asarray(v, np.float64)
    x, y = _map_xy(p, u, v)
    z = _base_z(p, x, y)
    if features:
        z = z + _features_z(p, u, v)
    return np.stack([x, y, z], axis=-1)


# --------------------------------------------------------------------------- triangulations


def grid_mesh(cols: int, rows: int) -> tuple[F64, NDArray[np.int64]]:
    """A regular grid on the square mapped onto the unit disk (elliptical grid mapping), each
    quad split along its shorter diagonal."""
    s, t = np.meshgrid(np.linspace(-1.0, 1.0, cols), np.linspace(-1.0, 1.0, rows))
    u = s * np.sqrt(1.0 - t * t / 2.0)
    v = t * np.sqrt(1.0 - s * s / 2.0)
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    idx = np.arange(rows * cols).reshape(rows, cols)
    a = idx[:-1, :-1].ravel()
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    ac = np.linalg.norm(uv[a] - uv[c], axis=1)
    bd = np.linalg.norm(uv[b] - uv[d], axis=1)
    split_ac = ac <= bd + 1e-12
    tri = np.concatenate(
        [
            np.where(split_ac[:, None], np.stack([a, b, c], 1), np.stack([a, b, d], 1)),
            np.where(split_ac[:, None], np.stack([a, c, d], 1), np.stack([b, c, d], 1)),
        ]
    )
    return uv, _orient(uv, tri)


def ring_mesh(
    rings: int, spacing: float, aspect: float, centre: tuple[float, float], seed: int
) -> tuple[F64, NDArray[np.int64]]:
    """A polar triangulation of the unit disk: one centre vertex and `rings` jittered rings
    around `centre`, the vertex count of each ring set by its length (x stretched by
    `aspect`), neighbouring rings stitched by angle."""
    rng = np.random.default_rng(seed)
    c = np.asarray(centre, np.float64)
    points: list[F64] = [c[None, :]]
    ring_phi: list[F64] = [np.zeros(1)]
    for k in range(1, rings + 1):
        rho = k / rings
        dense = np.linspace(0.0, 2.0 * np.pi, 721)
        ring = c + rho * (np.stack([np.cos(dense), np.sin(dense)], 1) - c)
        length = float(np.sum(np.linalg.norm(np.diff(ring * [aspect, 1.0], axis=0), axis=1)))
        n = max(6, int(round(length / spacing)))
        start = rng.uniform(0.0, 1.0)
        jitter = rng.uniform(-0.22, 0.22, n)
        phi = 2.0 * np.pi * (np.arange(n) + start + jitter) / n
        r = np.full(n, rho)
        if k < rings:
            r = r + rng.uniform(-0.2, 0.2, n) / rings
        pts = c + r[:, None] * (np.stack([np.cos(phi), np.sin(phi)], 1) - c)
        points.append(pts)
        ring_phi.append(phi)
    offsets = np.cumsum([0] + [len(x) for x in points])
    tris: list[list[int]] = []
    for k in range(rings):
        inner = np.arange(offsets[k], offsets[k + 1])
        outer = np.arange(offsets[k + 1], offsets[k + 2])
        if k == 0:
            for j in range(len(outer)):
                tris.append([int(inner[0]), int(outer[j]), int(outer[(j + 1) % len(outer)])])
            continue
        tris.extend(_stitch(inner, ring_phi[k], outer, ring_phi[k + 1]))
    uv = np.concatenate(points)
    return uv, _orient(uv, np.asarray(tris, np.int64))


def _stitch(
    inner: NDArray[np.int64], phi_in: F64, outer: NDArray[np.int64], phi_out: F64
) -> list[list[int]]:
    """Triangles between two closed rings, advancing along whichever ring's next vertex comes
    first in angle."""
    base = min(float(phi_in[0]), float(phi_out[0]))
    a_in = np.concatenate([phi_in, phi_in[:1] + 2.0 * np.pi]) - base
    a_out = np.concatenate([phi_out, phi_out[:1] + 2.0 * np.pi]) - base
    ni, no = len(inner), len(outer)
    i = j = 0
    out: list[list[int]] = []
    while i < ni or j < no:
        advance_inner = j >= no or (i < ni and a_in[i + 1] <= a_out[j + 1])
        if advance_inner:
            out.append([int(inner[i % ni]), int(outer[j % no]), int(inner[(i + 1) % ni])])
            i += 1
        else:
            out.append([int(inner[i % ni]), int(outer[j % no]), int(outer[(j + 1) % no])])
            j += 1
    return out


def _orient(uv: F64, tri: NDArray[np.int64]) -> NDArray[np.int64]:
    """Counter-clockwise in (u, v), so normals face +Z."""
    e1 = uv[tri[:, 1]] - uv[tri[:, 0]]
    e2 = uv[tri[:, 2]] - uv[tri[:, 0]]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    tri = tri.copy()
    tri[cw] = tri[cw][:, [0, 2, 1]]
    return tri.astype(np.int64)


def _edges(tri: NDArray[np.int64]) -> NDArray[np.int64]:
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


# --------------------------------------------------------------------------- the mouth slit


def mouth_path(p: FaceParams, uv: F64, tri: NDArray[np.int64]) -> list[int]:
    """The vertex chain closest to the mouth line, corner to corner (Dijkstra on edges)."""
    u, v = uv[:, 0], uv[:, 1]
    mw = p.mouth_w
    band = (np.abs(v - mouth_line(p, u)) < 0.06) & (np.abs(u) < mw + 0.06)
    adj: dict[int, list[tuple[int, float]]] = {}
    for a, b in _edges(tri).tolist():
        if not (band[a] and band[b]):
            continue
        mid = 0.5 * (uv[a] + uv[b])
        dev = abs(float(mid[1] - mouth_line(p, mid[0])))
        length = float(np.linalg.norm(uv[a] - uv[b]))
        cost = length * (1.0 + (dev / 0.006) ** 2)
        adj.setdefault(a, []).append((b, cost))
        adj.setdefault(b, []).append((a, cost))
    corners = np.array([[-mw, float(mouth_line(p, mw))], [mw, float(mouth_line(p, mw))]])
    cand = np.flatnonzero(band)
    start, goal = (int(cand[np.argmin(np.linalg.norm(uv[cand] - q, axis=1))]) for q in corners)
    dist = {start: 0.0}
    prev: dict[int, int] = {}
    heap = [(0.0, start)]
    while heap:
        d, a = heapq.heappop(heap)
        if a == goal:
            break
        if d > dist[a]:
            continue
        for b, w in adj.get(a, []):
            nd = d + w
            if nd < dist.get(b, np.inf):
                dist[b] = nd
                prev[b] = a
                heapq.heappush(heap, (nd, b))
    path = [goal]
    while path[-1] != start:
        path.append(prev[path[-1]])
    return path[::-1]


def cut_slit(
    uv: F64, tri: NDArray[np.int64], path: list[int]
) -> tuple[F64, NDArray[np.int64], NDArray[np.int64]]:
    """Duplicate the interior vertices of `path`; the triangles below the path take the copies.

    Returns the new (u, v), triangles, and a side flag per vertex: +1 for a path vertex kept by
    the upper lip, -1 for its lower-lip copy, 0 elsewhere."""
    tri = tri.copy()
    interior = path[1:-1]
    uv_all = np.concatenate([uv, uv[interior]])
    side = np.concatenate([np.zeros(len(uv), np.int64), -np.ones(len(interior), np.int64)])
    for k in range(1, len(path) - 1):
        pv, a, b = path[k], path[k - 1], path[k + 1]
        fan = np.flatnonzero((tri == pv).any(axis=1)).tolist()
        groups = _split_fan(tri, fan, pv, {a, b})
        if len(groups) != 2:
            raise RuntimeError(f"mouth slit: vertex {pv} has {len(groups)} sides")
        direction = uv[b] - uv[a]
        scores = []
        for g in groups:
            cen = uv_all[tri[g]].mean(axis=(0, 1)) - uv[pv]
            scores.append(direction[0] * cen[1] - direction[1] * cen[0])
        copy = len(uv) + k - 1
        for f in groups[int(np.argmin(scores))]:
            tri[f][tri[f] == pv] = copy
        side[pv] = 1
    return uv_all, tri, side


def _split_fan(tri: NDArray[np.int64], fan: list[int], pv: int, cut: set[int]) -> list[list[int]]:
    """The triangles around `pv`, grouped by adjacency across edges (pv, q), q not in `cut`."""
    parent = {f: f for f in fan}

    def find(f: int) -> int:
        while parent[f] != f:
            f = parent[f]
        return f

    by_edge: dict[int, list[int]] = {}
    for f in fan:
        for q in tri[f].tolist():
            if q != pv and q not in cut:
                by_edge.setdefault(q, []).append(f)
    for fs in by_edge.values():
        for f in fs[1:]:
            parent[find(f)] = find(fs[0])
    groups: dict[int, list[int]] = {}
    for f in fan:
        groups.setdefault(find(f), []).append(f)
    return list(groups.values())


# --------------------------------------------------------------------------- characters


@dataclass
class DemoCharacter:
    params: FaceParams
    uv: F64  # (V, 2) canonical coordinates
    side: NDArray[np.int64]  # +1 upper lip of the slit, -1 its lower-lip copies, 0 elsewhere
    lip_sign: F64  # (V,) signed distance to the mouth line (upper +, lower -), topology-aware
    slit: NDArray[np.int64]  # (K, 2) the mouth slit: (upper-lip vertex, its lower-lip copy)
    mesh: Mesh
    landmarks: list[int] = field(default_factory=list)


def lip_sign_of(p: FaceParams, uv: F64, tri: NDArray[np.int64], side: NDArray[np.int64]) -> F64:
    """v minus the mouth line, with the sign near the slit taken from the cut mesh's
    connectivity (so every vertex of the upper lip is on the upper side)."""
    u, v = uv[:, 0], uv[:, 1]
    d = v - mouth_line(p, u)
    region = (np.abs(u) < 0.75 * p.mouth_w) & (np.abs(d) < 0.14)
    label = side.copy()
    edges = _edges(tri)
    edges = edges[region[edges[:, 0]] & region[edges[:, 1]]]
    for _ in range(12):  # flood each side through the region (slit edges are cut)
        for a, b in ((0, 1), (1, 0)):
            src, dst = edges[:, a], edges[:, b]
            take = (label[src] != 0) & (label[dst] == 0)
            label[dst[take]] = label[src[take]]
    out = d.copy()
    known = label != 0
    out[known] = label[known] * np.maximum(np.abs(d[known]), 0.02)
    return out


def jaw_weight(p: FaceParams, uv: F64, lip_sign: F64) -> F64:
    """How much each vertex follows the jaw: 1 for the lower lip and chin, 0 above the mouth,
    a smooth blend over the cheeks and toward the mouth corners."""
    u, v = uv[:, 0], uv[:, 1]
    sigma = 0.004 + 0.2 * smoothstep(0.2 * p.mouth_w, 1.6 * p.mouth_w, np.abs(u))
    return smoothstep(-1.0, 1.0, -lip_sign / sigma) * (1.0 - smoothstep(-0.15, 0.15, v - 0.05))
