"""glTF/GLB reading on small files built by hand (json + struct): containers, node transforms,
primitives, accessors, morph targets, animations, malformed files, skins. The bytes behind the
document (buffer URIs, the budget, meshopt): test_io_gltf_data.py."""

from __future__ import annotations

import base64
import json
import math
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf import load_gltf

FLOAT = 5126
UBYTE = 5121
USHORT = 5123
UINT = 5125
SHORT = 5122
ARRAY_BUFFER = 34962


class Builder:
    """Accumulates one binary buffer plus the JSON that describes it."""

    def __init__(self) -> None:
        self.bin = bytearray()
        self.doc: dict[str, Any] = {
            "asset": {"version": "2.0"},
            "buffers": [],
            "bufferViews": [],
            "accessors": [],
            "meshes": [],
            "nodes": [],
            "scenes": [{"nodes": []}],
            "scene": 0,
        }

    def view(self, data: bytes, stride: int | None = None) -> int:
        while len(self.bin) % 4:
            self.bin.append(0)
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if stride is not None:
            view["byteStride"] = stride
        self.bin += data
        self.doc["bufferViews"].append(view)
        return len(self.doc["bufferViews"]) - 1

    def accessor(
        self,
        values: Any,
        ctype: int = FLOAT,
        atype: str = "VEC3",
        normalized: bool = False,
        **extra: Any,
    ) -> int:
        arr = np.asarray(values)
        fmt = {FLOAT: "<f4", UBYTE: "<u1", USHORT: "<u2", UINT: "<u4", SHORT: "<i2"}[ctype]
        ncomp = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[atype]
        arr = arr.astype(fmt).reshape(-1, ncomp)
        acc: dict[str, Any] = {
            "bufferView": self.view(arr.tobytes()),
            "componentType": ctype,
            "count": int(arr.shape[0]),
            "type": atype,
        }
        if normalized:
            acc["normalized"] = True
        acc.update(extra)
        return self.raw_accessor(acc)

    def raw_accessor(self, acc: dict[str, Any]) -> int:
        self.doc["accessors"].append(acc)
        return len(self.doc["accessors"]) - 1

    def mesh(self, mesh: dict[str, Any]) -> int:
        self.doc["meshes"].append(mesh)
        return len(self.doc["meshes"]) - 1

    def node(self, node: dict[str, Any], root: bool = True) -> int:
        self.doc["nodes"].append(node)
        index = len(self.doc["nodes"]) - 1
        if root:
            self.doc["scenes"][0]["nodes"].append(index)
        return index

    def animation(self, anim: dict[str, Any]) -> None:
        self.doc.setdefault("animations", []).append(anim)

    def glb(self, path: Path) -> Path:
        doc = json.loads(json.dumps(self.doc))
        doc["buffers"] = [{"byteLength": len(self.bin)}]
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        binary = bytes(self.bin) + b"\0" * (-len(self.bin) % 4)
        total = 12 + 8 + len(js) + 8 + len(binary)
        out = struct.pack("<III", 0x46546C67, 2, total)
        out += struct.pack("<II", len(js), 0x4E4F534A) + js
        out += struct.pack("<II", len(binary), 0x004E4942) + binary
        path.write_bytes(out)
        return path

    def gltf(self, path: Path, embed: bool = False) -> Path:
        doc = json.loads(json.dumps(self.doc))
        if embed:
            uri = "data:application/octet-stream;base64," + base64.b64encode(self.bin).decode()
        else:
            uri = path.stem + " data.bin"
            (path.parent / uri).write_bytes(bytes(self.bin))
            uri = uri.replace(" ", "%20")
        doc["buffers"] = [{"uri": uri, "byteLength": len(self.bin)}]
        path.write_text(json.dumps(doc))
        return path


TRI = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]


def one_triangle(b: Builder, node: dict[str, Any] | None = None, **mesh: Any) -> int:
    pos = b.accessor(TRI)
    m = b.mesh({"name": "tri", "primitives": [{"attributes": {"POSITION": pos}}], **mesh})
    return b.node({"mesh": m, **(node or {})})


