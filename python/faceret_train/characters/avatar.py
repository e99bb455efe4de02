"""A procedural avatar built around a face: what a user's own character looks like to faceret.

`make_avatar` wraps a face mesh with morph targets (by default the demo's target character,
`demo.build_character(TARGET)`, which is the `models/demo` bundle's B) in the structure of a
real game or VR avatar, so that `faceret run --into` and the client tests meet one:

* metres, +Y up, facing +Z; the face scaled from its own units (`face_scale`, 0.01 for the
  demo's centimetres), tilted 8 degrees and placed at head height;
* several meshes: the head (the face, with ARKit-named morph targets: `X_L`/`X_R` become
  `XLeft`/`XRight`, and ARKit's unsided shapes, `cheekPuff` and `browInnerUp`, are the sum of the
  two sides), teeth with `jawOpen`/`jawLeft`/`jawRight`, two eyes with `eyeBlinkLeft` /
  `eyeBlinkRight` (and an `eyeLookUp*` target the face does not have), and a body without
  targets;
* a skin: the head and body are skinned to a Hips - Spine - Neck - Head chain (inverse bind
  matrices of the rest pose, so the bind pose is the mesh as stored); the teeth and eyes hang
  under the Head joint with their own node transforms (not skinned);
* a material with a PNG texture (UVs on the head), materials for teeth and eyes (one with the
  `KHR_materials_emissive_strength` extension, to check that extensions survive), normals on
  every mesh, and an `Idle` animation that nods the head joint.

Everything is deterministic: the same face gives the same bytes. It writes `avatar.glb` and the
same avatar as `avatar.gltf` with an external `avatar.bin` and `avatar_skin.png` (a file layout
whose buffers and images `--into` must embed). CLI: `faceret-train make-avatar --out DIR [--face
FACE.glb] [--face-scale S]`.
"""

from __future__ import annotations

import io
import json
import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.atomic import write_bytes_atomic
from ..core.errors import FaceretError
from ..core.gltf_write import ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER, _Builder, smooth_normals
from ..core.mesh import Mesh
from .demo import TARGET, build_character

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]

UNSIGNED_BYTE = 5121
UNSIGNED_SHORT = 5123
UNSIGNED_INT = 5125
FLOAT = 5126

#: ARKit's unsided shapes: a face with both sides gets their sum under this name.
ARKIT_UNSIDED = ("cheekPuff", "browInnerUp", "jawForward", "mouthClose", "mouthFunnel")
#: Where the head sits: the face's centre in the avatar's metres.
HEAD_CENTRE = (0.0, 1.62, 0.02)
HEAD_TILT_DEG = 8.0
#: The joint chain: name, parent index, translation from the parent (metres).
JOINTS: list[tuple[str, int, tuple[float, float, float]]] = [
    ("Hips", -1, (0.0, 1.0, 0.0)),
    ("Spine", 0, (0.0, 0.3, 0.0)),
    ("Neck", 1, (0.0, 0.18, 0.0)),
    ("Head", 2, (0.0, 0.1, 0.0)),
]


def arkit_target_names(names: list[str]) -> list[str]:
    """`eyeBlink_L` → `eyeBlinkLeft` (the camel-case ARKit names avatars use)."""
    out = []
    for n in names:
        if len(n) > 2 and n[-2] in "_.-" and n[-1] in "LR":
            n = n[:-2] + ("Left" if n[-1] == "L" else "Right")
        out.append(n)
    return out


def arkit_face_targets(names: list[str], deltas: F32) -> tuple[list[str], F32]:
    """The face's targets under ARKit names; a pair `XLeft`/`XRight` of an unsided ARKit shape
    `X` becomes one target `X`, their sum."""
    renamed = arkit_target_names(names)
    out_names: list[str] = []
    out: list[F32] = []
    used: set[int] = set()
    for i, n in enumerate(renamed):
        if i in used:
            continue
        base = n[:-4] if n.endswith("Left") else None
        if base in ARKIT_UNSIDED and base + "Right" in renamed:
            j = renamed.index(base + "Right")
            used.update({i, j})
            out_names.append(base)
            out.append(deltas[i] + deltas[j])
        elif n.endswith("Right") and n[:-5] in ARKIT_UNSIDED and n[:-5] + "Left" in renamed:
            continue  # taken with its left side
        else:
            used.add(i)
            out_names.append(n)
            out.append(deltas[i])
    return out_names, np.asarray(out, np.float32).reshape(len(out), -1, 3)


