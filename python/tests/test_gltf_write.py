"""gltf_write: the GLB container, the JSON document and the binary data, parsed here by hand."""

from __future__ import annotations

import importlib.util
import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf_write import glb_bytes, smooth_normals, write_glb
from faceret_train.core.mesh import Animation, Mesh

_DTYPES = {5126: "<f4", 5125: "<u4", 5123: "<u2", 5121: "<u1"}
_SIZES = {"SCALAR": 1, "VEC3": 3}


def parse_glb(data: bytes) -> tuple[dict[str, Any], bytes]:
    magic, version, total = struct.unpack_from("<III", data, 0)
    assert magic == 0x46546C67 and version == 2 and total == len(data)
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A and jlen % 4 == 0
    doc = json.loads(data[20 : 20 + jlen].decode("utf-8"))
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942 and blen % 4 == 0
    assert 28 + jlen + blen == len(data)
    return doc, data[28 + jlen : 28 + jlen + blen]


def read_accessor(doc: dict[str, Any], blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    dt = np.dtype(_DTYPES[acc["componentType"]])
    n, k = acc["count"], _SIZES[acc["type"]]

    def view(i: int, offset: int, count: int, dtype: np.dtype, comps: int) -> np.ndarray:
        bv = doc["bufferViews"][i]
        assert bv["byteOffset"] % 4 == 0
        start = bv["byteOffset"] + offset
        assert start + count * comps * dtype.itemsize <= bv["byteOffset"] + bv["byteLength"]
        return np.frombuffer(blob, dtype, count * comps, start).reshape(count, comps)

    if "bufferView" in acc:
        out = view(acc["bufferView"], acc.get("byteOffset", 0), n, dt, k).copy()
    else:
        out = np.zeros((n, k), dt)
    if "sparse" in acc:
        sp = acc["sparse"]
        idt = np.dtype(_DTYPES[sp["indices"]["componentType"]])
        idx = view(sp["indices"]["bufferView"], 0, sp["count"], idt, 1)[:, 0]
        assert np.all(np.diff(idx.astype(np.int64)) > 0)
        out[idx] = view(sp["values"]["bufferView"], 0, sp["count"], dt, k)
    if "min" in acc:
        assert acc["min"] == [float(x) for x in out.min(axis=0)]
        assert acc["max"] == [float(x) for x in out.max(axis=0)]
    return out


def _mesh() -> Mesh:
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5]], np.float32)
    tri = np.array([[0, 1, 2], [1, 3, 2]], np.int64)
    deltas = np.zeros((3, 4, 3), np.float32)
    deltas[0, 3] = [0, 0, 1]
    deltas[1, 0] = [0.25, -0.5, 0]  # target 2 stays all zero
    return Mesh(pos, tri, morph_names=["up", "side", "none"], morph_deltas=deltas)


@pytest.mark.parametrize("sparse", [False, True])
def test_round_trip(tmp_path: Path, sparse: bool) -> None:
    mesh = _mesh()
    weights = np.array([[0.0, 1.0], [0.5, 0.25], [1.0, 0.0]], np.float32)
    anim = Animation("talk", 24.0, curve_names=["side", "up"], weights=weights)
    path = tmp_path / "m.glb"
    write_glb(path, mesh, [anim], name="face", sparse_targets=sparse)
    doc, blob = parse_glb(path.read_bytes())
    assert doc["asset"] == {"version": "2.0", "generator": "faceret"}
    assert doc["nodes"] == [{"name": "face", "mesh": 0}]
    gmesh = doc["meshes"][0]
    assert gmesh["weights"] == [0.0, 0.0, 0.0]
    assert gmesh["extras"]["targetNames"] == ["up", "side", "none"]
    prim = gmesh["primitives"][0]
    np.testing.assert_array_equal(
        read_accessor(doc, blob, prim["attributes"]["POSITION"]), mesh.positions
    )
    normals = read_accessor(doc, blob, prim["attributes"]["NORMAL"])
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    assert (normals[:, 2] > 0).all()
    idx = read_accessor(doc, blob, prim["indices"])
    assert doc["accessors"][prim["indices"]]["componentType"] == 5123
    np.testing.assert_array_equal(idx.reshape(-1, 3), mesh.triangles)
    for m, target in enumerate(prim["targets"]):
        assert "min" in doc["accessors"][target["POSITION"]]
        np.testing.assert_array_equal(
            read_accessor(doc, blob, target["POSITION"]), mesh.morph_deltas[m]
        )
    (ganim,) = doc["animations"]
    assert ganim["name"] == "talk"
    assert ganim["channels"] == [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]
    sampler = ganim["samplers"][0]
    assert sampler["interpolation"] == "LINEAR"
    times = read_accessor(doc, blob, sampler["input"])[:, 0]
    np.testing.assert_allclose(times, np.arange(3) / 24.0, rtol=1e-6)
    out = read_accessor(doc, blob, sampler["output"]).reshape(3, 3)
    # curves are bound by name to the mesh's target order; "none" has no curve
    np.testing.assert_array_equal(out, np.stack([weights[:, 1], weights[:, 0], np.zeros(3)], 1))