def test_minimal_glb_and_gltf_forms(tmp_path: Path) -> None:
    b = Builder()
    one_triangle(b)
    for path in (
        b.glb(tmp_path / "a.glb"),
        b.gltf(tmp_path / "b.gltf"),
        b.gltf(tmp_path / "c.gltf", embed=True),
    ):
        mesh, anims = load_gltf(path)
        np.testing.assert_array_equal(mesh.positions, TRI)
        np.testing.assert_array_equal(mesh.triangles, [[0, 1, 2]])
        assert mesh.parts[0].name == "tri#0"
        assert mesh.parts[0].material is None
        assert mesh.morph_names == []
        assert anims == []


def test_node_transforms_strips_fans_and_parts(tmp_path: Path) -> None:
    b = Builder()
    b.doc["materials"] = [{"name": "Skin"}, {}]
    pos = b.accessor(TRI)
    quad = b.accessor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    idx = b.accessor([0, 1, 2], USHORT, "SCALAR")
    m0 = b.mesh(
        {
            "name": "m0",
            "primitives": [
                {"attributes": {"POSITION": pos}, "indices": idx, "material": 0},
                {"attributes": {"POSITION": pos}, "mode": 1},  # lines: skipped
                {"attributes": {"POSITION": quad}, "mode": 5, "material": 1},  # strip
                {"attributes": {"POSITION": quad}, "mode": 6},  # fan
            ],
        }
    )
    # TRS: scale 2, rotate 90° about +Z, then translate (1, 0, 0)
    h = math.sqrt(0.5)
    b.node({"mesh": m0, "translation": [1, 0, 0], "rotation": [0, 0, h, h], "scale": [2, 2, 2]})
    # a child under a matrix parent (translate z + 5), column-major
    child = b.node({"mesh": m0}, root=False)
    matrix = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 5, 1]
    b.node({"matrix": matrix, "children": [child]})
    mesh, _ = load_gltf(b.glb(tmp_path / "t.glb"))
    assert mesh.vertex_count == 2 * (3 + 4 + 4)
    # first node: (x, y) → rotated (-y, x) · 2 + (1, 0)
    np.testing.assert_allclose(mesh.positions[:3], [[1, 0, 0], [1, 2, 0], [-1, 0, 0]], atol=1e-6)
    np.testing.assert_allclose(mesh.positions[11:14], [[0, 0, 5], [1, 0, 5], [0, 1, 5]])
    tris = mesh.triangles
    np.testing.assert_array_equal(tris[0], [0, 1, 2])
    np.testing.assert_array_equal(tris[1:3], [[3, 4, 5], [4, 6, 5]])  # strip, glTF order
    np.testing.assert_array_equal(tris[3:5], [[8, 9, 7], [9, 10, 7]])  # fan, glTF order
    assert [(p.name, p.material, p.first_triangle, p.triangle_count) for p in mesh.parts] == [
        ("m0#0", "Skin", 0, 1),
        ("m0#2", None, 1, 2),  # a material without a name: None
        ("m0#3", None, 3, 2),
        ("m0#0", "Skin", 5, 1),
        ("m0#2", None, 6, 2),
        ("m0#3", None, 8, 2),
    ]


def test_mirroring_transform_keeps_index_order(tmp_path: Path) -> None:
    b = Builder()
    one_triangle(b, {"scale": [-1, 1, 1]})
    mesh, _ = load_gltf(b.glb(tmp_path / "m.glb"))
    np.testing.assert_array_equal(mesh.triangles, [[0, 1, 2]])  # as the Rust reader
    np.testing.assert_allclose(mesh.positions, [[0, 0, 0], [-1, 0, 0], [0, 1, 0]])


