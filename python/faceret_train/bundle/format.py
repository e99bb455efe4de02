"""The bundle's format (docs/bundle.md), defined once for the trainer, its tests and the
benchmarks: the manifest's format and version, the file names, and the graph's interface —
its input names (both characters' vertices, then each one's six pooling-table tensors, as
`table_inputs` makes them from `PoolingTables`) and its two outputs (`graph.BundleGraph` is
the PyTorch module with exactly these inputs and outputs)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.tables import PoolingTables

BUNDLE_FORMAT = "faceret-bundle"
BUNDLE_VERSION = 1
MANIFEST = "faceret.json"
MODEL = "model.onnx"
FILES = {
    "a": {"rest": "a_rest.glb", "landmarks": "a_landmarks.json"},
    "b": {"rest": "b_rest.glb", "landmarks": "b_landmarks.json"},
}


def bundle_file_names() -> list[str]:
    """Every file an export writes into a bundle folder."""
    return [MANIFEST, MODEL, *(name for f in FILES.values() for name in f.values())]


TABLE_INPUTS = [
    "mesh_nbr_idx",
    "mesh_nbr_w",
    "assign",
    "pool_w",
    "pooled_nbr_idx",
    "pooled_nbr_w",
]
# the table inputs whose width (axis 1) varies between meshes, and the name of that width
TABLE_WIDTHS = {
    "mesh_nbr_idx": "mesh_width",
    "mesh_nbr_w": "mesh_width",
    "pooled_nbr_idx": "pooled_width",
    "pooled_nbr_w": "pooled_width",
}
INPUT_NAMES = ["a_vertices", "b_vertices"] + [f"{c}_{t}" for c in ("a", "b") for t in TABLE_INPUTS]
OUTPUT_NAMES = ["b_from_a", "a_from_b"]


def table_inputs(key: str, tables: PoolingTables) -> dict[str, NDArray[Any]]:
    """Character `key`'s ("a" or "b") six table inputs, named and typed as the graph takes
    them (indices int64, weights float32)."""
    return {
        f"{key}_mesh_nbr_idx": tables.mesh_neighbors.indices.astype(np.int64),
        f"{key}_mesh_nbr_w": tables.mesh_neighbors.weights.astype(np.float32),
        f"{key}_assign": tables.assignment.astype(np.int64),
        f"{key}_pool_w": tables.pool_weights.astype(np.float32),
        f"{key}_pooled_nbr_idx": tables.pooled_neighbors.indices.astype(np.int64),
        f"{key}_pooled_nbr_w": tables.pooled_neighbors.weights.astype(np.float32),
    }
