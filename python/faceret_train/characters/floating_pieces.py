"""Floating pieces: separate strips inside a face mesh, as stylised avatars have them (painted
brow strips, eye lines), for testing decoders on parts not connected to the landmarks.

Each strip copies the faces of the skin along a landmark polyline (the brows 17–21 and 22–26,
the upper lids 36–39 and 42–45) into new vertices, pushed a little along the skin's normals,
so it floats just in front of the skin and shares no vertex or edge with it. Its morph deltas
are the copied skin vertices' deltas: the strip moves exactly with the surface it sits on,
which is the ground truth a decoder should reproduce (and never exceed).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# strip name → (ibug landmarks of its polyline, half-width and offset in eye widths)
STRIPS: dict[str, tuple[tuple[int, ...], float, float]] = {
    "brow_right": ((17, 18, 19, 20, 21), 0.16, 0.05),
    "brow_left": ((22, 23, 24, 25, 26), 0.16, 0.05),
    "lid_right": ((36, 37, 38, 39), 0.07, 0.03),
    "lid_left": ((42, 43, 44, 45), 0.07, 0.03),
}


def vertex_normals(positions: NDArray[np.floating], triangles: NDArray[np.integer]) -> NDArray:
    """Area-weighted unit vertex normals."""
    p = np.asarray(positions, np.float64)
    t = np.asarray(triangles, np.int64)
    face = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])
    n = np.zeros_like(p)
    for k in range(3):
        np.add.at(n, t[:, k], face)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def _distance_to_polyline(points: NDArray[np.float64], line: NDArray[np.float64]) -> NDArray:
    best = np.full(points.shape[0], np.inf)
    for a, b in zip(line[:-1], line[1:], strict=True):
        ab = b - a
        t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-30), 0.0, 1.0)
        d = np.linalg.norm(points - (a + t[:, None] * ab), axis=1)
        best = np.minimum(best, d)
    return best


def add_floating_pieces(
    positions: NDArray[np.floating],
    triangles: NDArray[np.integer],
    deltas: NDArray[np.floating],
    landmarks68: NDArray[np.integer],
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    """(positions, triangles, deltas, attached) with the strips appended after the skin's
    vertices; `attached[i]` is the skin vertex strip vertex V + i copies."""
    p = np.asarray(positions, np.float64)
    t = np.asarray(triangles, np.int64)
    d = np.asarray(deltas, np.float64)
    lm = p[np.asarray(landmarks68, np.int64)]
    eye_width = 0.5 * (np.linalg.norm(lm[39] - lm[36]) + np.linalg.norm(lm[45] - lm[42]))
    normals = vertex_normals(p, t)
    centroids = p[t].mean(axis=1)
    new_p, new_t, attached = [p], [t], []
    count = p.shape[0]
    for polyline, half_width, offset in STRIPS.values():
        near = _distance_to_polyline(centroids, lm[list(polyline)]) < half_width * eye_width
        faces = t[near]
        if faces.size == 0:
            continue
        used = np.unique(faces)
        remap = np.full(p.shape[0], -1, np.int64)
        remap[used] = count + np.arange(used.size)
        new_p.append(p[used] + offset * eye_width * normals[used])
        new_t.append(remap[faces])
        attached.append(used)
        count += used.size
    copies = np.concatenate(attached) if attached else np.zeros(0, np.int64)
    return (
        np.concatenate(new_p),
        np.concatenate(new_t),
        np.concatenate([d, d[:, copies]], axis=1),
        copies,
    )


__all__ = ["STRIPS", "add_floating_pieces", "vertex_normals"]
