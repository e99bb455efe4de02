"""A procedural demo pair of face-like characters with the same blendshapes on different meshes.

Source "A" is a regular triangulated grid mapped onto a face-shaped domain; target "B" is a
jittered polar (ring) triangulation with a different resolution. Both are smooth height-field
masks (forehead, brow ridge, eye sockets, nose, cheeks, lips with a mouth slit, chin) built
from one parametric face with per-character parameters (B is wider, has a longer chin, a bigger
nose, fuller lips). Units are centimetres, +Y up, +Z toward the viewer; the subject's left
(ICT `_L`, ARKit `...Left`) is +X.

Every blendshape is a displacement field defined relative to the facial features in shared
canonical face coordinates (u, v) ∈ unit disk (u across the face, v from chin -1 to top +1)
and scaled to each character, so the same weights make the same expression on both: that is
the ground truth of the pair. Landmarks are the 68 ibug points, placed in canonical
coordinates and snapped to distinct vertices.

`python -m faceret_train.demo --out models/demo [--preview docs/demo_pair.png]` writes:
source_rig.glb, source_anim.glb, source_landmarks.json, source_test_anim.glb, target_rig.glb,
target_anim.glb, target_landmarks.json, target_test_gt.glb (B driven by the test weights).
Everything is deterministic, byte for byte.
"""

from __future__ import annotations

import argparse
import heapq
import json
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ...core.gltf_write import glb_bytes, write_bytes_atomic
from ...core.mesh import Animation, Mesh

F64 = NDArray[np.float64]

FPS = 30.0

# ICT-FaceKit names (the names module matches them to ARKit's, e.g. eyeBlink_L ~ eyeBlinkLeft).
BLENDSHAPES: list[str] = [
    "jawOpen",
    "jawLeft",
    "jawRight",
    "mouthClose",
    "mouthSmile_L",
    "mouthSmile_R",
    "mouthFrown_L",
    "mouthFrown_R",
    "mouthPucker",
    "mouthFunnel",
    "cheekPuff_L",
    "cheekPuff_R",
    "eyeBlink_L",
    "eyeBlink_R",
    "browInnerUp_L",
    "browInnerUp_R",
    "browDown_L",
    "browDown_R",
]

# How far apart (cm) the lips are at rest, in the middle of the mouth.
REST_LIP_GAP = 0.08

# Offsets smaller than this (cm) are stored as exact zeros, so morph targets stay sparse.
_DELTA_EPS = 1e-4


# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class FaceParams:
    """One character's shape. Lengths in cm; feature positions in canonical (u, v)."""

    name: str
    half_width: float  # W: x = W·u (before the jaw taper)
    half_height: float  # H: y = H·v (before the chin stretch)
    jaw_taper: float  # how much narrower the lower face is
    chin_stretch: float  # extra length of the face below the nose
    depth: float  # how far the sides of the mask curve back
    nose: float  # nose protrusion
    nose_width: float
    brow: float  # brow ridge height
    cheek: float  # cheekbone height
    lips: float  # lip fullness
    chin: float  # chin protrusion
    eye_u: float
    eye_v: float
    eye_w: float  # half width of the eye opening
    eye_open_up: float  # upper lid above the eye line
    eye_open_lo: float  # lower lid below it
    brow_v: float
    nose_tip_v: float
    mouth_v: float
    mouth_w: float  # half width of the mouth
    seed: int  # the mesh jitter (B only)

    @property
    def s_w(self) -> float:
        return self.half_width / SOURCE.half_width

    @property
    def s_h(self) -> float:
        return self.half_height / SOURCE.half_height


SOURCE = FaceParams(
    name="A",
    half_width=7.2,
    half_height=10.8,
    jaw_taper=0.30,
    chin_stretch=0.12,
    depth=12.0,
    nose=1.9,
    nose_width=1.0,
    brow=0.5,
    cheek=0.7,
    lips=0.45,
    chin=1.5,
    eye_u=0.40,
    eye_v=0.19,
    eye_w=0.16,
    eye_open_up=0.048,
    eye_open_lo=0.034,
    brow_v=0.34,
    nose_tip_v=-0.20,
    mouth_v=-0.52,
    mouth_w=0.33,
    seed=0,
)

TARGET = FaceParams(
    name="B",
    half_width=8.1,
    half_height=11.4,
    jaw_taper=0.18,
    chin_stretch=0.40,
    depth=13.0,
    nose=2.7,
    nose_width=1.3,
    brow=0.8,
    cheek=0.9,
    lips=0.6,
    chin=2.0,
    eye_u=0.38,
    eye_v=0.21,
    eye_w=0.15,
    eye_open_up=0.044,
    eye_open_lo=0.030,
    brow_v=0.36,
    nose_tip_v=-0.19,
    mouth_v=-0.50,
    mouth_w=0.30,
    seed=20240611,
)


