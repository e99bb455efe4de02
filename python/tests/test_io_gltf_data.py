"""glTF reading, the bytes behind the document (the library's `io::gltf::data`, through
`faceret_py`), on small files built by hand: buffer URIs only inside the glTF's folder and only
regular files, the decoding budget against accessors reused over and over, extensions about
looks never blocking geometry, and EXT_meshopt_compression views decoding to the plain data."""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np
import pytest
from faceret_py import GLTF_BUDGET_FLOOR_VALUES, GLTF_BUDGET_VALUES_PER_BYTE
from test_io_gltf import FLOAT, QUAD_XY, SHORT, TRI, USHORT, Builder, one_triangle

from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf import load_gltf


def _uri_gltf(folder: Path, name: str, uri: str, length: int) -> Path:
    doc = {
        "asset": {"version": "2.0"},
        "buffers": [{"uri": uri, "byteLength": length}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": FLOAT, "count": 3, "type": "VEC3"}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "nodes": [{"mesh": 0}],
        "scenes": [{"nodes": [0]}],
    }
    path = folder / name
    path.write_text(json.dumps(doc))
    return path


def test_buffer_uris_must_name_regular_files_inside_the_folder(tmp_path: Path) -> None:
    folder = tmp_path / "model"
    (folder / "sub").mkdir(parents=True)
    (folder / "tri.bin").write_bytes(np.asarray(TRI, "<f4").tobytes())
    (tmp_path / "secret.bin").write_bytes(b"\7" * 4321)
    for uri in ("tri.bin", "./tri.bin", "sub/../tri.bin", "tri%2Ebin"):
        mesh, _ = load_gltf(_uri_gltf(folder, "ok.gltf", uri, 36))
        np.testing.assert_array_equal(mesh.positions, TRI)
    refused = [
        ("/etc/passwd", "leads outside the glTF's folder"),
        ("/dev/zero", "leads outside the glTF's folder"),
        ("../secret.bin", "leads outside the glTF's folder"),
        ("sub/../../secret.bin", "leads outside the glTF's folder"),
        ("file:///etc/passwd", "only data: URIs and relative paths"),
        ("http://localhost/a.bin", "only data: URIs and relative paths"),
        ("sub", "not a regular file"),
        ("missing.bin", "buffer 0: cannot read 'missing.bin'"),
    ]
    for uri, words in refused:
        with pytest.raises(FaceretError) as err:
            load_gltf(_uri_gltf(folder, "bad.gltf", uri, 36))
        assert "bad.gltf" in str(err.value) and words in str(err.value), (uri, str(err.value))
        assert "4321" not in str(err.value)
    with pytest.raises(FaceretError, match="has 36 bytes, its byteLength says 100"):
        load_gltf(_uri_gltf(folder, "short.gltf", "tri.bin", 100))
    with pytest.raises(FaceretError, match="its byteLength says 1099511627776"):
        load_gltf(_uri_gltf(folder, "huge.gltf", "tri.bin", 1 << 40))
    if hasattr(os, "symlink") and hasattr(os, "mkfifo"):
        os.symlink(tmp_path / "secret.bin", folder / "link.bin")
        with pytest.raises(FaceretError, match="a link that leads outside"):
            load_gltf(_uri_gltf(folder, "link.gltf", "link.bin", 36))
        os.mkfifo(folder / "fifo.bin")
        with pytest.raises(FaceretError, match="'fifo.bin' is not a regular file"):
            load_gltf(_uri_gltf(folder, "fifo.gltf", "fifo.bin", 36))
        with pytest.raises(FaceretError, match="not a regular file"):
            load_gltf(folder / "fifo.bin")


def _reused_accessors(meshes: int) -> Builder:
    """`meshes` meshes reusing one quad and one offset accessor, each naming its target
    differently: the merged mesh would hold meshes² × 12 values (as in the Rust test)."""
    b = Builder()
    quad = b.accessor([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    idx = b.accessor([0, 1, 2, 0, 2, 3], USHORT, "SCALAR")
    offsets = b.accessor([[0, 0, 1]] * 4)
    for m in range(meshes):
        prim = {
            "attributes": {"POSITION": quad},
            "indices": idx,
            "targets": [{"POSITION": offsets}],
        }
        mesh = b.mesh({"extras": {"targetNames": [f"t{m}"]}, "primitives": [prim]})
        b.node({"mesh": mesh})
    return b


def test_accessors_reused_over_and_over_are_refused(tmp_path: Path) -> None:
    mesh, _ = load_gltf(_reused_accessors(100).glb(tmp_path / "fine.glb"))
    assert (mesh.vertex_count, len(mesh.morph_names)) == (400, 100)
    path = _reused_accessors(3000).glb(tmp_path / "amplified.glb")
    size = path.stat().st_size
    with pytest.raises(FaceretError) as err:
        load_gltf(path)
    message = str(err.value)
    assert "amplified.glb" in message and "crafted file" in message
    limit = GLTF_BUDGET_FLOOR_VALUES + GLTF_BUDGET_VALUES_PER_BYTE * size
    assert f"past {limit // 1_000_000} million values" in message
    assert f"a file of {size} bytes" in message


def test_extensions_about_looks_never_block_geometry(tmp_path: Path) -> None:
    b = Builder()
    one_triangle(b)
    plain, _ = load_gltf(b.glb(tmp_path / "plain.glb"))
    image = b.view(b"RIFF\x1a\0\0\0WEBPVP8L")
    required = ["EXT_texture_webp", "KHR_texture_basisu", "VRMC_vrm"]
    b.doc.update(extensionsUsed=required, extensionsRequired=required)
    b.doc["images"] = [{"bufferView": image, "mimeType": "image/webp"}]
    b.doc["textures"] = [{"extensions": {"EXT_texture_webp": {"source": 0}}}]
    b.doc["materials"] = [{"pbrMetallicRoughness": {"baseColorTexture": {"index": 0}}}]
    b.doc["meshes"][0]["primitives"][0]["material"] = 0
    mesh, _ = load_gltf(b.glb(tmp_path / "looks.glb"))
    np.testing.assert_array_equal(mesh.positions, plain.positions)
    for ext, words in (
        ("KHR_draco_mesh_compression", "Draco-compressed geometry is not supported"),
        ("KHR_meshopt_compression", "EXT_meshopt_compression is"),
    ):
        b.doc.update(extensionsUsed=[ext], extensionsRequired=[ext])
        with pytest.raises(FaceretError, match=words):
            load_gltf(b.glb(tmp_path / "geometry.glb"))


def meshopt_builder(corrupt: bool = False, index_count: int = 6) -> tuple[Builder, bytes]:
    """A scaled quad with a jawOpen target and indices, all through EXT_meshopt_compression
    (compressed bytes in the GLB chunk, views on a data-less fallback buffer), plus one
    EXPONENTIAL and one QUATERNION filtered attribute the reader decodes but does not use."""
    meshopt = pytest.importorskip("meshopt")  # a dependency from Python 3.11 on
    quad = np.asarray([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    jaw = np.asarray([[0, -1, 0]] * 4, np.float32)
    indices = np.asarray([0, 1, 2, 0, 2, 3], np.uint32)
    exp = meshopt.encode_filter_exp(np.asarray([[0.5, -2.0, 1e-3]] * 4, np.float32), 15)
    quat = meshopt.encode_filter_quat(np.asarray([[0, 0, 0, 1]] * 4, np.float32), 8, 12)
    streams = [
        (meshopt.encode_gltf_buffer(quad, "ATTRIBUTES"), 12, 4, "ATTRIBUTES", "NONE"),
        (meshopt.encode_gltf_buffer(jaw, "ATTRIBUTES"), 12, 4, "ATTRIBUTES", "NONE"),
        (
            meshopt.encode_gltf_buffer(indices.astype(np.uint16), "TRIANGLES"),
            2,
            index_count,
            "TRIANGLES",
            "NONE",
        ),
        (meshopt.encode_gltf_buffer(exp, "ATTRIBUTES"), 12, 4, "ATTRIBUTES", "EXPONENTIAL"),
        (meshopt.encode_gltf_buffer(quat, "ATTRIBUTES"), 8, 4, "ATTRIBUTES", "QUATERNION"),
    ]
    b = Builder()
    fallback = 0
    for data, stride, count, mode, flt in streams:
        if corrupt and mode == "TRIANGLES":
            data = b"\xff" + data[1:]
        v = b.view(data)
        view = b.doc["bufferViews"][v]
        ext = {
            "buffer": 0,
            "byteOffset": view["byteOffset"],
            "byteLength": len(data),
            "byteStride": stride,
            "count": count,
            "mode": mode,
            "filter": flt,
        }
        b.doc["bufferViews"][v] = {
            "buffer": 1,
            "byteOffset": fallback,
            "byteLength": stride * count,
            "extensions": {"EXT_meshopt_compression": ext},
        }
        if mode == "ATTRIBUTES":  # index views have no byteStride in glTF
            b.doc["bufferViews"][v]["byteStride"] = stride
        fallback += -(-stride * count // 4) * 4
    b.raw_accessor({"bufferView": 0, "componentType": FLOAT, "count": 4, "type": "VEC3"})
    b.raw_accessor({"bufferView": 1, "componentType": FLOAT, "count": 4, "type": "VEC3"})
    b.raw_accessor(
        {"bufferView": 2, "componentType": USHORT, "count": index_count, "type": "SCALAR"}
    )
    b.raw_accessor({"bufferView": 3, "componentType": FLOAT, "count": 4, "type": "VEC3"})
    b.raw_accessor(
        {"bufferView": 4, "componentType": SHORT, "count": 4, "type": "VEC4", "normalized": True}
    )
    attrs = {"POSITION": 0, "_EXP": 3, "_QUAT": 4}
    m = b.mesh(
        {
            "name": "face",
            "extras": {"targetNames": ["jawOpen"]},
            "primitives": [{"attributes": attrs, "indices": 2, "targets": [{"POSITION": 1}]}],
        }
    )
    b.node({"mesh": m, "scale": [2, 2, 2]})
    b.doc["extensionsUsed"] = ["EXT_meshopt_compression"]
    b.doc["extensionsRequired"] = ["EXT_meshopt_compression"]
    fallback_buffer = {
        "byteLength": fallback,
        "extensions": {"EXT_meshopt_compression": {"fallback": True}},
    }
    return b, json.dumps(fallback_buffer).encode()


def _meshopt_glb(b: Builder, fallback: bytes, path: Path) -> Path:
    b.glb(path)  # then put the fallback buffer in: GLB writer knows one buffer only
    data = path.read_bytes()
    (js_len,) = struct.unpack_from("<I", data, 12)
    doc = json.loads(data[20 : 20 + js_len])
    doc["buffers"].append(json.loads(fallback))
    rest = data[20 + js_len :]
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    out = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + len(rest))
    path.write_bytes(out + struct.pack("<II", len(js), 0x4E4F534A) + js + rest)
    return path


def test_meshopt_compressed_views_decode_to_the_plain_data(tmp_path: Path) -> None:
    b, fallback = meshopt_builder()
    mesh, _ = load_gltf(_meshopt_glb(b, fallback, tmp_path / "m.glb"))
    np.testing.assert_array_equal(mesh.positions, 2 * np.asarray(QUAD_XY, np.float32))
    np.testing.assert_array_equal(mesh.triangles, [[0, 1, 2], [0, 2, 3]])
    np.testing.assert_array_equal(mesh.morph_deltas[0], [[0, -2, 0]] * 4)
    b, fallback = meshopt_builder(corrupt=True)
    with pytest.raises(FaceretError, match=r"corrupt\.glb.*malformed"):
        load_gltf(_meshopt_glb(b, fallback, tmp_path / "corrupt.glb"))
    b, fallback = meshopt_builder(index_count=5)
    with pytest.raises(FaceretError, match="not a multiple of 3"):
        load_gltf(_meshopt_glb(b, fallback, tmp_path / "count.glb"))
