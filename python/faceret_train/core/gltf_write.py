"""Write a mesh with morph targets and morph-weight animations as a binary glTF 2.0 (.glb).

One scene, one node, one mesh, one triangle primitive: POSITION (with min/max), NORMAL
(area-weighted smooth normals of the rest shape), uint16/uint32 indices, POSITION-delta morph
targets (named in `mesh.extras.targetNames`, default weights 0) and one LINEAR `weights`
channel per animation. The output is deterministic: the same input gives the same bytes.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .atomic import write_bytes_atomic
from .errors import FaceretError
from .mesh import Animation, Mesh
from .names import rig_weights

GLB_MAGIC = 0x46546C67  # "glTF"
GLB_VERSION = 2
CHUNK_JSON = 0x4E4F534A  # "JSON"
CHUNK_BIN = 0x004E4942  # "BIN\0"

FLOAT = 5126
UNSIGNED_SHORT = 5123
UNSIGNED_INT = 5125
ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963
MODE_TRIANGLES = 4


def smooth_normals(
    positions: NDArray[np.floating], triangles: NDArray[np.integer]
) -> NDArray[np.float32]:
    """Unit per-vertex normals: the sum of the (area-weighted) face normals around each vertex.

    A vertex with no area around it gets +Z.
    """
    p = np.asarray(positions, np.float64)
    t = np.asarray(triangles, np.int64)
    face = np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]])  # length = 2 * area
    acc = np.zeros_like(p)
    for k in range(3):
        np.add.at(acc, t[:, k], face)
    length = np.linalg.norm(acc, axis=1)
    ok = length > 1e-12 * max(1.0, float(np.abs(p).max(initial=0.0))) ** 2
    out = np.zeros_like(p)
    out[:, 2] = 1.0
    out[ok] = acc[ok] / length[ok, None]
    return out.astype(np.float32)


class _Builder:
    """Collects bufferViews and accessors over one little-endian binary buffer."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def view(self, data: bytes, target: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        entry: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if target is not None:
            entry["target"] = target
        self.blob.extend(data)
        self.views.append(entry)
        return len(self.views) - 1

    def accessor(self, entry: dict[str, Any]) -> int:
        self.accessors.append(entry)
        return len(self.accessors) - 1

    def floats(
        self, values: NDArray[np.floating], kind: str, target: int | None, with_bounds: bool
    ) -> int:
        """A float accessor of `kind` ("SCALAR"/"VEC3") over a new bufferView."""
        a = np.ascontiguousarray(values, dtype="<f4")
        rows = a.reshape(a.shape[0], -1)
        entry: dict[str, Any] = {
            "bufferView": self.view(a.tobytes(), target),
            "componentType": FLOAT,
            "count": int(rows.shape[0]),
            "type": kind,
        }
        if with_bounds:
            entry["min"] = [float(x) for x in rows.min(axis=0)]
            entry["max"] = [float(x) for x in rows.max(axis=0)]
        return self.accessor(entry)

    def sparse_vec3(self, values: NDArray[np.float32], index_type: int) -> int:
        """A VEC3 float accessor with no bufferView: zeros plus the non-zero rows, sparse."""
        a = np.ascontiguousarray(values, dtype="<f4")
        nonzero = np.flatnonzero(np.any(a != 0, axis=1))
        idx_dtype = "<u2" if index_type == UNSIGNED_SHORT else "<u4"
        entry: dict[str, Any] = {
            "componentType": FLOAT,
            "count": int(a.shape[0]),
            "type": "VEC3",
            "min": [float(x) for x in a.min(axis=0)],
            "max": [float(x) for x in a.max(axis=0)],
        }
        if nonzero.size:
            entry["sparse"] = {
                "count": int(nonzero.size),
                "indices": {
                    "bufferView": self.view(nonzero.astype(idx_dtype).tobytes()),
                    "componentType": index_type,
                },
                "values": {"bufferView": self.view(a[nonzero].tobytes())},
            }
        else:  # an all-zero target: a plain zero-filled view (sparse.count must be >= 1)
            entry["bufferView"] = self.view(a.tobytes(), ARRAY_BUFFER)
        return self.accessor(entry)


def _animation_weights(anim: Animation, mesh: Mesh) -> NDArray[np.float32]:
    if anim.weights is None or anim.curve_names is None:
        raise FaceretError(
            f"animation '{anim.name}': only morph-weight animations can be written to glTF"
        )
    w = np.asarray(anim.weights, np.float32)
    if w.ndim != 2 or w.shape[1] != len(anim.curve_names):
        raise FaceretError(
            f"animation '{anim.name}': weights {w.shape} do not match "
            f"{len(anim.curve_names)} curve names"
        )
    if w.shape[0] == 0:
        raise FaceretError(f"animation '{anim.name}': no frames")
    if not (anim.fps > 0 and np.isfinite(anim.fps)):
        raise FaceretError(f"animation '{anim.name}': the frame rate must be positive")
    if not np.isfinite(w).all():
        raise FaceretError(f"animation '{anim.name}': non-finite weights")
    if list(anim.curve_names) == list(mesh.morph_names):
        return w
    return rig_weights(list(anim.curve_names), w, list(mesh.morph_names))