def test_deterministic_and_atomic(tmp_path: Path) -> None:
    mesh = _mesh()
    a = glb_bytes(mesh, name="x")
    assert a == glb_bytes(mesh, name="x")
    path = tmp_path / "out" / "m.glb"
    write_glb(path, mesh, name="x")
    write_glb(path, mesh, name="x")
    assert path.read_bytes() == a
    assert [p.name for p in path.parent.iterdir()] == ["m.glb"]  # no temp file left
    doc, _ = parse_glb(a)
    assert "animations" not in doc


def test_large_mesh_uses_uint32() -> None:
    n = 70000
    pos = np.zeros((n, 3), np.float32)
    pos[:, 0] = np.arange(n)
    pos[:, 1] = np.arange(n) % 2
    tri = np.stack([np.arange(n - 2), np.arange(1, n - 1), np.arange(2, n)], 1)
    doc, blob = parse_glb(glb_bytes(Mesh(pos, tri)))
    prim = doc["meshes"][0]["primitives"][0]
    assert doc["accessors"][prim["indices"]]["componentType"] == 5125
    assert "targets" not in prim and "weights" not in doc["meshes"][0]
    assert read_accessor(doc, blob, prim["indices"]).max() == n - 1


def test_smooth_normals_area_weighted() -> None:
    # a flat strip folded at x = 1: the shared vertices get the area-weighted average
    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 0, 1], [2, 1, 1]], float)
    tri = np.array([[0, 1, 2], [1, 3, 2], [1, 4, 3], [4, 5, 3]])
    n = smooth_normals(pos, tri)
    np.testing.assert_allclose(n[0], [0, 0, 1], atol=1e-6)
    # vertex 3: one flat triangle (area 1/2, normal +Z) and two slanted ones (area sqrt(2)/2
    # each, normal (-1, 0, 1)/sqrt(2)): 0.5·(0, 0, 1) + (-1, 0, 1) ~ (-2, 0, 3)
    expected = np.array([-2.0, 0.0, 3.0])
    np.testing.assert_allclose(n[3], expected / np.linalg.norm(expected), atol=1e-6)


def test_rejects_shape_animations() -> None:
    anim = Animation("v", 30.0, shapes=np.zeros((2, 4, 3), np.float32))
    with pytest.raises(FaceretError, match="morph-weight"):
        glb_bytes(_mesh(), [anim])
    with pytest.raises(FaceretError, match="morph targets"):
        glb_bytes(
            Mesh(_mesh().positions, _mesh().triangles),
            [Animation("w", 30.0, ["a"], np.ones((2, 1), np.float32))],
        )


def test_io_gltf_reads_it_back(tmp_path: Path) -> None:
    if importlib.util.find_spec("faceret_train.core.gltf") is None:
        pytest.skip("the glTF reader is not there")
    from faceret_train.core.gltf import load_gltf

    mesh = _mesh()
    weights = np.array([[0.0, 1.0, 0.0], [0.5, 0.25, 1.0]], np.float32)
    anim = Animation("a", 30.0, curve_names=list(mesh.morph_names), weights=weights)
    for sparse in (False, True):
        path = tmp_path / f"m{sparse}.glb"
        write_glb(path, mesh, [anim], sparse_targets=sparse)
        back, anims = load_gltf(path)
        np.testing.assert_array_equal(back.positions, mesh.positions)
        np.testing.assert_array_equal(back.triangles, mesh.triangles)
        assert back.morph_names == mesh.morph_names
        np.testing.assert_array_equal(back.morph_deltas, mesh.morph_deltas)
        assert anims[0].name == "a"
        np.testing.assert_allclose(anims[0].weights, weights, atol=1e-6)