def test_accessor_forms_stride_normalized_sparse(tmp_path: Path) -> None:
    b = Builder()
    # interleaved POSITION (float VEC3) + 4 bytes of padding, byteStride 16
    inter = b"".join(struct.pack("<3f4x", *p) for p in TRI)
    v = b.view(inter, stride=16)
    pos = b.raw_accessor({"bufferView": v, "componentType": FLOAT, "count": 3, "type": "VEC3"})
    # normalized unsigned short COLOR-like attribute ignored; normalized short morph target
    d_short = b.accessor([[32767, 0, 0], [0, -32768, 0], [0, 0, 16384]], SHORT, normalized=True)
    # sparse target without bufferView: zeros with vertex 2 set to (0, 0, 3)
    sp_idx = b.view(struct.pack("<I", 2))
    sp_val = b.view(struct.pack("<3f", 0, 0, 3))
    sparse = b.raw_accessor(
        {
            "componentType": FLOAT,
            "count": 3,
            "type": "VEC3",
            "sparse": {
                "count": 1,
                "indices": {"bufferView": sp_idx, "componentType": UINT},
                "values": {"bufferView": sp_val},
            },
        }
    )
    # sparse on top of a dense target: vertex 0 replaced
    dense = b.accessor([[1, 1, 1], [1, 1, 1], [1, 1, 1]])
    sp2_idx = b.view(struct.pack("<B", 0))
    sp2_val = b.view(struct.pack("<3f", 9, 9, 9))
    b.doc["accessors"][dense]["sparse"] = {
        "count": 1,
        "indices": {"bufferView": sp2_idx, "componentType": UBYTE},
        "values": {"bufferView": sp2_val},
    }
    idx = b.accessor([0, 1, 2], UBYTE, "SCALAR")
    m = b.mesh(
        {
            "name": "acc",
            "extras": {"targetNames": ["n", "s"]},
            "primitives": [
                {
                    "attributes": {"POSITION": pos},
                    "indices": idx,
                    "targets": [{"POSITION": d_short}, {"POSITION": sparse}, {"POSITION": dense}],
                }
            ],
        }
    )
    b.node({"mesh": m, "scale": [1, 1, 2]})
    mesh, _ = load_gltf(b.glb(tmp_path / "acc.glb"))
    np.testing.assert_array_equal(mesh.positions, TRI)
    assert mesh.morph_names == ["n", "s", "target2"]
    # the node's linear part (z scaled by 2) applies to the deltas
    np.testing.assert_allclose(
        mesh.morph_deltas[0],
        np.array([[1, 0, 0], [0, -1, 0], [0, 0, 2 * 16384 / 32767]]),
        rtol=1e-6,
    )
    np.testing.assert_allclose(mesh.morph_deltas[1], [[0, 0, 0], [0, 0, 0], [0, 0, 6]])
    np.testing.assert_allclose(mesh.morph_deltas[2], [[9, 9, 18], [1, 1, 2], [1, 1, 2]])


def test_normalized_quantized_positions(tmp_path: Path) -> None:
    b = Builder()
    pos = b.accessor([[0, 0, 0], [255, 0, 0], [0, 255, 0]], UBYTE, normalized=True)
    m = b.mesh({"primitives": [{"attributes": {"POSITION": pos}}]})
    b.node({"mesh": m})
    mesh, _ = load_gltf(b.glb(tmp_path / "q.glb"))
    np.testing.assert_allclose(mesh.positions, TRI)
    assert mesh.parts[0].name == "mesh0#0"


