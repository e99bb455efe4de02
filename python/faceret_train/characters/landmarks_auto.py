"""Landmarks placed for you: the 68 ibug landmarks on a new face, with no clicks.

A small template face with known landmarks (`templates/ict_face_template.npz`, the ICT-FaceKit
neutral's narrow face decimated, `make_template`) is registered onto the mesh and each template
landmark is snapped to the nearest suitable vertex of the mesh:

1. orientation: the file's axes turned into faceret's convention (+Y up, +Z forward, glTF's;
   `up`/`forward` override it); the 24 axis-aligned turns are tried coarsely and a clearly
   better one is reported (and used unless the caller fixed the axes);
2. the surface: vertices welded by position (UV seams split them in glTF files), components
   smaller than a tenth of the largest one by area dropped (eyeballs, teeth, brow strips and
   eye lines floating in front of the skin), the optional part kept;
3. a rough similarity: scale from the widths of the front-facing parts, the nose tips (the most
   forward points) put together, then several starts of a symmetric, truncated similarity ICP,
   the best kept;
4. non-rigid ICP (Amberg, Romdhani & Vetter 2007, optimal-step NICP: an affine transform per
   template vertex, stiffness decreasing), correspondences point-to-plane, both ways (template
   → mesh and mesh → template, which moves features onto features), rejected by distance,
   normal angle and on the mesh's boundary, so a full head against the face-only template,
   open or closed slits and floating pieces do not pull it; the template's mouth and eye slits
   are drawn onto the mesh's open slits, corner to corner, in the front view;
5. each deformed template landmark snapped, in ibug order, to the nearest vertex not taken whose
   normal agrees; an upper lip or lid landmark never to a vertex on the lower side of an open
   slit of the mesh, a lower one never to the upper side (`slit_sides`).

The quality figures: the registration's mean residual (relative to the face size, the outer eye
corners' distance), the share of template vertices that found the mesh, and how far the
template had to bend away from a similarity (`bend_of`: a non-face takes the template's shape
only by bending it far).
"""

from __future__ import annotations

import io
import sys
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from ..core.atomic import write_bytes_atomic
from ..core.errors import FaceretError
from ..core.landmarks import IBUG_COUNT, LandmarkFile
from ..core.load import load_mesh
from ..core.mesh import Mesh
from ..core.region import Region, vertex_components
from ..core.region import select_part as shared_select_part
from ..pictures.figures import save_png, shaded_front_view
from .ict_import import load_packed
from .remesh import boundary_edges, boundary_loops, decimate, unique_edges

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

TEMPLATE_DIR = Path(__file__).resolve().parent / "templates"
DEFAULT_TEMPLATE = TEMPLATE_DIR / "ict_face_template.npz"
TEMPLATE_VERTICES = 1500

# ibug landmarks on an upper / lower lip or eyelid: snapped on their side of an open slit
UPPER = frozenset((37, 38, 43, 44, 49, 50, 51, 52, 53, 61, 62, 63))
LOWER = frozenset((40, 41, 46, 47, 55, 56, 57, 58, 59, 65, 66, 67))

# residual / face size and matched share past which the result is reported as poor
POOR_RESIDUAL = 0.03
POOR_MATCHED = 0.6
# how far the template bent away from its best similarity, / face size: faces (realistic,
# stylised, the demo masks) measured 0.02..0.07, a sphere 0.58, a face turned wrongly 0.14
POOR_BEND = 0.12
# components smaller than this share of the largest one's area are not the face
MIN_COMPONENT_AREA = 0.1

AXES = {"+x": 0, "-x": 0, "+y": 1, "-y": 1, "+z": 2, "-z": 2}


# --------------------------------------------------------------------------- the template


