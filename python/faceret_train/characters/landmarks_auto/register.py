"""The template registered onto the mesh: a rough similarity (step 3: symmetric truncated ICP from
several starts) and non-rigid ICP (step 4: Amberg, Romdhani & Vetter 2007)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse.linalg import splu
from scipy.spatial import cKDTree

from .geometry import F64, I64, edges_of, similarity, vertex_normals
from .slits import paired_slits
from .surface import Surface


@dataclass
class Cloud:
    points: F64
    normals: F64
    tree: cKDTree


def cloud(points: F64, normals: F64) -> Cloud:
    return Cloud(points, normals, cKDTree(points))


def _front_width(points: F64, normals: F64) -> float:
    front = normals[:, 2] > 0.3
    x = points[front, 0] if front.sum() >= 10 else points[:, 0]
    lo, hi = np.percentile(x, [1.0, 99.0])
    return float(hi - lo)


def _symmetric_icp(
    tpl: Cloud, tgt: Cloud, s: float, r: F64, t: F64, taus: list[float]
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


def subsample(n: int, count: int, seed: int = 0) -> I64:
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
    template: Cloud, nose: F64, face_size: float, target: Surface, thorough: bool = True
) -> Coarse:
    """The template (in its own frame) onto the target: scale from the front widths, nose tips
    together, then the best of several symmetric ICP starts (scales × vertical offsets)."""
    tp = target.positions
    pick = subsample(len(tp), 2500 if thorough else 1200, seed=1)
    tgt = cloud(tp[pick], target.normals[pick])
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
    rims = paired_slits(v, template_triangles, tp, tt)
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