def glb_bytes(
    mesh: Mesh,
    animations: list[Animation] | None = None,
    *,
    name: str = "face",
    sparse_targets: bool = False,
) -> bytes:
    """The .glb file `write_glb` writes, as bytes."""
    animations = list(animations or [])
    mesh.validate(f"glTF export '{name}'")
    pos = np.asarray(mesh.positions, np.float32)
    tris = np.asarray(mesh.triangles, np.int64)
    m_count = len(mesh.morph_names)
    if animations and m_count == 0:
        raise FaceretError(f"glTF export '{name}': animations need a mesh with morph targets")
    deltas = np.asarray(mesh.morph_deltas, np.float32)
    if m_count and not np.isfinite(deltas).all():
        raise FaceretError(f"glTF export '{name}': a morph target has a non-finite offset")

    b = _Builder()
    attributes = {
        "POSITION": b.floats(pos, "VEC3", ARRAY_BUFFER, True),
        "NORMAL": b.floats(smooth_normals(pos, tris), "VEC3", ARRAY_BUFFER, False),
    }
    small = mesh.vertex_count <= 0xFFFF  # the largest value of the type is reserved
    index_type = UNSIGNED_SHORT if small else UNSIGNED_INT
    flat = tris.reshape(-1).astype("<u2" if small else "<u4")
    indices = b.accessor(
        {
            "bufferView": b.view(flat.tobytes(), ELEMENT_ARRAY_BUFFER),
            "componentType": index_type,
            "count": int(flat.size),
            "type": "SCALAR",
        }
    )
    targets: list[dict[str, int]] = []
    for m in range(m_count):
        if sparse_targets:
            targets.append({"POSITION": b.sparse_vec3(deltas[m], index_type)})
        else:
            targets.append({"POSITION": b.floats(deltas[m], "VEC3", ARRAY_BUFFER, True)})

    primitive: dict[str, Any] = {
        "attributes": attributes,
        "indices": indices,
        "mode": MODE_TRIANGLES,
    }
    gmesh: dict[str, Any] = {"name": name, "primitives": [primitive]}
    if m_count:
        primitive["targets"] = targets
        gmesh["weights"] = [0.0] * m_count
        gmesh["extras"] = {"targetNames": list(mesh.morph_names)}

    ganims: list[dict[str, Any]] = []
    for anim in animations:
        w = _animation_weights(anim, mesh)
        frames = w.shape[0]
        times = (np.arange(frames, dtype=np.float64) / float(anim.fps)).astype(np.float32)
        t_acc = b.floats(times, "SCALAR", None, True)
        w_acc = b.floats(w.reshape(-1), "SCALAR", None, False)
        ganims.append(
            {
                "name": anim.name,
                "samplers": [{"input": t_acc, "output": w_acc, "interpolation": "LINEAR"}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}],
            }
        )

    while len(b.blob) % 4:
        b.blob.append(0)
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "faceret"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": name, "mesh": 0}],
        "meshes": [gmesh],
        "buffers": [{"byteLength": len(b.blob)}],
        "bufferViews": b.views,
        "accessors": b.accessors,
    }
    if ganims:
        doc["animations"] = ganims

    text = json.dumps(doc, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    js = bytearray(text.encode("utf-8"))
    while len(js) % 4:
        js.extend(b" ")
    total = 12 + 8 + len(js) + 8 + len(b.blob)
    out = bytearray(struct.pack("<III", GLB_MAGIC, GLB_VERSION, total))
    out += struct.pack("<II", len(js), CHUNK_JSON) + js
    out += struct.pack("<II", len(b.blob), CHUNK_BIN) + b.blob
    return bytes(out)


def write_glb(
    path: str | Path,
    mesh: Mesh,
    animations: list[Animation] | None = None,
    *,
    name: str = "face",
    sparse_targets: bool = False,
) -> None:
    """Write `mesh` (and morph-weight `animations` on its node) as a .glb, atomically.

    Animation curves are bound to the mesh's morph targets by name (`names.rig_weights`);
    key times are frame / fps. `sparse_targets` stores each morph target as a sparse accessor
    (only the moved vertices), which is much smaller for local blendshapes.
    """
    p = Path(path)
    data = glb_bytes(mesh, animations, name=name, sparse_targets=sparse_targets)
    try:
        write_bytes_atomic(p, data)
    except OSError as e:
        raise FaceretError(f"{p}: cannot write the file ({e.strerror or e})") from None


__all__ = ["glb_bytes", "smooth_normals", "write_glb"]