@dataclass
class _Part:
    """One mesh of the avatar, in its own (node-local) space."""

    name: str
    positions: F32
    triangles: NDArray[np.int64]
    target_names: list[str]
    deltas: F32  # (M, V, 3)
    material: int
    uv: F32 | None = None
    joints: NDArray[np.uint8] | None = None
    weights: F32 | None = None


def _rotation_x(deg: float) -> F64:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], np.float64)


def face_to_avatar(face_positions: F32, face_scale: float) -> tuple[float, F64, F64]:
    """The similarity (scale, rotation, translation) that puts the face at head height."""
    p = np.asarray(face_positions, np.float64)
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    rot = _rotation_x(-HEAD_TILT_DEG)
    t = np.asarray(HEAD_CENTRE) - face_scale * rot @ centre
    return face_scale, rot, t


def _head(face: Mesh, face_scale: float) -> _Part:
    s, rot, t = face_to_avatar(face.positions, face_scale)
    p = (s * (np.asarray(face.positions, np.float64) @ rot.T) + t).astype(np.float32)
    names, deltas = arkit_face_targets(list(face.morph_names), np.asarray(face.morph_deltas))
    deltas = (s * (deltas.astype(np.float64) @ rot.T)).astype(np.float32)
    lo, hi = p.min(axis=0), p.max(axis=0)
    uv = ((p[:, :2] - lo[:2]) / np.maximum(hi[:2] - lo[:2], 1e-9)).astype(np.float32)
    uv[:, 1] = 1.0 - uv[:, 1]
    # Skinned to Neck (joint 2) below the chin line, Head (joint 3) above, blended between.
    y = p[:, 1]
    head_w = np.clip((y - (lo[1] + 0.1 * (hi[1] - lo[1]))) / (0.3 * (hi[1] - lo[1])), 0.0, 1.0)
    joints, weights = _two_joints(3, 2, head_w)
    return _Part(
        "Head", p, np.asarray(face.triangles, np.int64), names, deltas, 0, uv, joints, weights
    )


def _two_joints(a: int, b: int, wa: F64) -> tuple[NDArray[np.uint8], F32]:
    """JOINTS_0/WEIGHTS_0 blending joint `a` (weight `wa`) with `b`; a slot with zero weight
    holds joint 0, as the validator wants."""
    n = len(wa)
    joints = np.zeros((n, 4), np.uint8)
    weights = np.zeros((n, 4), np.float32)
    joints[:, 0] = np.where(wa > 0, a, b)
    weights[:, 0] = np.where(wa > 0, wa, 1.0)
    both = (wa > 0) & (wa < 1)
    joints[both, 1] = b
    weights[both, 1] = 1.0 - wa[both]
    return joints, weights


def _box(
    centre: tuple[float, float, float], size: tuple[float, float, float]
) -> tuple[F32, NDArray[np.int64]]:
    c = np.asarray(centre)
    h = 0.5 * np.asarray(size)
    corners = np.array([[x, y, z] for z in (-1, 1) for y in (-1, 1) for x in (-1, 1)], np.float64)
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = [t for a, b, c2, d in quads for t in ((a, b, c2), (a, c2, d))]
    return (c + corners * h).astype(np.float32), np.asarray(tris, np.int64)


def _teeth() -> _Part:
    """Two arcs of small boxes (upper and lower teeth) around the node's origin."""
    pos: list[F32] = []
    tri: list[NDArray[np.int64]] = []
    lower: list[bool] = []
    for row, y in (("upper", 0.006), ("lower", -0.006)):
        for k in range(8):
            a = math.radians(-70 + 20 * k)
            centre = (0.022 * math.sin(a), y, 0.022 * math.cos(a) - 0.022)
            p, t = _box(centre, (0.006, 0.009, 0.004))
            tri.append(t + sum(len(x) for x in pos))
            pos.append(p)
            lower.extend([row == "lower"] * len(p))
    p = np.concatenate(pos)
    low = np.asarray(lower)
    jaw_open = np.zeros_like(p)
    jaw_open[low] = (0.0, -0.012, -0.004)
    jaw_left = np.zeros_like(p)
    jaw_left[low] = (0.006, 0.0, 0.0)
    jaw_right = -jaw_left
    return _Part(
        "Teeth",
        p,
        np.concatenate(tri),
        ["jawOpen", "jawLeft", "jawRight"],
        np.stack([jaw_open, jaw_left, jaw_right]).astype(np.float32),
        1,
    )