@dataclass
class Template:
    """A face with known landmarks: positions (any unit), triangles, 68 ibug vertex indices."""

    positions: F64
    triangles: I64
    landmarks: I64
    source: str = ""

    @staticmethod
    def load(path: str | Path = DEFAULT_TEMPLATE) -> Template:
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                positions = np.asarray(z["positions"], np.float64)
                triangles = np.asarray(z["triangles"], np.int64)
                landmarks = np.asarray(z["landmarks68"], np.int64)
                source = str(z["source"]) if "source" in z.files else ""
        except (OSError, KeyError, ValueError) as e:
            raise FaceretError(f"{p}: not a landmark template ({e})") from None
        if landmarks.shape != (IBUG_COUNT,) or landmarks.max() >= len(positions):
            raise FaceretError(f"{p}: 'landmarks68' must be 68 vertex indices")
        return Template(positions, triangles, landmarks, source)

    def save(self, path: str | Path, kept: I64 | None = None) -> None:
        arrays: dict[str, Any] = {
            "positions": self.positions.astype(np.float32),
            "triangles": self.triangles.astype(np.int32),
            "landmarks68": self.landmarks.astype(np.int32),
            "source": np.array(self.source),
        }
        if kept is not None:
            arrays["source_vertices"] = kept.astype(np.int32)
        write_bytes_atomic(Path(path), _npz_bytes(arrays))