def animated(tmp_path: Path) -> Path:
    """Two meshes whose targets merge by name; STEP, LINEAR and CUBICSPLINE weight channels."""
    b = Builder()
    pos = b.accessor(TRI)
    d1 = b.accessor([[0, 0, 1]] * 3)
    d2 = b.accessor([[0, 1, 0]] * 3)
    m0 = b.mesh(
        {
            "name": "face",
            "extras": {"targetNames": ["jawOpen", "blink"]},
            "primitives": [
                {"attributes": {"POSITION": pos}, "targets": [{"POSITION": d1}, {"POSITION": d2}]}
            ],
        }
    )
    m1 = b.mesh(
        {
            "name": "teeth",
            "extras": {"targetNames": ["smile", "jawOpen"]},
            "primitives": [
                {"attributes": {"POSITION": pos}, "targets": [{"POSITION": d2}, {"POSITION": d1}]}
            ],
        }
    )
    n0 = b.node({"mesh": m0})
    n1 = b.node({"mesh": m1, "translation": [0, 0, 10]})
    step_t = b.accessor([0.0, 0.5, 1.0], atype="SCALAR")
    step_v = b.accessor([0, 1, 1, 0, 0.25, 0.5], atype="SCALAR")  # (jawOpen, blink) per key
    lin_t = b.accessor([0.0, 1.0], atype="SCALAR")
    lin_v = b.accessor([0, 0, 1, 0.5], atype="SCALAR")  # (smile, jawOpen)
    cub_t = b.accessor([0.0, 2.0], atype="SCALAR")
    # per key: in-tangents (2), values (2), out-tangents (2) for (jawOpen, blink)
    cub_v = b.accessor([0, 0, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0], atype="SCALAR")
    b.animation(
        {
            "name": "steps",
            "samplers": [
                {"input": step_t, "output": step_v, "interpolation": "STEP"},
                {"input": lin_t, "output": lin_v},
            ],
            "channels": [
                {"sampler": 0, "target": {"node": n0, "path": "weights"}},
                {"sampler": 1, "target": {"node": n1, "path": "weights"}},
                {"sampler": 1, "target": {"node": n1, "path": "translation"}},  # ignored
            ],
        }
    )
    b.animation(
        {
            "samplers": [{"input": cub_t, "output": cub_v, "interpolation": "CUBICSPLINE"}],
            "channels": [{"sampler": 0, "target": {"node": n0, "path": "weights"}}],
        }
    )
    b.animation(  # no weights channel: not an animation of ours
        {
            "samplers": [{"input": lin_t, "output": b.accessor([[0, 0, 0], [1, 1, 1]])}],
            "channels": [{"sampler": 0, "target": {"node": n0, "path": "translation"}}],
        }
    )
    return b.glb(tmp_path / "anim.glb")


def test_morph_targets_merge_by_name(tmp_path: Path) -> None:
    mesh, _ = load_gltf(animated(tmp_path))
    assert mesh.morph_names == ["jawOpen", "blink", "smile"]
    assert mesh.morph_deltas.shape == (3, 6, 3)
    np.testing.assert_array_equal(mesh.morph_deltas[0], [[0, 0, 1]] * 6)
    np.testing.assert_array_equal(mesh.morph_deltas[1], [[0, 1, 0]] * 3 + [[0, 0, 0]] * 3)
    np.testing.assert_array_equal(mesh.morph_deltas[2], [[0, 0, 0]] * 3 + [[0, 1, 0]] * 3)
    np.testing.assert_allclose(mesh.blend(np.array([1, 0, 0]))[3], [0, 0, 11])


def test_step_linear_cubic_sampling(tmp_path: Path) -> None:
    _, anims = load_gltf(animated(tmp_path), fps=4.0)
    assert [a.name for a in anims] == ["steps", "animation1"]
    steps, cubic = anims
    assert steps.fps == 4.0
    assert steps.curve_names == ["jawOpen", "blink", "smile"]
    assert steps.weights is not None and cubic.weights is not None
    # F = floor(1.0 * 4 + 1e-4) + 1 = 5 frames at t = 0, .25, .5, .75, 1
    # jawOpen and smile come from the LINEAR channel of node 1 (it follows node 0's STEP channel);
    # blink from node 0's STEP channel.
    np.testing.assert_allclose(
        steps.weights,
        [
            [0.0, 1.0, 0.0],
            [0.125, 1.0, 0.25],
            [0.25, 0.0, 0.5],
            [0.375, 0.0, 0.75],
            [0.5, 0.5, 1.0],
        ],
        atol=1e-6,
    )
    # CUBICSPLINE over [0, 2]: jawOpen 0 → 1 with out-tangent 2 at key 0 (times dt = 2)
    # p(s) = (-2s³ + 3s²) + (s³ - 2s² + s)·4; blink stays 0
    assert cubic.frame_count == 9
    s = np.arange(9) / 8.0
    expect = (-2 * s**3 + 3 * s**2) + (s**3 - 2 * s**2 + s) * 4
    np.testing.assert_allclose(cubic.weights[:, 0], expect, atol=1e-6)
    np.testing.assert_allclose(cubic.weights[:, 1:], 0, atol=1e-7)
    np.testing.assert_allclose(cubic.weights[4, 0], 1.0, atol=1e-6)  # t = 1: 0.5 + 0.125·4