def _sphere(radius: float, rings: int = 10, segments: int = 16) -> tuple[F32, NDArray[np.int64]]:
    pts = [(0.0, radius, 0.0)]
    for i in range(1, rings):
        th = math.pi * i / rings
        for j in range(segments):
            ph = 2 * math.pi * j / segments
            pts.append(
                (
                    radius * math.sin(th) * math.cos(ph),
                    radius * math.cos(th),
                    radius * math.sin(th) * math.sin(ph),
                )
            )
    pts.append((0.0, -radius, 0.0))
    tris: list[tuple[int, int, int]] = []
    ring = lambda i, j: 1 + (i - 1) * segments + j % segments  # noqa: E731
    for j in range(segments):
        tris.append((0, ring(1, j + 1), ring(1, j)))
        tris.append((len(pts) - 1, ring(rings - 1, j), ring(rings - 1, j + 1)))
    for i in range(1, rings - 1):
        for j in range(segments):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j + 1), ring(i + 1, j)
            tris += [(a, b, c), (a, c, d)]
    return np.asarray(pts, np.float32), np.asarray(tris, np.int64)


def _eye(side: str) -> _Part:
    p, t = _sphere(0.012)
    blink = np.zeros_like(p)
    blink[:, 1] = -0.6 * p[:, 1]  # a lid closing over the front: squash to 40 %
    look_up = np.zeros_like(p)
    look_up[:, 1] = 0.3 * p[:, 2]
    return _Part(
        f"Eye{side}",
        p,
        t,
        [f"eyeBlink{side}", f"eyeLookUp{side}"],
        np.stack([blink, look_up]).astype(np.float32),
        3,
    )


def _body() -> _Part:
    """A torso cylinder from the hips to the neck, skinned to Hips and Spine."""
    segments, rings = 16, 6
    pts = []
    for i in range(rings + 1):
        y = 1.0 + 0.45 * i / rings
        for j in range(segments):
            a = 2 * math.pi * j / segments
            pts.append((0.15 * math.cos(a), y, 0.1 * math.sin(a)))
    joints, weights = _two_joints(1, 0, np.repeat(np.arange(rings + 1) / rings, segments))
    tris = []
    for i in range(rings):
        for j in range(segments):
            a, b = i * segments + j, i * segments + (j + 1) % segments
            c, d = a + segments, b + segments
            tris += [(a, c, b), (b, c, d)]
    return _Part(
        "Body",
        np.asarray(pts, np.float32),
        np.asarray(tris, np.int64),
        [],
        np.zeros((0, len(pts), 3), np.float32),
        2,
        joints=joints,
        weights=weights,
    )


