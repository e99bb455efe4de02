"""The geometry the placement works with: vertex normals, edges, the boundary, the axis turns
tried, and the best similarity between two point sets."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...core.errors import FaceretError
from ..remesh import boundary_edges, unique_edges

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
AXES = {"+x": 0, "-x": 0, "+y": 1, "-y": 1, "+z": 2, "-z": 2}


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
