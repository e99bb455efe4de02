"""Classical retargeting baselines the network is measured against (bundle/evaluate.py).

- **zero motion**: the target's rest shape for every frame.
- **landmark RBF**: A's 88 landmark displacements, turned and scaled by the similarity
  transform that best maps A's rest landmarks onto B's (Umeyama, least squares), move B's
  landmarks; B's other vertices follow by radial-basis interpolation over B's rest positions
  (kernel φ(r) = r, the 3-D biharmonic spline, plus an affine term).
- **dense nearest point**: A's rest mesh is warped onto B's (the landmark similarity plus an
  RBF of the landmark residuals); each B vertex copies the displacement of its closest point
  on the warped A surface (barycentric blend of that triangle's vertices), turned and scaled by
  the similarity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..data import Character

F64 = NDArray[np.float64]


def similarity_fit(src: F64, dst: F64) -> tuple[float, F64, F64]:
    """(s, R, t) minimising Σ |s R src_i + t − dst_i|² (Umeyama 1991; R a proper rotation)."""
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / src.shape[0]
    u, sig, vt = np.linalg.svd(cov)
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    r = u @ np.diag(d) @ vt
    var_s = (xs * xs).sum() / src.shape[0]
    s = float((sig * d).sum() / var_s) if var_s > 0 else 1.0
    t = mu_d - s * r @ mu_s
    return s, r, t


def rbf_matrix(centres: F64, points: F64) -> F64:
    """(P, K) matrix M: the φ(r) = r spline with an affine term through values at `centres`,
    evaluated at `points`, is M @ values (linear in the values)."""
    c = np.asarray(centres, np.float64)
    p = np.asarray(points, np.float64)
    k = c.shape[0]
    phi = np.linalg.norm(c[:, None] - c[None], axis=2)
    poly = np.concatenate([np.ones((k, 1)), c], axis=1)
    system = np.zeros((k + 4, k + 4))
    system[:k, :k] = phi
    system[:k, k:] = poly
    system[k:, :k] = poly.T
    inv = np.linalg.pinv(system)[:, :k]  # (K+4, K): coefficients per unit value
    rows = []
    for s in range(0, p.shape[0], 4096):
        q = p[s : s + 4096]
        basis = np.concatenate(
            [np.linalg.norm(q[:, None] - c[None], axis=2), np.ones((q.shape[0], 1)), q], axis=1
        )
        rows.append(basis @ inv)
    return np.concatenate(rows)


class ZeroMotion:
    name = "zero_motion"

    def __init__(self, a: Character, b: Character) -> None:
        self.rest = b.mesh.positions.astype(np.float32)

    def predict(self, a_frames: NDArray[np.float32]) -> NDArray[np.float32]:
        return np.repeat(self.rest[None], a_frames.shape[0], axis=0)


class LandmarkRBF:
    name = "landmark_rbf"

    def __init__(self, a: Character, b: Character) -> None:
        self.a_rest = a.mesh.positions.astype(np.float64)
        self.b_rest = b.mesh.positions.astype(np.float64)
        self.lm_a, self.lm_b = a.landmarks, b.landmarks
        self.s, self.r, _ = similarity_fit(self.a_rest[self.lm_a], self.b_rest[self.lm_b])
        self.m = rbf_matrix(self.b_rest[self.lm_b], self.b_rest)

    def predict(self, a_frames: NDArray[np.float32]) -> NDArray[np.float32]:
        d_a = a_frames[:, self.lm_a].astype(np.float64) - self.a_rest[self.lm_a][None]
        d_b = self.s * d_a @ self.r.T  # (F, 88, 3)
        disp = np.einsum("vk,fkc->fvc", self.m, d_b)
        return (self.b_rest[None] + disp).astype(np.float32)


def _closest_on_triangles(p: F64, a: F64, b: F64, c: F64) -> tuple[F64, F64]:
    """Closest points of `p` (N, 3) on triangles (a, b, c) (N, 3 each): barycentric (N, 3)
    and squared distance (N,) (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = (ab * ap).sum(1), (ac * ap).sum(1)
    bp = p - b
    d3, d4 = (ab * bp).sum(1), (ac * bp).sum(1)
    cp = p - c
    d5, d6 = (ab * cp).sum(1), (ac * cp).sum(1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    n = p.shape[0]
    bary = np.zeros((n, 3))
    done = np.zeros(n, bool)

    def put(mask: NDArray[np.bool_], u: F64, v: F64, w: F64) -> None:
        m = mask & ~done
        bary[m, 0], bary[m, 1], bary[m, 2] = u[m], v[m], w[m]
        done[m] = True

    zero, one = np.zeros(n), np.ones(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        put((d1 <= 0) & (d2 <= 0), one, zero, zero)  # vertex a
        put((d3 >= 0) & (d4 <= d3), zero, one, zero)  # vertex b
        v_ab = d1 / (d1 - d3)
        put((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - v_ab, v_ab, zero)  # edge ab
        put((d6 >= 0) & (d5 <= d6), zero, zero, one)  # vertex c
        w_ac = d2 / (d2 - d6)
        put((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - w_ac, zero, w_ac)  # edge ac
        w_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        put((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), zero, 1 - w_bc, w_bc)  # edge bc
        denom = 1.0 / (va + vb + vc)
        v_in, w_in = vb * denom, vc * denom
        put(np.ones(n, bool), 1 - v_in - w_in, v_in, w_in)  # inside
    bary = np.nan_to_num(bary, nan=1.0 / 3.0)
    q = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return bary, ((q - p) ** 2).sum(1)


def nearest_vertices(points: F64, cloud: F64, k: int) -> NDArray[np.int64]:
    """(N, k) indices of the k nearest `cloud` points to each point (brute force, chunked)."""
    k = min(k, cloud.shape[0])
    out = np.empty((points.shape[0], k), np.int64)
    cn = (cloud * cloud).sum(1)
    for s in range(0, points.shape[0], 1024):
        q = points[s : s + 1024]
        d = (q * q).sum(1)[:, None] - 2 * q @ cloud.T + cn[None]
        part = np.argpartition(d, k - 1, axis=1)[:, :k]
        order = np.take_along_axis(d, part, 1).argsort(1)
        out[s : s + 1024] = np.take_along_axis(part, order, 1)
    return out


@dataclass
class SurfaceMap:
    """For each query point: the vertices and barycentric weights of its closest point."""

    vertices: NDArray[np.int64]  # (N, 3)
    weights: F64  # (N, 3)


def closest_surface_points(
    points: F64, positions: F64, triangles: NDArray[np.int64], k: int = 8
) -> SurfaceMap:
    """Closest point on the mesh for each point, searched over the triangles around its k
    nearest vertices (exact for reasonable meshes, cheap for any size)."""
    near = nearest_vertices(points, positions, k)
    n_v = positions.shape[0]
    counts = np.bincount(triangles.reshape(-1), minlength=n_v)
    width = int(counts.max()) if counts.size else 0
    incident = np.full((n_v, max(width, 1)), -1, np.int64)
    corner_v = triangles.reshape(-1)
    corner_t = np.repeat(np.arange(triangles.shape[0]), 3)
    order = np.argsort(corner_v, kind="stable")
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(order.size) - start[corner_v[order]]
    incident[corner_v[order], slot] = corner_t[order]
    cand = incident[near].reshape(points.shape[0], -1)  # (N, k·width)
    best_d = np.full(points.shape[0], np.inf)
    best_t = np.zeros(points.shape[0], np.int64)
    best_b = np.tile(np.array([1.0, 0.0, 0.0]), (points.shape[0], 1))
    for j in range(cand.shape[1]):
        t = cand[:, j]
        ok = t >= 0
        if not ok.any():
            continue
        tri = triangles[t[ok]]
        bary, d = _closest_on_triangles(
            points[ok], positions[tri[:, 0]], positions[tri[:, 1]], positions[tri[:, 2]]
        )
        rows = np.flatnonzero(ok)
        better = d < best_d[rows]
        r = rows[better]
        best_d[r], best_t[r], best_b[r] = d[better], t[ok][better], bary[better]
    return SurfaceMap(vertices=triangles[best_t], weights=best_b)


class NearestPoint:
    name = "nearest_point"

    def __init__(self, a: Character, b: Character) -> None:
        a_rest = a.mesh.positions.astype(np.float64)
        b_rest = b.mesh.positions.astype(np.float64)
        self.a_rest, self.b_rest = a_rest, b_rest
        la, lb = a_rest[a.landmarks], b_rest[b.landmarks]
        self.s, self.r, t = similarity_fit(la, lb)
        moved = self.s * a_rest @ self.r.T + t
        residual = lb - (self.s * la @ self.r.T + t)
        warped = moved + rbf_matrix(la, a_rest) @ residual
        self.map = closest_surface_points(b_rest, warped, a.mesh.triangles.astype(np.int64))

    def predict(self, a_frames: NDArray[np.float32]) -> NDArray[np.float32]:
        d_a = a_frames.astype(np.float64) - self.a_rest[None]
        m = self.map
        d = (d_a[:, m.vertices] * m.weights[None, :, :, None]).sum(axis=2)  # (F, V_B, 3)
        return (self.b_rest[None] + self.s * d @ self.r.T).astype(np.float32)


BASELINES = (ZeroMotion, LandmarkRBF, NearestPoint)