def _texture_png() -> bytes:
    """A 32×32 skin-coloured checker, as PNG (deterministic bytes)."""
    from PIL import Image

    img = np.zeros((32, 32, 3), np.uint8)
    yy, xx = np.mgrid[0:32, 0:32]
    check = ((yy // 4 + xx // 4) % 2).astype(bool)
    img[:] = (236, 188, 160)
    img[check] = (222, 170, 142)
    buf = io.BytesIO()
    Image.fromarray(img, "RGB").save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def _joint_world() -> list[F64]:
    world: list[F64] = []
    for _, parent, t in JOINTS:
        m = np.eye(4)
        m[:3, 3] = t
        world.append(m if parent < 0 else world[parent] @ m)
    return world


class _AvatarBuilder:
    def __init__(self) -> None:
        self.b = _Builder()

    def ints(self, values: NDArray[Any], kind: str, component: int, target: int | None) -> int:
        dtype = {UNSIGNED_BYTE: "<u1", UNSIGNED_SHORT: "<u2", UNSIGNED_INT: "<u4"}[component]
        a = np.ascontiguousarray(values, dtype=dtype)
        rows = a.reshape(a.shape[0], -1) if a.ndim > 1 else a.reshape(-1, 1)
        return self.b.accessor(
            {
                "bufferView": self.b.view(a.tobytes(), target),
                "componentType": component,
                "count": int(rows.shape[0]) if kind != "SCALAR" else int(a.size),
                "type": kind,
            }
        )

    def primitive(self, part: _Part) -> dict[str, Any]:
        b = self.b
        attrs = {
            "POSITION": b.floats(part.positions, "VEC3", ARRAY_BUFFER, True),
            "NORMAL": b.floats(
                smooth_normals(part.positions, part.triangles), "VEC3", ARRAY_BUFFER, False
            ),
        }
        if part.uv is not None:
            attrs["TEXCOORD_0"] = b.floats(part.uv, "VEC2", ARRAY_BUFFER, False)
        if part.joints is not None and part.weights is not None:
            attrs["JOINTS_0"] = self.ints(part.joints, "VEC4", UNSIGNED_BYTE, ARRAY_BUFFER)
            attrs["WEIGHTS_0"] = b.floats(part.weights, "VEC4", ARRAY_BUFFER, False)
        small = len(part.positions) <= 0xFFFF
        prim: dict[str, Any] = {
            "attributes": attrs,
            "indices": self.ints(
                part.triangles.reshape(-1),
                "SCALAR",
                UNSIGNED_SHORT if small else UNSIGNED_INT,
                ELEMENT_ARRAY_BUFFER,
            ),
            "material": part.material,
            "mode": 4,
        }
        if part.target_names:
            targets = []
            for d in part.deltas:
                moved = smooth_normals(part.positions + d, part.triangles)
                rest = smooth_normals(part.positions, part.triangles)
                targets.append(
                    {
                        "POSITION": b.floats(d, "VEC3", ARRAY_BUFFER, True),
                        "NORMAL": b.floats(moved - rest, "VEC3", ARRAY_BUFFER, False),
                    }
                )
            prim["targets"] = targets
        return prim


def avatar_document(face: Mesh, face_scale: float) -> tuple[dict[str, Any], bytes, bytes]:
    """The avatar's glTF JSON, its binary buffer and its PNG texture (the image by buffer view
    index `images[0]` is filled in by the writers)."""
    if not len(face.morph_names):
        raise FaceretError("make-avatar: the face needs morph targets")
    face.validate("make-avatar face")
    ab = _AvatarBuilder()
    parts = [_head(face, face_scale), _teeth(), _eye("Left"), _eye("Right"), _body()]
    meshes = []
    for part in parts:
        m: dict[str, Any] = {"name": part.name, "primitives": [ab.primitive(part)]}
        if part.target_names:
            m["weights"] = [0.0] * len(part.target_names)
            m["extras"] = {"targetNames": part.target_names}
        meshes.append(m)
    world = _joint_world()
    ibm = np.stack([np.linalg.inv(w).T for w in world]).astype(np.float32)  # column-major
    ibm_accessor = ab.b.accessor(
        {
            "bufferView": ab.b.view(np.ascontiguousarray(ibm, "<f4").tobytes()),
            "componentType": FLOAT,
            "count": len(JOINTS),
            "type": "MAT4",
        }
    )
    # Nodes: 0 Armature, 1.. joints, then the mesh nodes.
    nodes: list[dict[str, Any]] = [{"name": "Armature", "children": [1]}]
    for k, (name, parent, t) in enumerate(JOINTS):
        nodes.append({"name": name, "translation": list(t)})
        if parent >= 0:
            nodes[1 + parent].setdefault("children", []).append(1 + k)
    head_joint = 1 + [j[0] for j in JOINTS].index("Head")
    mesh_nodes = {
        "Head": {"name": "HeadMesh", "mesh": 0, "skin": 0},
        "Teeth": {
            "name": "TeethMesh",
            "mesh": 1,
            "translation": [0.0, -0.02, 0.05],
            "rotation": [math.sin(math.radians(-4)), 0.0, 0.0, math.cos(math.radians(-4))],
        },
        "EyeLeft": {"name": "EyeLeftMesh", "mesh": 2, "translation": [0.032, 0.07, 0.03]},
        "EyeRight": {"name": "EyeRightMesh", "mesh": 3, "translation": [-0.032, 0.07, 0.03]},
        "Body": {"name": "BodyMesh", "mesh": 4, "skin": 0},
    }
    index = {}
    for key, node in mesh_nodes.items():
        index[key] = len(nodes)
        nodes.append(node)
    for key in ("Teeth", "EyeLeft", "EyeRight"):
        nodes[head_joint].setdefault("children", []).append(index[key])
    # Idle: the head nods by 5 degrees and back over 2 s.
    times = np.array([0.0, 1.0, 2.0], np.float32)
    nod = [
        [0, 0, 0, 1],
        [math.sin(math.radians(2.5)), 0, 0, math.cos(math.radians(2.5))],
        [0, 0, 0, 1],
    ]
    t_acc = ab.b.floats(times, "SCALAR", None, True)
    r_acc = ab.b.floats(np.asarray(nod, np.float32), "VEC4", None, False)
    png = _texture_png()
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "faceret make-avatar"},
        "extensionsUsed": ["KHR_materials_emissive_strength"],
        "scene": 0,
        "scenes": [{"name": "Avatar", "nodes": [0, index["Head"], index["Body"]]}],
        "nodes": nodes,
        "meshes": meshes,
        "skins": [
            {
                "name": "Skeleton",
                "joints": list(range(1, 1 + len(JOINTS))),
                "inverseBindMatrices": ibm_accessor,
                "skeleton": 1,
            }
        ],
        "materials": [
            {
                "name": "Skin",
                "pbrMetallicRoughness": {
                    "baseColorTexture": {"index": 0},
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.7,
                },
            },
            {
                "name": "Teeth",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.95, 0.93, 0.88, 1.0],
                    "metallicFactor": 0.0,
                },
            },
            {"name": "Cloth", "pbrMetallicRoughness": {"baseColorFactor": [0.2, 0.3, 0.5, 1.0]}},
            {
                "name": "Eye",
                "pbrMetallicRoughness": {
                    "baseColorFactor": [0.9, 0.9, 0.92, 1.0],
                    "metallicFactor": 0.0,
                },
                "emissiveFactor": [0.05, 0.05, 0.05],
                "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 1.5}},
            },
        ],
        "textures": [{"sampler": 0, "source": 0}],
        "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}],
        "images": [{"name": "skin"}],
        "animations": [
            {
                "name": "Idle",
                "samplers": [{"input": t_acc, "output": r_acc, "interpolation": "LINEAR"}],
                "channels": [{"sampler": 0, "target": {"node": head_joint, "path": "rotation"}}],
            }
        ],
        "bufferViews": ab.b.views,
        "accessors": ab.b.accessors,
    }
    blob = bytes(ab.b.blob)
    return doc, blob, png