def test_step_only_channel(tmp_path: Path) -> None:
    b = Builder()
    pos = b.accessor(TRI)
    d = b.accessor([[0, 0, 1]] * 3)
    m = b.mesh({"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": d}]}]})
    n = b.node({"mesh": m})
    t = b.accessor([0.1, 0.5, 1.0], atype="SCALAR")
    v = b.accessor([0.2, 1.0, 0.25], atype="SCALAR")
    b.animation(
        {
            "name": "s",
            "samplers": [{"input": t, "output": v, "interpolation": "STEP"}],
            "channels": [{"sampler": 0, "target": {"node": n, "path": "weights"}}],
        }
    )
    _, (anim,) = load_gltf(b.gltf(tmp_path / "s.gltf"), fps=4.0)
    assert anim.curve_names == ["target0"]
    assert anim.weights is not None
    # before the first key: the first value; at a key: that key's value
    np.testing.assert_allclose(anim.weights[:, 0], [0.2, 0.2, 1.0, 1.0, 0.25])


def test_frame_count_rounding(tmp_path: Path) -> None:
    b = Builder()
    pos = b.accessor(TRI)
    d = b.accessor([[0, 0, 1]] * 3)
    m = b.mesh({"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": d}]}]})
    n = b.node({"mesh": m})
    t = b.accessor([0.0, 0.7], atype="SCALAR")  # float32(0.7) · 30 = 20.9999996
    v = b.accessor([0.0, 1.0], atype="SCALAR")
    b.animation(
        {
            "samplers": [{"input": t, "output": v}],
            "channels": [{"sampler": 0, "target": {"node": n, "path": "weights"}}],
        }
    )
    _, (anim,) = load_gltf(b.glb(tmp_path / "r.glb"), fps=30.0)
    assert anim.frame_count == 22  # floor(d · fps + 1e-4) + 1


def test_no_triangle_primitive(tmp_path: Path) -> None:
    b = Builder()
    pos = b.accessor(TRI)
    m = b.mesh(
        {
            "primitives": [
                {"attributes": {"POSITION": pos}, "mode": 0},
                {"attributes": {"POSITION": pos}, "mode": 1},
            ]
        }
    )
    b.node({"mesh": m})
    with pytest.raises(FaceretError, match=r"p\.glb: no triangle mesh primitive with POSITION"):
        load_gltf(b.glb(tmp_path / "p.glb"))


def test_nodes_outside_the_scene_are_ignored(tmp_path: Path) -> None:
    b = Builder()
    one_triangle(b)
    pos = b.accessor([[5, 5, 5], [6, 5, 5], [5, 6, 5]])
    m = b.mesh({"primitives": [{"attributes": {"POSITION": pos}}]})
    b.node({"mesh": m}, root=False)  # not in the scene, no parent
    mesh, _ = load_gltf(b.glb(tmp_path / "s.glb"))
    assert mesh.vertex_count == 3
    del b.doc["scenes"], b.doc["scene"]  # no scenes: every root node
    mesh, _ = load_gltf(b.glb(tmp_path / "n.glb"))
    assert mesh.vertex_count == 6


