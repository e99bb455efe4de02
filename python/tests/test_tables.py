"""Landmarks and pooling tables: definitions, error cases, and agreement with the committed
cross-language vectors (which the Rust tests check too)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from faceret_train.core.errors import FaceretError
from faceret_train.core.landmarks import EXTRA_COUNT, LandmarkFile, derive_extra
from faceret_train.core.mesh import Mesh
from faceret_train.core.paths import VECTORS_DIR
from faceret_train.core.tables import PoolingTables
from faceret_train.core.vectors import (
    VECTORS,
    bumpy_grid,
    table_differences,
    tables_from_json,
)

VECTOR_DIR = VECTORS_DIR


def grid3() -> Mesh:
    pos = np.array([[i % 3, i // 3, 0] for i in range(9)], np.float32)
    tris = [[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [3, 4, 7], [3, 7, 6], [4, 5, 8], [4, 8, 7]]
    return Mesh(positions=pos, triangles=np.array(tris, np.int64))


def test_ties_go_to_the_lower_landmark() -> None:
    m = grid3()
    t = PoolingTables.compute(m.positions, m.edges(), np.array([0, 2, 8]))
    assert t.assignment[1] == 0  # equidistant from vertices 0 and 2
    assert t.region_sizes.sum() == 9
    assert t.pool_weights[0] == np.float32(1.0 / t.region_sizes[0])


def test_pooled_adjacency_is_p_a_pt() -> None:
    m = grid3()
    t = PoolingTables.compute(m.positions, m.edges(), np.array([0, 8]))
    v, k = m.vertex_count, 2
    a = np.zeros((v, v), np.int64)
    e = m.edges()
    a[e[:, 0], e[:, 1]] = a[e[:, 1], e[:, 0]] = 1
    p = np.zeros((k, v), np.int64)
    p[t.assignment, np.arange(v)] = 1
    dense = p @ a @ p.T
    rows, cols = np.nonzero(dense)
    expected = np.stack([rows, cols, dense[rows, cols]], 1)
    assert np.array_equal(t.pooled_adjacency, expected)


def test_neighbor_rows_are_kipf_normalised() -> None:
    m = grid3()
    n = PoolingTables.compute(m.positions, m.edges(), np.array([0, 8])).mesh_neighbors
    assert n.indices[4, 0] == 4
    assert n.weights[4, 0] == pytest.approx(1 / 7)
    # Dense Â = D^-1/2 (A+I) D^-1/2 rebuilt from the padded rows equals the definition.
    v = m.vertex_count
    dense = np.zeros((v, v))
    np.add.at(
        dense, (np.repeat(np.arange(v), n.width), n.indices.reshape(-1)), n.weights.reshape(-1)
    )
    a = np.eye(v)
    e = m.edges()
    a[e[:, 0], e[:, 1]] = a[e[:, 1], e[:, 0]] = 1
    d = a.sum(1)
    assert np.allclose(dense, a / np.sqrt(np.outer(d, d)), atol=1e-7)


def test_coincident_landmarks_split_by_hops() -> None:
    # Two strips touching along a seam (closed lips): same spots, no edge between them.
    pos = np.array([[i % 3, 0, 0] for i in range(6)], np.float32)
    edges = np.array([[0, 1], [1, 2], [3, 4], [4, 5]])
    t = PoolingTables.compute(pos, edges, np.array([1, 4]))
    assert t.assignment.tolist() == [0, 0, 0, 1, 1, 1]


def test_repeated_landmark_vertices_are_an_error() -> None:
    m = grid3()
    with pytest.raises(FaceretError, match="landmark 1"):
        PoolingTables.compute(m.positions, m.edges(), np.array([0, 0]))


def test_landmark_file_errors_name_the_file(tmp_path: Path) -> None:
    pos = bumpy_grid(20).positions
    f = tmp_path / "lm.json"
    f.write_text(json.dumps({"scheme": "ibug68", "indices": list(range(67))}))
    with pytest.raises(FaceretError, match="67 landmarks"):
        LandmarkFile.load(f).landmarks88(pos, str(f))
    f.write_text(json.dumps({"scheme": "ibug68", "indices": list(range(67)) + [400]}))
    with pytest.raises(FaceretError, match=r"400 is not a vertex .*400 vertices"):
        LandmarkFile.load(f).landmarks88(pos, str(f))
    f.write_text("{not json")
    with pytest.raises(FaceretError, match="lm.json"):
        LandmarkFile.load(f)


def test_derived_landmarks_are_distinct_and_free() -> None:
    pos = bumpy_grid(30).positions
    base = np.arange(68) * 13
    extra = derive_extra(pos, base)
    assert extra.shape == (EXTRA_COUNT,)
    assert len(set(base.tolist()) | set(extra.tolist())) == 88


@pytest.mark.parametrize("name", sorted(VECTORS))
def test_committed_vectors_are_current(name: str) -> None:
    path = VECTOR_DIR / name
    if not path.exists():
        pytest.fail(f"{path} is missing: run python -m faceret_train.vectors")
    committed = json.loads(path.read_text())
    fresh = VECTORS[name]()
    assert (
        table_differences(tables_from_json(committed["tables"]), tables_from_json(fresh["tables"]))
        == []
    )