def _npz_bytes(arrays: dict[str, Any]) -> bytes:
    """A compressed .npz with fixed time stamps: the same arrays give the same bytes."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for name, value in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, member.getvalue())
    return buffer.getvalue()


def make_template(npz: str | Path, vertices: int = TEMPLATE_VERTICES) -> tuple[Template, I64]:
    """The ICT-FaceKit neutral's narrow face area decimated to `vertices` (slits kept open,
    landmarks kept), and the ICT vertex index of each template vertex."""
    arrays = load_packed(npz)
    if "landmarks68" not in arrays:
        raise FaceretError(f"{npz}: no 'landmarks68' (not an ICT face npz?)")
    n = int(arrays.get("narrow_face_vertices", 6706))
    tris = np.asarray(arrays["triangles"], np.int64)
    tris = tris[(tris < n).all(axis=1)]
    rest = np.asarray(arrays["neutral"][:n], np.float64)
    landmarks = np.asarray(arrays["landmarks68"], np.int64)
    dec = decimate(rest, tris, vertices, protected=landmarks)
    new_index = np.full(n, -1, np.int64)
    new_index[dec.kept] = np.arange(dec.kept.size)
    template = Template(
        positions=rest[dec.kept],
        triangles=dec.triangles,
        landmarks=new_index[landmarks],
        source=f"ICT-FaceKit generic neutral, narrow face ({n} vertices) decimated to "
        f"{dec.vertex_count} by faceret_train.characters.remesh.decimate, landmarks kept",
    )
    return template, dec.kept


# --------------------------------------------------------------------------- geometry helpers


def vertex_normals(positions: F64, triangles: I64) -> F64:
    """Area-weighted vertex normals (unit; zero for a vertex on no triangle)."""
    p = positions
    n = np.cross(p[triangles[:, 1]] - p[triangles[:, 0]], p[triangles[:, 2]] - p[triangles[:, 0]])
    out = np.zeros_like(p)
    for c in range(3):
        np.add.at(out, triangles[:, c], n)
    return out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-30)


def edges_of(triangles: I64, vertex_count: int) -> I64:
    return unique_edges(triangles, vertex_count)


def boundary_mask(triangles: I64, vertex_count: int) -> NDArray[np.bool_]:
    mask = np.zeros(vertex_count, bool)
    mask[boundary_edges(triangles, vertex_count).reshape(-1)] = True
    return mask


def axis_rotation(up: str, forward: str) -> F64:
    """The rotation taking the file's axes to faceret's (+Y up, +Z forward, +X = up × forward,
    the subject's left)."""
    try:
        u = _axis_vector(up)
        f = _axis_vector(forward)
    except KeyError as e:
        raise FaceretError(f"--up/--forward: '{e.args[0]}' is not one of ±x, ±y, ±z") from None
    if abs(float(u @ f)) > 0.5:
        raise FaceretError(f"--up {up} and --forward {forward} are the same axis")
    return np.stack([np.cross(u, f), u, f])


def _axis_vector(name: str) -> F64:
    key = name.strip().lower()
    if key in ("x", "y", "z"):
        key = "+" + key
    v = np.zeros(3)
    v[AXES[key]] = -1.0 if key.startswith("-") else 1.0
    return v


def axis_name(v: F64) -> str:
    i = int(np.argmax(np.abs(v)))
    return ("+" if v[i] > 0 else "-") + "xyz"[i]


def all_orientations() -> list[F64]:
    """The 24 axis-aligned rotations (rows: the file axes that become x, y, z)."""
    out = []
    for up in ("+x", "-x", "+y", "-y", "+z", "-z"):
        for forward in ("+x", "-x", "+y", "-y", "+z", "-z"):
            if up[1] != forward[1]:
                out.append(axis_rotation(up, forward))
    return out


# --------------------------------------------------------------------------- the target surface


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


# --------------------------------------------------------------------------- rigid stage


def similarity(src: F64, dst: F64, w: F64) -> tuple[float, F64, F64]:
    """Weighted Umeyama: (s, R, t) minimising Σ w |s R src + t − dst|²."""
    ws = w / w.sum()
    mu_s = ws @ src
    mu_d = ws @ dst
    a = src - mu_s
    b = dst - mu_d
    cov = (b * ws[:, None]).T @ a
    u, sig, vt = np.linalg.svd(cov)
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    r = u @ np.diag(d) @ vt
    var = float(ws @ (a * a).sum(axis=1))
    s = float((sig * d).sum() / max(var, 1e-30))
    return s, r, mu_d - s * r @ mu_s


@dataclass
class _Cloud:
    points: F64
    normals: F64
    tree: cKDTree


def _cloud(points: F64, normals: F64) -> _Cloud:
    return _Cloud(points, normals, cKDTree(points))


def _front_width(points: F64, normals: F64) -> float:
    front = normals[:, 2] > 0.3
    x = points[front, 0] if front.sum() >= 10 else points[:, 0]
    lo, hi = np.percentile(x, [1.0, 99.0])
    return float(hi - lo)


def _symmetric_icp(
    tpl: _Cloud, tgt: _Cloud, s: float, r: F64, t: F64, taus: list[float]
) -> tuple[float, F64, F64, float]:
    """Similarity ICP with correspondences both ways (template→target and target→template),
    each kept within τ (in template units) and with agreeing normals; returns (s, R, t,
    score), the score the truncated symmetric chamfer distance at the last τ, relative to τ²."""
    score = np.inf
    for tau_template in taus:
        tau = tau_template * s  # τ is in the template's unit, distances in the target's
        moved = s * tpl.points @ r.T + t
        mn = tpl.normals @ r.T
        d1, j1 = tgt.tree.query(moved, distance_upper_bound=tau)
        ok1 = np.isfinite(d1)
        ok1[ok1] &= (mn[ok1] * tgt.normals[j1[ok1]]).sum(axis=1) > 0.3
        tree = cKDTree(moved)
        d2, j2 = tree.query(tgt.points, distance_upper_bound=tau)
        ok2 = np.isfinite(d2)
        ok2[ok2] &= (mn[j2[ok2]] * tgt.normals[ok2]).sum(axis=1) > 0.3
        src = np.concatenate([tpl.points[ok1], tpl.points[j2[ok2]]])
        dst = np.concatenate([tgt.points[j1[ok1]], tgt.points[ok2]])
        if len(src) < 20:
            return s, r, t, np.inf
        s, r, t = similarity(src, dst, np.ones(len(src)))
        e1 = np.where(ok1, np.minimum(d1, tau), tau)
        e2 = np.where(ok2, np.minimum(d2, tau), tau)
        score = float(np.mean(e1 * e1) + np.mean(e2 * e2)) / (tau * tau)
    return s, r, t, score


def _subsample(n: int, count: int, seed: int = 0) -> I64:
    if n <= count:
        return np.arange(n, dtype=np.int64)
    return np.sort(np.random.default_rng(seed).choice(n, count, replace=False))


@dataclass
class Coarse:
    scale: float
    rotation: F64
    translation: F64
    score: float


def coarse_align(
    template: _Cloud, nose: F64, face_size: float, target: Surface, thorough: bool = True
) -> Coarse:
    """The template (in its own frame) onto the target: scale from the front widths, nose tips
    together, then the best of several symmetric ICP starts (scales × vertical offsets)."""
    tp = target.positions
    pick = _subsample(len(tp), 2500 if thorough else 1200, seed=1)
    tgt = _cloud(tp[pick], target.normals[pick])
    s0 = _front_width(tgt.points, tgt.normals) / _front_width(template.points, template.normals)
    front = tgt.normals[:, 2] > 0.0
    candidates = tgt.points[front] if front.sum() >= 10 else tgt.points
    tip = candidates[int(np.argmax(candidates[:, 2]))]
    scales = (0.8, 1.0, 1.25) if thorough else (1.0,)
    offsets = (-0.4, 0.0, 0.4) if thorough else (0.0,)
    taus = [x * face_size for x in (0.5, 0.5, 0.3, 0.3, 0.2, 0.2, 0.15, 0.1, 0.1, 0.1)]
    if not thorough:
        taus = taus[::2]
    best = Coarse(1.0, np.eye(3), np.zeros(3), np.inf)
    for k in scales:
        for dy in offsets:
            s = s0 * k
            t = tip - s * nose + np.array([0.0, dy * face_size * s, 0.0])
            s1, r1, t1, score = _symmetric_icp(template, tgt, s, np.eye(3), t, taus)
            if score < best.score:
                best = Coarse(s1, r1, t1, score)
    return best


# --------------------------------------------------------------------------- non-rigid stage


@dataclass
class Nicp:
    positions: F64  # deformed template vertices (target frame)
    residual: float  # mean distance of the matched template vertices, / face size
    matched: float  # share of template vertices with a correspondence at the end


def _stiffness_matrix(edges: I64, n: int, gamma: float) -> sparse.csr_matrix:
    """(L ⊗ G²): the Laplacian of the template graph times the affine-block weights."""
    e = len(edges)
    m = sparse.csr_matrix(
        (
            np.r_[np.ones(e), -np.ones(e)],
            (np.r_[np.arange(e), np.arange(e)], np.r_[edges[:, 0], edges[:, 1]]),
        ),
        shape=(e, n),
    )
    lap = (m.T @ m).tocsr()
    return sparse.kron(lap, sparse.diags([1.0, 1.0, 1.0, gamma * gamma])).tocsc()


def nicp(
    template_points: F64,
    template_triangles: I64,
    template_boundary: NDArray[np.bool_],
    target: Surface,
    face_size: float,
    stiffness: tuple[float, ...] = (50.0, 20.0, 10.0, 5.0, 2.0, 1.0),
    iterations: int = 3,
    symmetric: float = 1.0,
    rim_weight: float = 5.0,
    far: float = 0.3,
    normal_min: float = 0.5,
) -> Nicp:
    """Optimal-step non-rigid ICP (Amberg et al. 2007) of the (already aligned) template onto
    the target: one affine 3×4 per template vertex, Σ data + α² Σ_edges |X_i − X_j|²_G."""
    n = len(template_points)
    scale = face_size
    v = template_points / scale  # unit face: stiffness values do not depend on the unit
    homo = np.concatenate([v, np.ones((n, 1))], axis=1)
    edges = edges_of(template_triangles, n)
    stiff = _stiffness_matrix(edges, n, gamma=1.0)
    rows = np.repeat(np.arange(n), 4)
    cols = (4 * np.arange(n)[:, None] + np.arange(4)).reshape(-1)
    d = sparse.csr_matrix((homo.reshape(-1), (rows, cols)), shape=(n, 4 * n))
    x = np.tile(np.vstack([np.eye(3), np.zeros((1, 3))]), (n, 1))  # identity affine per vertex
    # target samples: vertices and triangle centroids (a coarse mesh is matched between vertices)
    tp, tt = target.positions / scale, target.triangles
    centroid = tp[tt].mean(axis=1)
    cn = np.cross(tp[tt[:, 1]] - tp[tt[:, 0]], tp[tt[:, 2]] - tp[tt[:, 0]])
    cn /= np.maximum(np.linalg.norm(cn, axis=1, keepdims=True), 1e-30)
    pts = np.concatenate([tp, centroid])
    nrm = np.concatenate([target.normals, cn])
    on_boundary = np.concatenate([target.boundary, target.boundary[tt].any(axis=1)])
    tree = cKDTree(pts)
    rims = _paired_slits(v, template_triangles, tp, tt)
    deformed = v.copy()
    matched = np.zeros(n, bool)
    dist = np.zeros(n)
    reach = np.geomspace(far, 0.04, len(stiffness)) if len(stiffness) > 1 else [0.04]
    for alpha, floor in zip(stiffness, reach, strict=True):
        lhs_stiff = (alpha * alpha) * stiff
        for _ in range(iterations):
            deformed = np.asarray(d @ x)
            dn = vertex_normals(deformed, template_triangles)
            dist, j = tree.query(deformed)
            ok = (nrm[j] * dn).sum(axis=1) > normal_min
            ok &= ~(on_boundary[j] & ~template_boundary)  # a rim matches only a rim
            limit = max(3.0 * float(np.median(dist[ok])) if ok.any() else 0.0, 0.04)
            ok &= dist < limit
            back_limit = max(limit, float(floor))
            matched = ok
            # point-to-plane: the foot of the perpendicular on the sample's tangent plane
            c = pts[j]
            off = ((deformed - c) * nrm[j]).sum(axis=1)
            u = deformed - off[:, None] * nrm[j]
            w = ok.astype(np.float64)
            dw = sparse.diags(w) @ d
            lhs = lhs_stiff + d.T @ dw
            rhs = dw.T @ u
            if symmetric:
                # and target → template: each target sample near the face pulls its nearest
                # template vertex (this moves features onto features, not only onto the surface)
                back_d, back_i = cKDTree(deformed).query(pts, distance_upper_bound=back_limit)
                back = np.isfinite(back_d) & ~on_boundary
                back[back] &= ~template_boundary[back_i[back]]
                back[back] &= (nrm[back] * dn[back_i[back]]).sum(axis=1) > normal_min
                bi = back_i[back]
                if bi.size:
                    weight = symmetric * n / bi.size
                    db = sparse.csr_matrix(
                        (
                            homo[bi].reshape(-1),
                            (
                                np.repeat(np.arange(bi.size), 4),
                                (4 * bi[:, None] + np.arange(4)).reshape(-1),
                            ),
                        ),
                        shape=(bi.size, 4 * n),
                    )
                    lhs = lhs + weight * (db.T @ db)
                    rhs = rhs + weight * (db.T @ pts[back])
            for t_loop, goals in rims:
                # a slit's rim onto the target's slit rim, in the front view only (the depth of
                # a rim differs between designs: ICT's lips curl inwards)
                goal = deformed[t_loop].copy()
                goal[:, :2] = goals
                dr = d[t_loop]
                lhs = lhs + rim_weight * (dr.T @ dr)
                rhs = rhs + rim_weight * (dr.T @ goal)
            x_new = splu(lhs.tocsc()).solve(rhs)
            step = float(np.abs(x_new - x).max())
            x = x_new
            if step < 1e-4:
                break
    deformed = np.asarray(d @ x)
    dist, _ = tree.query(deformed)
    residual = float(dist[matched].mean()) if matched.any() else np.inf
    return Nicp(positions=deformed * scale, residual=residual, matched=float(matched.mean()))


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


def _paired_slits(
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


# --------------------------------------------------------------------------- snapping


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


def snap_landmarks(deformed: F64, template: Template, target: Surface) -> tuple[I64, F64]:
    """Each deformed template landmark (in ibug order) to the nearest target vertex not taken
    whose normal agrees; a landmark of an upper lip or lid snaps to no vertex below an open
    slit of the target (`slit_sides`), a lower one to none above. `target` is in the
    template's frame (+Y up). Returns the target (welded) vertex indices and snap distances."""
    tnormals = vertex_normals(deformed, template.triangles)
    tree = cKDTree(target.positions)
    side = slit_sides(target)
    taken: set[int] = set()
    out = np.empty(IBUG_COUNT, np.int64)
    dist = np.empty(IBUG_COUNT)
    k = min(32, len(target.positions))
    for i, lm in enumerate(template.landmarks.tolist()):
        p = deformed[lm]
        want = 1.0 if i in UPPER else -1.0 if i in LOWER else 0.0
        d, js = tree.query(p, k=k)
        choice = None
        for dj, j in zip(np.atleast_1d(d).tolist(), np.atleast_1d(js).tolist(), strict=True):
            if j in taken or float(target.normals[j] @ tnormals[lm]) < 0.0:
                continue
            if want and side[j] == -want:
                continue
            choice = (j, dj)
            break
        if choice is None:  # no candidate passes: the nearest free vertex
            dd = np.linalg.norm(target.positions - p, axis=1)
            dd[list(taken)] = np.inf
            j = int(np.argmin(dd))
            choice = (j, float(dd[j]))
        taken.add(choice[0])
        out[i] = choice[0]
        dist[i] = choice[1]
    return out, dist


# --------------------------------------------------------------------------- the whole placement


@dataclass
class Placement:
    """The 68 landmarks placed on a mesh (file vertex indices) and how well it went."""

    indices: I64
    residual: float  # registration mean residual / face size
    matched: float  # share of template vertices that found the mesh
    snap: float  # mean landmark snap distance / face size
    bend: float  # mean distance of the deformed template from its best similarity / face size
    face_size: float  # outer eye corners' distance on the mesh, in the mesh's unit
    rotation: F64  # file axes → faceret's (+Y up, +Z forward)
    orientation_note: str = ""
    seconds: dict[str, float] = field(default_factory=dict)
    deformed: F64 | None = None  # the deformed template in faceret's axes (for pictures)
    dropped_components: int = 0

    @property
    def poor(self) -> bool:
        return self.residual > POOR_RESIDUAL or self.matched < POOR_MATCHED or self.bend > POOR_BEND

    def summary(self) -> str:
        verdict = "POOR: check and correct them" if self.poor else "good"
        return (
            f"registration residual {100 * self.residual:.2f}% of the face size, "
            f"{100 * self.matched:.0f}% of the template matched, bent {100 * self.bend:.1f}% "
            f"from its best similarity, landmarks snapped {100 * self.snap:.2f}% away on "
            f"average: {verdict}"
        )


def bend_of(rest: F64, deformed: F64, face_size: float) -> float:
    """Mean distance of the deformed template from the similarity that best fits it to its
    rest shape, relative to the face size (in the deformed template's scale)."""
    s, r, t = similarity(rest, deformed, np.ones(len(rest)))
    fitted = s * rest @ r.T + t
    return float(np.linalg.norm(deformed - fitted, axis=1).mean()) / (s * face_size)


def _template_frame(template: Template) -> tuple[F64, F64, float]:
    p = template.positions
    lm = template.landmarks
    face = float(np.linalg.norm(p[lm[45]] - p[lm[36]]))
    return p, p[lm[30]], face


def _choose_orientation(
    tcloud: _Cloud,
    nose: F64,
    face: float,
    surface: Surface,
    rotation: F64,
    fixed: bool,
    check: bool,
) -> tuple[F64, Surface, Coarse, str]:
    """The coarse fit in the given axes; with `check`, also in the other 23 axis-aligned
    turns: one that fits clearly better (truncated chamfer under 0.7×) is used when the axes
    were not `fixed` by the caller, and named in the note either way."""
    chosen = surface.rotated(rotation)
    coarse = coarse_align(tcloud, nose, face, chosen)
    if not check:
        return rotation, chosen, coarse, ""
    best_r, best_score = rotation, coarse.score
    for r in all_orientations():
        if not np.allclose(r, rotation):
            c = coarse_align(tcloud, nose, face, surface.rotated(r), thorough=False)
            if c.score < best_score:
                best_r, best_score = r, c.score
    if not best_score < 0.7 * coarse.score:
        return rotation, chosen, coarse, ""
    hint = f"--up={axis_name(best_r[1])} --forward={axis_name(best_r[2])}"
    if fixed:
        return rotation, chosen, coarse, f"warning: the face fits better with {hint}"
    trial = surface.rotated(best_r)
    c = coarse_align(tcloud, nose, face, trial)
    if not c.score < 0.7 * coarse.score:
        return rotation, chosen, coarse, ""
    note = f"note: the mesh is not +Y up, +Z forward; it fits as {hint} (used; --up/--forward)"
    return best_r, trial, c, note


def place_landmarks(
    mesh: Mesh,
    *,
    part: str | None = None,
    up: str | None = None,
    forward: str | None = None,
    template: Template | None = None,
    check_orientation: bool = True,
) -> Placement:
    """The 68 ibug landmarks on `mesh` (see the module docstring)."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    tpl = template if template is not None else Template.load()
    region = select_part(mesh, part)
    fixed = up is not None or forward is not None
    rotation = axis_rotation(up or "+y", forward or "+z")
    surface = build_surface(region.mesh.positions, region.mesh.triangles, region.to_full, np.eye(3))
    if len(surface.positions) < IBUG_COUNT:
        raise FaceretError(
            f"the face has {len(surface.positions)} vertices, fewer than the 68 landmarks"
        )
    tp, nose, tpl_face = _template_frame(tpl)
    tnormals = vertex_normals(tp, tpl.triangles)
    pick = _subsample(len(tp), 600)
    tcloud = _cloud(tp[pick], tnormals[pick])
    timings["prepare"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rotation, chosen, coarse, note = _choose_orientation(
        tcloud, nose, tpl_face, surface, rotation, fixed, check_orientation
    )
    timings["rigid"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    # the target in the template's frame: inverse of the similarity (template → target)
    s, r, t = coarse.scale, coarse.rotation, coarse.translation
    in_template = Surface(
        positions=((chosen.positions - t) @ r) / s,
        triangles=chosen.triangles,
        normals=chosen.normals @ r,
        boundary=chosen.boundary,
        to_file=chosen.to_file,
        rotation=chosen.rotation,
    )
    t_boundary = boundary_mask(tpl.triangles, len(tp))
    fit = nicp(tp, tpl.triangles, t_boundary, in_template, tpl_face)
    timings["nonrigid"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    welded, snap = snap_landmarks(fit.positions, tpl, in_template)
    indices = chosen.to_file[welded]
    timings["snap"] = time.perf_counter() - t0
    lm = chosen.positions[welded]
    face_size = float(np.linalg.norm(lm[45] - lm[36]))
    return Placement(
        indices=indices.astype(np.int64),
        residual=fit.residual,
        matched=fit.matched,
        snap=float(snap.mean()) / tpl_face,
        bend=bend_of(tp, fit.positions, tpl_face),
        face_size=face_size,
        rotation=rotation,
        orientation_note=note,
        seconds=timings,
        deformed=s * fit.positions @ r.T + t,
        dropped_components=surface.dropped_components,
    )


def landmark_file(placement: Placement) -> LandmarkFile:
    return LandmarkFile(indices=[int(i) for i in placement.indices])


__all__ = [
    "DEFAULT_TEMPLATE",
    "Placement",
    "Template",
    "axis_rotation",
    "build_surface",
    "coarse_align",
    "landmark_file",
    "make_template",
    "nicp",
    "place_landmarks",
    "select_part",
    "snap_landmarks",
]


# --------------------------------------------------------------------------- the picture


def landmark_picture(
    positions: F64,
    triangles: I64,
    indices: I64,
    out: str | Path,
    title: str,
    truth: I64 | None = None,
) -> None:
    """Front view with the 68 numbered landmarks and a side view (from the subject's right),
    positions in faceret's axes; `truth` adds the true landmarks (green) and the error lines."""
    import matplotlib.pyplot as plt

    p = np.asarray(positions, np.float64)
    side = np.stack([-p[:, 2], p[:, 1], -p[:, 0]], axis=1)  # turned: the right cheek faces us
    fig, axes = plt.subplots(1, 2, figsize=(15, 9), gridspec_kw={"width_ratios": [1.25, 1]})
    for ax, view in zip(axes, (p, side), strict=True):
        tri = np.asarray(triangles, np.int64)
        shaded_front_view(ax, view.astype(np.float32), tri)
        pts = view[indices]
        if truth is not None:
            true = view[truth]
            for a, b in zip(pts, true, strict=True):
                ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:red", lw=0.8, zorder=3)
            ax.scatter(true[:, 0], true[:, 1], s=10, c="tab:green", zorder=4)
        ax.scatter(pts[:, 0], pts[:, 1], s=12, c="tab:blue", zorder=5)
    for k, (x, y) in enumerate(p[indices][:, :2]):
        axes[0].annotate(
            str(k), (x, y), fontsize=6, color="navy", xytext=(2, 2), textcoords="offset points"
        )
    axes[0].set_title(title)
    axes[1].set_title("side (subject's right)")
    fig.tight_layout()
    save_png(fig, Path(out), dpi=80)


# --------------------------------------------------------------------------- the command


def picture_path_for(landmarks_out: Path) -> Path:
    return landmarks_out.with_suffix(".png")


def write_placement(
    mesh: Mesh,
    placement: Placement,
    out: Path,
    picture: Path | None,
    inputs: list[Path],
    title: str,
) -> None:
    """The landmark file (and picture) of a placement, atomically, never over an input."""
    resolved = {Path(p).resolve() for p in inputs}
    for written in (out, picture):
        if written is not None and written.resolve() in resolved:
            raise FaceretError(f"{written}: refusing to write over an input")
    landmark_file(placement).save(out)
    if picture is not None:
        landmark_picture(
            mesh.positions.astype(np.float64) @ placement.rotation.T,
            mesh.triangles,
            placement.indices,
            picture,
            title,
        )


def landmarks_for_fit(
    side: str, mesh_path: Path, out_dir: Path, part: str | None, inputs: list[Path]
) -> Path:
    """`fit` without `--SIDE-landmarks`: place them, write OUT/auto_SIDE_landmarks.json and its
    picture, say so; returns the landmark file's path."""
    mesh = load_mesh(mesh_path)
    out = out_dir / f"auto_{side}_landmarks.json"
    picture = picture_path_for(out)
    t0 = time.perf_counter()
    placement = place_landmarks(mesh, part=part)
    if placement.orientation_note:
        print(f"{side}: {placement.orientation_note}")
    write_placement(mesh, placement, out, picture, inputs, f"{mesh_path.name}: 68 landmarks")
    print(
        f"{side}: no --{side}-landmarks given: placed the 68 landmarks on {mesh_path} in "
        f"{time.perf_counter() - t0:.1f} s ({placement.summary()}); wrote {out} and {picture} "
        f"(check or correct them: faceret view ANIM --edit-landmarks {side} "
        f"--{side}-landmarks {out})"
    )
    if placement.poor:
        print(
            f"warning: the {side} landmarks may be wrong; check {picture} and pass "
            f"--{side}-landmarks with corrected ones",
            file=sys.stderr,
        )
    return out