def _glb_bytes(tmp_path: Path) -> bytes:
    b = Builder()
    one_triangle(b)
    return b.glb(tmp_path / "good.glb").read_bytes()


def test_malformed_files_raise_faceret_error(tmp_path: Path) -> None:
    good = _glb_bytes(tmp_path)
    cases: dict[str, bytes] = {
        "truncated.glb": good[: len(good) - 20],
        "header.glb": good[:10],
        "notjson.gltf": b"{not json",
        "list.gltf": b"[1, 2]",
        "empty.gltf": b"",
        "bytes.glb": bytes(range(256)),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(FaceretError, match=name.replace(".", r"\.")):
            load_gltf(tmp_path / name)
    with pytest.raises(FaceretError, match="missing.glb"):
        load_gltf(tmp_path / "missing.glb")


def mutate(tmp_path: Path, name: str, change: Any) -> Path:
    b = Builder()
    one_triangle(b)
    b.accessor([0, 1, 2], USHORT, "SCALAR")
    b.doc["meshes"][0]["primitives"][0]["indices"] = 1
    change(b.doc)
    return b.glb(tmp_path / name)


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda d: d["accessors"][0].update(count=100), "overrun buffer view"),
        (lambda d: d["accessors"][0].update(componentType=1234), "componentType"),
        (lambda d: d["accessors"][0].update(type="VEC7"), "type"),
        (lambda d: d["accessors"][0].update(bufferView=42), "accessors[0].bufferView"),
        (lambda d: d["accessors"][0].pop("count"), "count"),
        (lambda d: d["bufferViews"][0].update(byteLength=10**6), "outside its buffer"),
        (lambda d: d["bufferViews"][1].update(byteStride=1), "byteStride"),
        (lambda d: d["nodes"][0].update(mesh=7), "nodes[0].mesh"),
        (lambda d: d["nodes"][0].update(matrix=[1, 2]), "expected an array of length 16"),
        (lambda d: d.update(scene=3), "scene: Index out of bounds"),
        (lambda d: d.update(nodes=5), "malformed"),
        (lambda d: d["meshes"][0].update(primitives=None), "malformed"),
        (lambda d: d["meshes"][0]["primitives"][0].update(indices=0), "unsigned integer"),
        (lambda d: d["accessors"][1].update(type="VEC3", count=1), "unsigned integer"),
        (lambda d: d["accessors"][0].update(type="VEC4", count=2), "expected Vec3"),
        (lambda d: d["accessors"][0].update(count=0), "no elements"),
        (lambda d: d["accessors"][0].update(count="3"), "expected u64"),
        (lambda d: d["meshes"][0]["primitives"][0].update(material=3), "primitives[0].material"),
        (lambda d: d["meshes"][0]["primitives"][0].pop("attributes"), "attributes"),
        (lambda d: d.update(extensionsRequired=["KHR_draco_mesh_compression"]), "draco"),
    ],
)
def test_malformed_structure(tmp_path: Path, change: Any, words: str) -> None:
    path = mutate(tmp_path, "bad.glb", change)
    with pytest.raises(FaceretError) as err:
        load_gltf(path)
    assert str(err.value).startswith(str(path))
    assert words in str(err.value)


def test_index_out_of_range_and_missing_buffer(tmp_path: Path) -> None:
    b = Builder()
    one_triangle(b)
    idx = b.accessor([0, 1, 3], USHORT, "SCALAR")
    b.doc["meshes"][0]["primitives"][0]["indices"] = idx
    with pytest.raises(FaceretError, match="index 3 ≥ vertex count 3"):
        load_gltf(b.glb(tmp_path / "i.glb"))
    path = b.gltf(tmp_path / "x.gltf")
    (tmp_path / "x data.bin").unlink()
    with pytest.raises(FaceretError, match=r"x\.gltf: buffer 0: cannot read 'x%20data\.bin'"):
        load_gltf(path)