# --------------------------------------------------------------------------- helpers


def _smoothstep(e0: float, e1: float, x: F64) -> F64:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _kernel(r2: F64) -> F64:
    """Compact smooth bump: (1 - r²)³ inside the unit ball, 0 outside."""
    return np.clip(1.0 - r2, 0.0, None) ** 3


def _gauss(u: F64, v: F64, cu: float, cv: float, ru: float, rv: float) -> F64:
    return np.exp(-(((u - cu) / ru) ** 2) - ((v - cv) / rv) ** 2)


def _bump(u: F64, v: F64, cu: float, cv: float, ru: float, rv: float) -> F64:
    return _kernel(((u - cu) / ru) ** 2 + ((v - cv) / rv) ** 2)


def mouth_line(p: FaceParams, u: F64) -> F64:
    """The canonical v of the closed mouth at u (corners slightly down)."""
    return p.mouth_v - 0.015 * (np.asarray(u) / p.mouth_w) ** 2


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
        z -= 1.4 * _gauss(u, v, side * p.eye_u, p.eye_v + 0.015, 0.21, 0.13)
        z += 0.85 * _gauss(u, v, side * p.eye_u, p.eye_v, 0.14, 0.08)
    # nose: a bridge rising from the root to the tip, the tip bulb, the wings
    root_v = p.eye_v + 0.06
    t = np.clip((root_v - v) / (root_v - p.nose_tip_v), 0.0, 1.0)
    onset = _smoothstep(root_v + 0.12, root_v, v)
    width = (0.07 + 0.07 * t) * p.nose_width
    below_tip = np.clip(p.nose_tip_v - 0.01 - v, 0.0, None)
    height = p.nose * (0.12 * onset + 0.88 * t**1.4)
    z += height * np.exp(-((u / width) ** 2)) * np.exp(-((below_tip / 0.04) ** 2))
    z += 0.18 * p.nose * _gauss(u, v, 0.0, p.nose_tip_v, 0.065 * p.nose_width, 0.055)
    for side in (-1.0, 1.0):
        wing_u = side * 0.11 * p.nose_width
        z += 0.3 * p.nose * _gauss(u, v, wing_u, p.nose_tip_v - 0.035, 0.065, 0.055)
    # cheekbones and cheeks
    z += p.cheek * (
        _gauss(au, v, 0.55, 0.02, 0.22, 0.16) + 0.4 * _gauss(au, v, 0.42, -0.3, 0.2, 0.2)
    )
    # the muzzle (dental arch), the lips, the groove under the lower lip, the chin
    z += 1.3 * np.exp(-((u / 0.5) ** 2) - ((v - p.mouth_v) / 0.3) ** 2)
    lip_profile = np.exp(-((u / (0.97 * p.mouth_w)) ** 4))
    z += 0.8 * p.lips * lip_profile * np.exp(-(((v - p.mouth_v - 0.045) / 0.04) ** 2))
    z += 1.0 * p.lips * lip_profile * np.exp(-(((v - p.mouth_v + 0.055) / 0.05) ** 2))
    z -= 0.3 * _gauss(u, v, 0.0, p.mouth_v - 0.16, 0.25, 0.05)
    chin_v = -1.0 + 0.18 / (1.0 + p.chin_stretch)
    z += p.chin * _gauss(u, v, 0.0, chin_v, 0.24, 0.12)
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


def _mouth_path(p: FaceParams, uv: F64, tri: NDArray[np.int64]) -> list[int]:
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


