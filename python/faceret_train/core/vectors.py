"""Cross-language test vectors for the pooling tables (tests/vectors/).

Python writes them here; the Rust tests (crates/faceret/tests/vectors.rs) recompute the tables
from the same inputs and demand bit-identical results. The JSON layout of `tables` is the one
serde gives `faceret::tables::PoolingTables`.

Regenerate: `python -m faceret_train.vectors --out tests/vectors` (from the repository root).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .atomic import write_text_atomic
from .gltf import load_gltf
from .landmarks import LandmarkFile
from .mesh import Mesh
from .paths import REPO_ROOT, VECTORS_DIR
from .tables import NeighborTable, PoolingTables

FORMAT = "faceret-table-vectors/1"


def tables_to_json(t: PoolingTables) -> dict[str, Any]:
    def neighbors(n: NeighborTable) -> dict[str, Any]:
        return {
            "width": n.width,
            "indices": n.indices.reshape(-1).tolist(),
            "weights": [float(w) for w in n.weights.reshape(-1)],
        }

    return {
        "landmarks": t.landmarks.tolist(),
        "assignment": t.assignment.tolist(),
        "region_sizes": t.region_sizes.tolist(),
        "pool_weights": [float(w) for w in t.pool_weights],
        "pooled_adjacency": t.pooled_adjacency.tolist(),
        "mesh_neighbors": neighbors(t.mesh_neighbors),
        "pooled_neighbors": neighbors(t.pooled_neighbors),
    }


def tables_from_json(d: dict[str, Any]) -> PoolingTables:
    def neighbors(n: dict[str, Any]) -> NeighborTable:
        w = int(n["width"])
        return NeighborTable(
            indices=np.asarray(n["indices"], np.int64).reshape(-1, w),
            weights=np.asarray(n["weights"], np.float32).reshape(-1, w),
        )

    return PoolingTables(
        landmarks=np.asarray(d["landmarks"], np.int64),
        assignment=np.asarray(d["assignment"], np.int64),
        region_sizes=np.asarray(d["region_sizes"], np.int64),
        pool_weights=np.asarray(d["pool_weights"], np.float32),
        pooled_adjacency=np.asarray(d["pooled_adjacency"], np.int64).reshape(-1, 3),
        mesh_neighbors=neighbors(d["mesh_neighbors"]),
        pooled_neighbors=neighbors(d["pooled_neighbors"]),
    )


def table_differences(a: PoolingTables, b: PoolingTables) -> list[str]:
    """Names of the tables that are not bit-identical (empty when all agree)."""
    pairs: dict[str, tuple[NDArray[Any], NDArray[Any]]] = {
        "landmarks": (a.landmarks, b.landmarks),
        "assignment": (a.assignment, b.assignment),
        "region_sizes": (a.region_sizes, b.region_sizes),
        "pool_weights": (a.pool_weights, b.pool_weights),
        "pooled_adjacency": (a.pooled_adjacency, b.pooled_adjacency),
        "mesh_neighbors.indices": (a.mesh_neighbors.indices, b.mesh_neighbors.indices),
        "mesh_neighbors.weights": (a.mesh_neighbors.weights, b.mesh_neighbors.weights),
        "pooled_neighbors.indices": (a.pooled_neighbors.indices, b.pooled_neighbors.indices),
        "pooled_neighbors.weights": (a.pooled_neighbors.weights, b.pooled_neighbors.weights),
    }
    return [
        name
        for name, (x, y) in pairs.items()
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes()
    ]


def tables_for(mesh: Mesh, landmarks: LandmarkFile, context: str) -> PoolingTables:
    lm = landmarks.landmarks88(mesh.positions, context)
    return PoolingTables.compute(mesh.positions, mesh.edges(), lm)


def bumpy_grid(n: int = 24) -> Mesh:
    """A small curved grid with exact distance ties (a regular lattice) to exercise tie-breaks."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x = (j - (n - 1) / 2).astype(np.float32)
    y = (i - (n - 1) / 2).astype(np.float32)
    z = np.where((i + j) % 5 == 0, np.float32(0.0), np.float32(0.25)) - 0.01 * (x * x + y * y)
    positions = np.stack([x, y, z.astype(np.float32)], -1).reshape(-1, 3).astype(np.float32)
    tris = []
    for r in range(n - 1):
        for c in range(n - 1):
            a, b, d, e = r * n + c, r * n + c + 1, (r + 1) * n + c, (r + 1) * n + c + 1
            tris += [[a, b, e], [a, e, d]] if (r + c) % 2 else [[a, b, d], [b, e, d]]
    return Mesh(positions=positions, triangles=np.asarray(tris, np.int64))


def grid_landmarks(mesh: Mesh) -> LandmarkFile:
    rng = np.random.default_rng(7)
    return LandmarkFile(indices=sorted(rng.choice(mesh.vertex_count, 68, replace=False).tolist()))


def grid_vector() -> dict[str, Any]:
    mesh = bumpy_grid()
    lm = grid_landmarks(mesh)
    return {
        "format": FORMAT,
        "about": "bumpy 24x24 lattice (many exact distance ties), 68 random landmarks",
        "mesh": {
            "positions": [[float(c) for c in p] for p in mesh.positions],
            "triangles": mesh.triangles.tolist(),
        },
        "landmarks68": lm.indices,
        "tables": tables_to_json(tables_for(mesh, lm, "grid")),
    }


def file_vector(mesh_file: str, landmark_file: str) -> dict[str, Any]:
    mesh, _ = load_gltf(REPO_ROOT / mesh_file)
    lm = LandmarkFile.load(REPO_ROOT / landmark_file)
    return {
        "format": FORMAT,
        "about": f"the demo rig {mesh_file} with {landmark_file} (extra 20 derived)",
        "mesh": {"file": mesh_file},
        "landmarks_file": landmark_file,
        "tables": tables_to_json(tables_for(mesh, lm, landmark_file)),
    }


VECTORS = {
    "grid_tables.json": grid_vector,
    "demo_source_tables.json": lambda: file_vector(
        "models/demo/source_rig.glb", "models/demo/source_landmarks.json"
    ),
    "demo_target_tables.json": lambda: file_vector(
        "models/demo/target_rig.glb", "models/demo/target_landmarks.json"
    ),
}


def write_vectors(out: Path = VECTORS_DIR) -> list[Path]:
    """Write every vector file into `out`; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, make in VECTORS.items():
        write_text_atomic(out / name, json.dumps(make()) + "\n")
        written.append(out / name)
    return written