def test_bad_animation_data(tmp_path: Path) -> None:
    b = Builder()
    pos = b.accessor(TRI)
    d = b.accessor([[0, 0, 1]] * 3)
    m = b.mesh({"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": d}]}]})
    n = b.node({"mesh": m})
    t = b.accessor([0.0, 1.0], atype="SCALAR")
    v = b.accessor([0.0, 1.0, 2.0], atype="SCALAR")
    b.animation(
        {
            "samplers": [{"input": t, "output": v}],
            "channels": [{"sampler": 0, "target": {"node": n, "path": "weights"}}],
        }
    )
    with pytest.raises(FaceretError, match="3 outputs for 2 keys of 1 morph targets"):
        load_gltf(b.glb(tmp_path / "a.glb"))
    with pytest.raises(FaceretError, match="positive"):
        load_gltf(b.glb(tmp_path / "a.glb"), fps=0.0)


def test_cyclic_hierarchy_visits_each_node_once(tmp_path: Path) -> None:
    b = Builder()
    n = one_triangle(b)
    b.doc["nodes"][n]["children"] = [n]
    mesh, _ = load_gltf(b.glb(tmp_path / "c.glb"))
    assert mesh.vertex_count == 3


def test_target_names_fallbacks_and_repeats(tmp_path: Path) -> None:
    b = Builder()
    pos = b.accessor(TRI)
    d = [b.accessor([[0, 0, i + 1]] * 3) for i in range(4)]
    normals_only = {"NORMAL": d[0]}
    m = b.mesh(
        {
            "name": "m",
            "extras": {"targetNames": ["a", "", "a", 7]},
            "primitives": [
                {
                    "attributes": {"POSITION": pos},
                    "targets": [normals_only, {"POSITION": d[1]}, {"POSITION": d[2]}],
                },
                {"attributes": {"POSITION": pos}, "targets": [{"POSITION": d[0]}] * 4},
            ],
        }
    )
    b.node({"mesh": m})
    mesh, _ = load_gltf(b.glb(tmp_path / "t.glb"))
    # names: a, target1 (empty), a#2 (repeat), target3 (not a string); all of the mesh's
    # names are registered, in its order, even where a primitive's target has no POSITION
    assert mesh.morph_names == ["a", "target1", "a#2", "target3"]
    assert mesh.parts[0].gltf is not None and mesh.parts[0].gltf.targets == (0, 1, 2, 3)
    np.testing.assert_array_equal(mesh.morph_deltas[1, :3], [[0, 0, 2]] * 3)
    np.testing.assert_array_equal(mesh.morph_deltas[0, :3], 0)  # NORMAL only there
    np.testing.assert_array_equal(mesh.morph_deltas[0, 3:], [[0, 0, 1]] * 3)


def test_animation_curves_are_the_animated_meshes_targets(tmp_path: Path) -> None:
    b = Builder()
    pos = b.accessor(TRI)
    d = b.accessor([[0, 0, 1]] * 3)
    still = b.mesh(
        {
            "extras": {"targetNames": ["still"]},
            "primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": d}]}],
        }
    )
    moving = b.mesh(
        {
            "extras": {"targetNames": ["x", "y"]},
            "primitives": [
                {"attributes": {"POSITION": pos}, "targets": [{"POSITION": d}, {"POSITION": d}]}
            ],
        }
    )
    b.node({"mesh": still})
    hidden = b.node({"mesh": moving}, root=False)  # not in the scene: still animated
    t = b.accessor([0.0, 0.1, 0.2], atype="SCALAR")
    v = b.accessor([0, 0, 1, 1, 2, 2], atype="SCALAR")
    b.animation(
        {
            "samplers": [{"input": t, "output": v, "interpolation": "STEP"}],
            "channels": [{"sampler": 0, "target": {"node": hidden, "path": "weights"}}],
        }
    )
    mesh, (anim,) = load_gltf(b.glb(tmp_path / "h.glb"), fps=30.0)
    assert mesh.morph_names == ["still"]
    assert anim.curve_names == ["x", "y"]
    assert anim.weights is not None
    # frames 3 and 6 land on the keys (float32 0.1 and 0.2): STEP takes the new key there
    np.testing.assert_array_equal(anim.weights[:, 0], [0, 0, 0, 1, 1, 1, 2])