def _json_bytes(doc: dict[str, Any]) -> bytes:
    return json.dumps(doc, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode()


def glb_of(doc: dict[str, Any], blob: bytes, png: bytes) -> bytes:
    """The avatar as one .glb: the texture as a buffer view of the binary chunk."""
    d = json.loads(json.dumps(doc))
    data = bytearray(blob)
    while len(data) % 4:
        data.append(0)
    d["bufferViews"].append({"buffer": 0, "byteOffset": len(data), "byteLength": len(png)})
    data.extend(png)
    while len(data) % 4:
        data.append(0)
    d["images"][0].update({"bufferView": len(d["bufferViews"]) - 1, "mimeType": "image/png"})
    d["buffers"] = [{"byteLength": len(data)}]
    js = bytearray(_json_bytes(d))
    while len(js) % 4:
        js.extend(b" ")
    total = 12 + 8 + len(js) + 8 + len(data)
    out = bytearray(struct.pack("<III", 0x46546C67, 2, total))
    out += struct.pack("<II", len(js), 0x4E4F534A) + js
    out += struct.pack("<II", len(data), 0x004E4942) + data
    return bytes(out)


AVATAR_FILES = ("avatar.glb", "avatar.gltf", "avatar.bin", "avatar_skin.png")


def make_avatar(
    out_dir: Path, face: Mesh | None = None, face_scale: float = 0.01
) -> dict[str, Any]:
    """Writes `avatar.glb` and `avatar.gltf` (+ `avatar.bin`, `avatar_skin.png`) into
    `out_dir`; returns a summary (files, meshes, the face's placement)."""
    if face is None:
        face = build_character(TARGET).mesh
    if not (math.isfinite(face_scale) and face_scale > 0):
        raise FaceretError(f"make-avatar: the face scale must be positive, not {face_scale}")
    out_dir = Path(out_dir)
    doc, blob, png = avatar_document(face, face_scale)
    files = {"avatar.glb": glb_of(doc, blob, png)}
    sep = json.loads(json.dumps(doc))
    sep["buffers"] = [{"uri": "avatar.bin", "byteLength": len(blob)}]
    sep["images"][0]["uri"] = "avatar_skin.png"
    files["avatar.gltf"] = json.dumps(sep, indent=1).encode() + b"\n"
    files["avatar.bin"] = blob
    files["avatar_skin.png"] = png
    for name, data in files.items():
        write_bytes_atomic(out_dir / name, data)
    s, rot, t = face_to_avatar(face.positions, face_scale)
    return {
        "files": {k: len(v) for k, v in files.items()},
        "meshes": [m["name"] for m in doc["meshes"]],
        "face_vertices": face.vertex_count,
        "face_targets": doc["meshes"][0]["extras"]["targetNames"],
        "face_scale": s,
        "face_rotation": rot.tolist(),
        "face_translation": t.tolist(),
    }


__all__ = [
    "AVATAR_FILES",
    "arkit_face_targets",
    "arkit_target_names",
    "face_to_avatar",
    "make_avatar",
]