def _cut_slit(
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
class Character:
    params: FaceParams
    uv: F64  # (V, 2) canonical coordinates
    side: NDArray[np.int64]  # +1 upper lip of the slit, -1 its lower-lip copies, 0 elsewhere
    lip_sign: F64  # (V,) signed distance to the mouth line (upper +, lower -), topology-aware
    slit: NDArray[np.int64]  # (K, 2) the mouth slit: (upper-lip vertex, its lower-lip copy)
    mesh: Mesh
    landmarks: list[int] = field(default_factory=list)


def build_character(p: FaceParams) -> Character:
    if p.name == "A":
        uv, tri = grid_mesh(47, 70)
    else:
        uv, tri = ring_mesh(31, 0.0272, p.half_width / p.half_height, (0.0, -0.08), p.seed)
    path = _mouth_path(p, uv, tri)
    n_before = len(uv)
    uv, tri, side = _cut_slit(uv, tri, path)
    slit = np.stack([np.asarray(path[1:-1]), n_before + np.arange(len(path) - 2)], axis=1)
    lip_sign = _lip_sign(p, uv, tri, side)
    rest = surface(p, uv[:, 0], uv[:, 1])
    # lips lightly parted at rest, so no two vertices (and no two landmarks) coincide
    rest[:, 1] -= REST_LIP_GAP * p.s_h * jaw_weight(p, uv, lip_sign)
    ch = Character(p, uv, side, lip_sign, slit, Mesh(rest.astype(np.float32), tri))
    deltas = blendshape_deltas(ch)
    ch.mesh.morph_names = list(BLENDSHAPES)
    ch.mesh.morph_deltas = deltas
    ch.landmarks = snap_landmarks(ch)
    ch.mesh.validate(f"demo character {p.name}")
    return ch


def _lip_sign(p: FaceParams, uv: F64, tri: NDArray[np.int64], side: NDArray[np.int64]) -> F64:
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


# --------------------------------------------------------------------------- blendshapes


def jaw_weight(p: FaceParams, uv: F64, lip_sign: F64) -> F64:
    """How much each vertex follows the jaw: 1 for the lower lip and chin, 0 above the mouth,
    a smooth blend over the cheeks and toward the mouth corners."""
    u, v = uv[:, 0], uv[:, 1]
    sigma = 0.004 + 0.2 * _smoothstep(0.2 * p.mouth_w, 1.6 * p.mouth_w, np.abs(u))
    return _smoothstep(-1.0, 1.0, -lip_sign / sigma) * (1.0 - _smoothstep(-0.15, 0.15, v - 0.05))


def blendshape_deltas(ch: Character) -> NDArray[np.float32]:
    """(M, V, 3) morph-target offsets for BLENDSHAPES, in cm."""
    p = ch.params
    u, v = ch.uv[:, 0], ch.uv[:, 1]
    rest = surface(p, u, v)
    base = surface(p, u, v, features=False)
    mw, sw, sh = p.mouth_w, p.s_w, p.s_h
    ss = 0.5 * (sw + sh)

    def slide(du: F64, dv: F64, full: bool = False) -> F64:
        """Offsets that move the skin by (du, dv) canonical over the skull (or the face)."""
        return surface(p, u + du, v + dv, features=full) - (rest if full else base)

    def vec(dx: F64, dy: F64, dz: F64) -> F64:
        return np.stack([dx * sw, dy * sh, dz * ss], axis=1)

    zero = np.zeros_like(u)
    out: dict[str, F64] = {}

    # jaw: the lower face (below the mouth line, fading over the cheeks) rotates about a
    # pivot behind the face at ear level, and glides a little down and forward
    d = ch.lip_sign
    w_jaw = jaw_weight(p, ch.uv, d)
    pivot = surface(p, np.array([0.0]), np.array([0.15]))[0]
    pivot[2] -= 0.9 * p.depth
    ang = np.radians(6.5) * w_jaw
    rel = ch.mesh.positions.astype(np.float64) - pivot
    cos, sin = np.cos(ang), np.sin(ang)
    rot = np.stack([zero, rel[:, 1] * cos - rel[:, 2] * sin, rel[:, 1] * sin + rel[:, 2] * cos], 1)
    jaw = rot - np.stack([zero, rel[:, 1], rel[:, 2]], 1) + vec(zero, -0.45 * w_jaw, 0.35 * w_jaw)
    out["jawOpen"] = jaw
    out["jawLeft"] = vec(0.75 * w_jaw, zero, -0.1 * w_jaw)
    out["jawRight"] = vec(-0.75 * w_jaw, zero, -0.1 * w_jaw)

    lips = _bump(u, v, 0.0, p.mouth_v, 1.15 * mw, 0.17)
    lower = d < 0
    upper_side = np.where(lower, 0.0, 1.0)
    out["mouthClose"] = (-0.85 * lips * lower)[:, None] * jaw + vec(
        zero, -0.12 * lips * upper_side, zero
    )

    for sgn, suffix in ((1.0, "_L"), (-1.0, "_R")):
        corner_v = float(mouth_line(p, mw))
        corner = _bump(u, v, sgn * mw, corner_v, 0.3, 0.22)
        cheek = _bump(u, v, sgn * 0.45, p.mouth_v + 0.3, 0.26, 0.2)
        out["mouthSmile" + suffix] = vec(
            sgn * 0.45 * corner, 0.55 * corner + 0.25 * cheek, -0.35 * corner + 0.3 * cheek
        )
        out["mouthFrown" + suffix] = vec(sgn * 0.12 * corner, -0.45 * corner, -0.05 * corner)
        puff = _bump(u, v, sgn * 0.5, p.mouth_v + 0.1, 0.3, 0.28)
        out["cheekPuff" + suffix] = vec(sgn * 0.3 * puff, zero, 0.8 * puff)

    # pucker and funnel: the lips gather toward the middle and push forward
    toward = np.clip(u / mw, -1.3, 1.3)
    gather = _smoothstep(1.6 * mw, 0.8 * mw, np.abs(u)) * _kernel(((v - p.mouth_v) / 0.2) ** 2)
    wide_lips = _bump(u, v, 0.0, p.mouth_v, 1.4 * mw, 0.22)
    out["mouthPucker"] = vec(
        -0.5 * toward * gather, -0.06 * np.sign(d) * wide_lips, 0.9 * wide_lips + 0.2 * gather
    )
    opening = np.tanh(d / 0.02) * _kernel((u / (0.95 * mw)) ** 2)
    out["mouthFunnel"] = vec(
        -0.3 * toward * gather, 0.32 * opening * lips, 0.6 * wide_lips + 0.1 * gather
    )

    for sgn, suffix in ((1.0, "_L"), (-1.0, "_R")):
        out["eyeBlink" + suffix] = _blink(p, u, v, sgn, slide)
        inner = _bump(u, v, sgn * 0.14, p.brow_v - 0.02, 0.26, 0.22)
        out["browInnerUp" + suffix] = slide(-sgn * 0.01 * inner, 0.065 * inner)
        brow = _bump(u, v, sgn * 0.3, p.brow_v - 0.02, 0.34, 0.2)
        inner_w = brow * (1.0 - 0.5 * np.clip(np.abs(u) / 0.6, 0.0, 1.0))
        out["browDown" + suffix] = slide(-sgn * 0.03 * inner_w, -0.045 * brow) + vec(
            zero, zero, 0.1 * brow
        )

    deltas = np.stack([out[n] for n in BLENDSHAPES]).astype(np.float32)
    deltas[np.abs(deltas) < _DELTA_EPS] = 0.0
    return deltas


def _blink(p: FaceParams, u: F64, v: F64, sgn: float, slide: Callable[..., F64]) -> F64:
    """The upper lid slides down over the eye to just above the lower lid (which rises a
    little); the skin above follows with a falloff toward the brow."""
    t = (u - sgn * p.eye_u) / p.eye_w
    prof = np.clip(1.0 - t * t, 0.0, None)
    v_up = p.eye_v + p.eye_open_up * prof
    v_lo = p.eye_v - p.eye_open_lo * prof
    h = v_up - v_lo
    v_close = v_lo + 0.15 * h
    dv = np.zeros_like(v)
    below = (v < v_lo) & (v > v_lo - 0.07)
    dv[below] = (0.15 * h * (1.0 - _smoothstep(0.0, 1.0, (v_lo - v) / 0.07)))[below]
    band = (v >= v_lo) & (v <= v_up)
    dv[band] = (v_close + (v - v_lo) * 0.05 - v)[band]
    above = v > v_up
    fall = 1.0 - _smoothstep(0.0, 1.0, (v - v_up) / 0.13)
    dv[above] = (-0.8 * h * fall)[above]
    dv[prof == 0.0] = 0.0
    lid = np.where(v >= v_lo, prof * np.where(above, fall, 1.0), 0.0)
    off = slide(np.zeros_like(u), dv, True)
    off[:, 2] += 0.12 * lid * p.s_w
    return off


# --------------------------------------------------------------------------- landmarks


def landmark_targets(p: FaceParams) -> tuple[F64, list[int]]:
    """(68, 2) canonical ibug positions, and the side each inner-lip point must snap to."""
    pts: list[tuple[float, float]] = []
    # 0-16 jaw line, from the subject's right (-X) at eye level, under the chin, to the left
    for k in range(17):
        phi = np.radians(174.0 + 12.0 * k)
        pts.append((0.965 * float(np.cos(phi)), 0.965 * float(np.sin(phi))))
    # 17-21 right brow (outer → inner), 22-26 left brow (inner → outer)
    brow_u = np.linspace(0.64, 0.13, 5)
    for bu in brow_u:
        pts.append((-bu, p.brow_v + 0.015 - 0.05 * bu**2 + 0.03 * np.sin(np.pi * bu / 0.7)))
    for bu in brow_u[::-1]:
        pts.append((bu, p.brow_v + 0.015 - 0.05 * bu**2 + 0.03 * np.sin(np.pi * bu / 0.7)))
    # 27-30 nose bridge down to the tip, 31-35 under the nose (right → left)
    for t in np.linspace(0.0, 1.0, 4):
        pts.append((0.0, (1 - t) * (p.eye_v + 0.02) + t * (p.nose_tip_v + 0.01)))
    for k in range(5):
        pts.append(((k - 2) * 0.055 * p.nose_width, p.nose_tip_v - 0.07 + 0.02 * abs(k - 2) / 2))
    # 36-41 right eye: outer corner, upper lid ×2, inner corner, lower lid ×2; 42-47 left eye
    # from its inner corner
    for sgn in (-1.0, 1.0):
        ring = [(-1.0, 0.0), (-0.4, 1.0), (0.4, 1.0), (1.0, 0.0), (0.4, -1.0), (-0.4, -1.0)]
        # the right eye starts at its outer corner, the left at its inner one: both at -X
        for t, lid in ring:
            eu = sgn * p.eye_u + t * 0.97 * p.eye_w
            prof = 1.0 - t * t
            ev = p.eye_v + (p.eye_open_up if lid > 0 else p.eye_open_lo) * prof * lid
            pts.append((eu, ev))
    # 48-59 outer lip from the right corner over the upper lip and back under the lower lip
    mw = p.mouth_w
    upper = [(-1.04, 0.0), (-0.62, 0.06), (-0.27, 0.08), (0.0, 0.07), (0.27, 0.08), (0.62, 0.06)]
    lower = [(1.04, 0.0), (0.6, -0.075), (0.28, -0.1), (0.0, -0.105), (-0.28, -0.1), (-0.6, -0.075)]
    for t, dv in upper + lower:
        pts.append((t * mw, float(mouth_line(p, t * mw)) + dv))
    # 60-67 inner lip: right corner, upper ×3, left corner, lower ×3 (left → right)
    sides = [0] * 60
    for t, s in [
        (-0.88, 0),
        (-0.45, 1),
        (0.0, 1),
        (0.45, 1),
        (0.88, 0),
        (0.45, -1),
        (0.0, -1),
        (-0.45, -1),
    ]:
        pts.append((t * mw, float(mouth_line(p, t * mw))))
        sides.append(s)
    return np.asarray(pts, np.float64), sides


def snap_landmarks(ch: Character) -> list[int]:
    """Each ibug point snaps (in order) to the nearest vertex not already taken, measured in
    the character's own cm over the canonical face; inner-lip points keep to their lip."""
    p = ch.params
    targets, sides = landmark_targets(p)
    scale = np.array([p.half_width, p.half_height])
    taken: set[int] = set()
    out: list[int] = []
    for q, s in zip(targets, sides, strict=True):
        d2 = np.sum(((ch.uv - q) * scale) ** 2, axis=1)
        if s > 0:
            d2[ch.lip_sign < 0] = np.inf
        elif s < 0:
            d2[ch.lip_sign > 0] = np.inf
        for i in np.argsort(d2, kind="stable").tolist():
            if i not in taken:
                taken.add(i)
                out.append(int(i))
                break
    return out


# --------------------------------------------------------------------------- performances


def _bump_curve(t: F64, start: float, dur: float, amp: float) -> F64:
    """A smooth hump (sin²) from `start` lasting `dur`."""
    x = np.clip((t - start) / dur, 0.0, 1.0)
    return amp * np.sin(np.pi * x) ** 2


def _hold_curve(
    t: F64, start: float, attack: float, hold: float, release: float, amp: float
) -> F64:
    up = _smoothstep(start, start + attack, t)
    down = 1.0 - _smoothstep(start + attack + hold, start + attack + hold + release, t)
    return amp * up * down


@dataclass
class _Script:
    t: F64
    curves: dict[str, F64]

    def add(self, name: str, values: F64) -> None:
        self.curves[name] = self.curves.get(name, np.zeros_like(self.t)) + values


def _blinks(s: _Script, rng: np.random.Generator, times: list[float]) -> None:
    for t0 in times:
        t0 += float(rng.uniform(-0.1, 0.1))
        dur = float(rng.uniform(0.22, 0.3))
        amp = float(rng.uniform(0.9, 1.0))
        lag = float(rng.uniform(0.0, 0.02))
        s.add("eyeBlink_L", _bump_curve(s.t, t0, dur, amp))
        s.add("eyeBlink_R", _bump_curve(s.t, t0 + lag, dur, amp * float(rng.uniform(0.95, 1.0))))


def _talk(s: _Script, rng: np.random.Generator, start: float, end: float) -> None:
    """Syllables: jaw humps, some rounded (pucker/funnel) and some closed (mouthClose)."""
    t0 = start
    while t0 < end - 0.15:
        dur = float(rng.uniform(0.16, 0.3))
        amp = float(rng.uniform(0.15, 0.55))
        s.add("jawOpen", _bump_curve(s.t, t0, dur, amp))
        kind = rng.uniform()
        if kind < 0.2:
            s.add("mouthFunnel", _bump_curve(s.t, t0, dur, float(rng.uniform(0.3, 0.6))))
        elif kind < 0.32:
            s.add("mouthPucker", _bump_curve(s.t, t0, dur, float(rng.uniform(0.3, 0.6))))
        elif kind < 0.45:
            s.add("mouthClose", _bump_curve(s.t, t0 + 0.3 * dur, 0.5 * dur, 0.6 * amp))
        if rng.uniform() < 0.15:
            side = "jawLeft" if rng.uniform() < 0.5 else "jawRight"
            s.add(side, _bump_curve(s.t, t0, dur, float(rng.uniform(0.1, 0.3))))
        t0 += dur * float(rng.uniform(0.75, 0.95))


def performance(kind: str) -> Animation:
    """The demo animations: "source" (A, 6 s), "target" (B, 4.5 s), "test" (A, 3 s)."""
    seconds, seed = {"source": (6.0, 11), "target": (4.5, 22), "test": (3.0, 33)}[kind]
    frames = int(round(seconds * FPS))
    t = np.arange(frames, dtype=np.float64) / FPS
    rng = np.random.default_rng(seed)
    s = _Script(t, {})
    if kind == "source":  # talking, a smile, a brow raise, a kiss, a scowl
        _blinks(s, rng, [0.4, 2.3, 4.1, 5.5])
        _talk(s, rng, 0.2, 2.0)
        s.add("mouthSmile_L", _hold_curve(t, 1.6, 0.5, 1.1, 0.6, 0.85))
        s.add("mouthSmile_R", _hold_curve(t, 1.65, 0.5, 1.0, 0.6, 0.75))
        s.add("browInnerUp_L", _hold_curve(t, 2.0, 0.3, 0.5, 0.4, 0.7))
        s.add("browInnerUp_R", _hold_curve(t, 2.0, 0.3, 0.5, 0.4, 0.65))
        s.add("mouthPucker", _hold_curve(t, 3.6, 0.3, 0.4, 0.35, 0.9))
        s.add("jawOpen", _hold_curve(t, 2.6, 0.25, 0.3, 0.4, 0.7))
        s.add("cheekPuff_L", _hold_curve(t, 4.2, 0.2, 0.2, 0.3, 0.4))
        s.add("cheekPuff_R", _hold_curve(t, 4.2, 0.2, 0.2, 0.3, 0.4))
        s.add("browDown_L", _hold_curve(t, 4.9, 0.3, 0.4, 0.3, 0.8))
        s.add("browDown_R", _hold_curve(t, 4.95, 0.3, 0.35, 0.3, 0.7))
        s.add("mouthFrown_L", _hold_curve(t, 4.9, 0.3, 0.4, 0.3, 0.6))
        s.add("mouthFrown_R", _hold_curve(t, 4.9, 0.3, 0.4, 0.3, 0.7))
        s.add("jawRight", _hold_curve(t, 5.0, 0.25, 0.2, 0.25, 0.4))
    elif kind == "target":  # surprise, anger, a puff, a grin, a little talking
        _blinks(s, rng, [0.2, 1.9, 3.6])
        s.add("browInnerUp_L", _hold_curve(t, 0.3, 0.25, 0.6, 0.4, 0.9))
        s.add("browInnerUp_R", _hold_curve(t, 0.3, 0.25, 0.6, 0.4, 0.9))
        s.add("jawOpen", _hold_curve(t, 0.35, 0.25, 0.5, 0.4, 0.8))
        s.add("browDown_L", _hold_curve(t, 1.5, 0.3, 0.6, 0.4, 0.8))
        s.add("browDown_R", _hold_curve(t, 1.5, 0.3, 0.6, 0.4, 0.75))
        s.add("mouthFrown_L", _hold_curve(t, 1.5, 0.3, 0.6, 0.4, 0.7))
        s.add("mouthFrown_R", _hold_curve(t, 1.55, 0.3, 0.6, 0.4, 0.6))
        s.add("cheekPuff_L", _hold_curve(t, 2.4, 0.25, 0.4, 0.3, 0.8))
        s.add("cheekPuff_R", _hold_curve(t, 2.4, 0.25, 0.4, 0.3, 0.7))
        s.add("mouthSmile_L", _hold_curve(t, 3.2, 0.4, 0.5, 0.4, 0.9))
        s.add("mouthSmile_R", _hold_curve(t, 3.2, 0.4, 0.5, 0.4, 0.9))
        _talk(s, rng, 3.3, 4.4)
    else:  # held-out: talking while smiling, a blink, the jaw to the side, a funnel
        _blinks(s, rng, [1.2])
        _talk(s, rng, 0.1, 1.6)
        s.add("mouthSmile_L", _hold_curve(t, 0.5, 0.4, 0.8, 0.4, 0.6))
        s.add("mouthSmile_R", _hold_curve(t, 0.5, 0.4, 0.8, 0.4, 0.7))
        s.add("jawLeft", _hold_curve(t, 1.8, 0.3, 0.2, 0.3, 0.6))
        s.add("mouthFunnel", _hold_curve(t, 2.1, 0.25, 0.3, 0.3, 0.8))
        s.add("browDown_L", _hold_curve(t, 2.0, 0.3, 0.3, 0.3, 0.5))
        s.add("browDown_R", _hold_curve(t, 2.0, 0.3, 0.3, 0.3, 0.5))
    weights = np.zeros((frames, len(BLENDSHAPES)), np.float64)
    for name, values in s.curves.items():
        weights[:, BLENDSHAPES.index(name)] = values
    weights = np.clip(weights, 0.0, 1.0)
    weights[weights < 1e-4] = 0.0
    return Animation(
        name=f"demo_{kind}",
        fps=FPS,
        curve_names=list(BLENDSHAPES),
        weights=weights.astype(np.float32),
    )


# --------------------------------------------------------------------------- output


def _landmark_json(indices: list[int]) -> str:
    return json.dumps({"scheme": "ibug68", "indices": indices}) + "\n"


def generate_demo(out_dir: Path) -> dict[str, object]:
    """Write the demo pair into `out_dir`; returns a summary (files, counts, frames)."""
    out_dir = Path(out_dir)
    a = build_character(SOURCE)
    b = build_character(TARGET)
    src_anim = performance("source")
    tgt_anim = performance("target")
    test_anim = performance("test")
    gt_anim = replace(test_anim, name="demo_test_gt")
    files: dict[str, bytes] = {
        "source_rig.glb": glb_bytes(a.mesh, [], name="source", sparse_targets=True),
        "source_anim.glb": glb_bytes(a.mesh, [src_anim], name="source", sparse_targets=True),
        "source_test_anim.glb": glb_bytes(a.mesh, [test_anim], name="source", sparse_targets=True),
        "source_landmarks.json": _landmark_json(a.landmarks).encode(),
        "target_rig.glb": glb_bytes(b.mesh, [], name="target", sparse_targets=True),
        "target_anim.glb": glb_bytes(b.mesh, [tgt_anim], name="target", sparse_targets=True),
        "target_test_gt.glb": glb_bytes(b.mesh, [gt_anim], name="target", sparse_targets=True),
        "target_landmarks.json": _landmark_json(b.landmarks).encode(),
    }
    for fname, data in files.items():
        write_bytes_atomic(out_dir / fname, data)
    return {
        "out_dir": str(out_dir),
        "files": {k: len(v) for k, v in files.items()},
        "source": {"vertices": a.mesh.vertex_count, "triangles": a.mesh.triangle_count},
        "target": {"vertices": b.mesh.vertex_count, "triangles": b.mesh.triangle_count},
        "blendshapes": list(BLENDSHAPES),
        "frames": {
            "source": src_anim.frame_count,
            "target": tgt_anim.frame_count,
            "test": test_anim.frame_count,
        },
        "fps": FPS,
    }


PREVIEW_POSES: list[tuple[str, dict[str, float], float]] = [
    ("neutral", {}, 0.0),
    ("jawOpen + smile", {"jawOpen": 1.0, "mouthSmile_L": 1.0, "mouthSmile_R": 1.0}, 0.0),
    (
        "blink L, brows up, pucker",
        {"eyeBlink_L": 1.0, "browInnerUp_L": 1.0, "browInnerUp_R": 1.0, "mouthPucker": 1.0},
        0.0,
    ),
    ("jawOpen + smile, 3/4", {"jawOpen": 1.0, "mouthSmile_L": 1.0, "mouthSmile_R": 1.0}, 40.0),
    ("jawOpen, profile", {"jawOpen": 1.0}, 90.0),
    ("neutral, profile", {}, 90.0),
]


def _region_colours(ch: Character) -> F64:
    """Per-triangle preview colours from the rest canonical coordinates: eyes, iris, lips."""
    p = ch.params
    c = ch.uv[ch.mesh.triangles].mean(axis=1)
    u, v = c[:, 0], c[:, 1]
    col = np.tile(np.array([0.93, 0.74, 0.62]), (len(u), 1))
    mw = p.mouth_w
    t = np.clip(np.abs(u) / (1.04 * mw), 0.0, 1.0)
    m = mouth_line(p, u)
    lip = (
        (np.abs(u) < 1.04 * mw)
        & (v < m + 0.08 * np.sqrt(1 - t * t))
        & (v > m - 0.105 * np.sqrt(1 - t * t))
    )
    col[lip] = [0.78, 0.42, 0.42]
    for sgn in (-1.0, 1.0):
        te = (u - sgn * p.eye_u) / p.eye_w
        prof = 1.0 - te * te
        eye = (
            (prof > 0) & (v < p.eye_v + p.eye_open_up * prof) & (v > p.eye_v - p.eye_open_lo * prof)
        )
        col[eye] = [0.95, 0.95, 0.92]
        col[eye & (np.abs(te) < 0.35)] = [0.3, 0.2, 0.12]
    return col


def pose_weights(pose: dict[str, float]) -> NDArray[np.float32]:
    w = np.zeros(len(BLENDSHAPES), np.float32)
    for name, value in pose.items():
        w[BLENDSHAPES.index(name)] = value
    return w


def render_preview(png: Path, characters: list[Character] | None = None) -> None:
    """Flat-shaded orthographic renders of both characters in a few poses, landmarks dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    chars = characters or [build_character(SOURCE), build_character(TARGET)]
    fig, axes = plt.subplots(
        len(chars), len(PREVIEW_POSES), figsize=(3.2 * len(PREVIEW_POSES), 4.4 * len(chars))
    )
    light = np.array([-0.35, 0.45, 1.0])
    light /= np.linalg.norm(light)
    for row, ch in enumerate(chars):
        for col, (title, pose, yaw) in enumerate(PREVIEW_POSES):
            ax = axes[row, col]
            pos = ch.mesh.blend(pose_weights(pose)).astype(np.float64)
            c, s_ = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
            view = pos @ np.array([[c, 0.0, -s_], [0.0, 1.0, 0.0], [s_, 0.0, c]])
            tri = ch.mesh.triangles
            p0, p1, p2 = view[tri[:, 0]], view[tri[:, 1]], view[tri[:, 2]]
            n = np.cross(p1 - p0, p2 - p0)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            shade = np.clip(n @ light, 0.0, 1.0) * 0.75 + 0.25
            front = n[:, 2] > 0
            order = np.argsort((p0[:, 2] + p1[:, 2] + p2[:, 2])[front], kind="stable")
            back = np.array([0.35, 0.12, 0.12])
            colors = np.where(front[:, None], _region_colours(ch), back) * shade[:, None]
            polys = view[tri][:, :, :2]
            idx = np.concatenate([np.flatnonzero(~front), np.flatnonzero(front)[order]])
            ax.add_collection(
                PolyCollection(
                    polys[idx], facecolors=colors[idx], edgecolors="none", antialiased=False
                )
            )
            lm = view[ch.landmarks]
            if yaw > 60:
                lm = lm[:0]
            ax.scatter(lm[:, 0], lm[:, 1], s=5, c="tab:blue", zorder=3)
            ax.set_facecolor((0.12, 0.12, 0.14))
            ax.set_aspect("equal")
            ax.set_xlim(view[:, 0].min() - 0.5, view[:, 0].max() + 0.5)
            ax.set_ylim(view[:, 1].min() - 0.5, view[:, 1].max() + 0.5)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{ch.params.name}: {title}", fontsize=9)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m faceret_train.demo", description=(__doc__ or "").split("\n")[0]
    )
    ap.add_argument("--out", type=Path, default=Path("models/demo"), help="output folder")
    ap.add_argument("--preview", type=Path, default=None, help="also render a preview PNG here")
    args = ap.parse_args(argv)
    summary = generate_demo(args.out)
    if args.preview is not None:
        render_preview(args.preview)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