def test_weights_channel_on_a_mesh_without_targets(tmp_path: Path) -> None:
    b = Builder()
    n = one_triangle(b)
    t = b.accessor([0.0, 1.0], atype="SCALAR")
    b.animation(
        {
            "samplers": [{"input": t, "output": t}],
            "channels": [{"sampler": 0, "target": {"node": n, "path": "weights"}}],
        }
    )
    with pytest.raises(FaceretError, match="of 0 morph targets"):
        load_gltf(b.glb(tmp_path / "w.glb"))


QUAD_XY = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]


def skinned_builder() -> Builder:
    """As `skinned_scene` in the Rust tests: the node's +100 x is ignored, the Head joint
    (world +1 y) with inverse bind scale 3 carries 0.75 of every vertex."""
    b = Builder()
    quad = b.accessor(QUAD_XY)
    idx = b.accessor([0, 1, 2, 0, 2, 3], USHORT, "SCALAR")
    joints = b.accessor([[0, 1, 0, 0]] * 4, UBYTE, "VEC4")
    weights = b.accessor([[0.25, 0.75, 0, 0]] * 4, FLOAT, "VEC4")
    mats = np.stack([np.eye(4), np.diag([3.0, 3.0, 3.0, 1.0])]).transpose(0, 2, 1)
    ibm = b.raw_accessor(
        {
            "bufferView": b.view(mats.astype("<f4").tobytes()),
            "componentType": FLOAT,
            "count": 2,
            "type": "MAT4",
        }
    )
    offsets = b.accessor([[0, 0, 1]] * 4)
    root = b.node({"name": "Armature", "translation": [0, 1, 0], "children": [1]})
    b.node({"name": "Root", "children": [2]}, root=False)
    b.node({"name": "Head"}, root=False)
    m = b.mesh(
        {
            "name": "Face",
            "extras": {"targetNames": ["jawOpen"]},
            "primitives": [
                {
                    "attributes": {"POSITION": quad, "JOINTS_0": joints, "WEIGHTS_0": weights},
                    "indices": idx,
                    "targets": [{"POSITION": offsets}],
                }
            ],
        }
    )
    b.node({"name": "FaceNode", "mesh": m, "skin": 0, "translation": [100, 0, 0]})
    b.doc["skins"] = [{"joints": [1, 2], "inverseBindMatrices": ibm}]
    assert root == 0
    return b


def test_skinned_meshes_sit_where_their_bind_pose_puts_them(tmp_path: Path) -> None:
    b = skinned_builder()
    mesh, _ = load_gltf(b.glb(tmp_path / "s.glb"))
    expected = np.asarray(QUAD_XY, np.float64) * 3 + [0, 1, 0]
    np.testing.assert_allclose(mesh.positions, expected)
    np.testing.assert_allclose(mesh.morph_deltas[0], [[0, 0, 3]] * 4)
    src = mesh.parts[0].gltf
    assert src is not None
    assert (src.node, src.node_name, src.mesh, src.skin) == (3, "FaceNode", 0, 0)
    assert (src.first_vertex, src.vertex_count, src.targets) == (0, 4, (0,))
    np.testing.assert_allclose(
        src.matrix(), [[3, 0, 0, 0], [0, 3, 0, 1], [0, 0, 3, 0], [0, 0, 0, 1]]
    )
    del b.doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]
    mesh, _ = load_gltf(b.glb(tmp_path / "unweighted.glb"))
    np.testing.assert_allclose(mesh.positions[1], [101, 0, 0])
    b = skinned_builder()
    b.doc["skins"][0]["joints"] = [1]
    with pytest.raises(FaceretError, match="refers to joint 1 of a skin with 1 joints"):
        load_gltf(b.glb(tmp_path / "short.glb"))
