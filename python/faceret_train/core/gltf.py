"""glTF 2.0 reader (.gltf with external/data-URI buffers, .glb), numpy + json, with meshopt's
decoders for EXT_meshopt_compression (mirrors crates/faceret/src/io/gltf.rs and gltf_data.rs,
choice for choice).

The default scene's node tree (or the first scene, or every root node when there are no scenes)
is walked depth-first, parents first, each node once. Every node with a mesh contributes its
TRIANGLES primitives that have POSITION (strips and fans converted as the spec defines them,
degenerate triangles kept; points and lines skipped), positions placed by the node's world
transform or, for a skinned mesh, by the bind pose of the joint that carries most of the
primitive's weight (joint world · inverse bind matrix; skinning itself is not evaluated); index
order is kept even under a mirroring transform. Each primitive becomes one `Part` named
`meshName#primitiveIndex` (`mesh{i}` for an unnamed mesh) with its material's name (None when
unnamed) and its `GltfSource`. Morph targets keep position deltas (turned by the same linear
part), are named by `mesh.extras.targetNames` (`target{i}` where missing or empty, `name#i` for
a repeat), merged by name across meshes in order of first use (all of a mesh's names when its
first triangle primitive is read), and zero where a primitive lacks one.

Buffers are read safely: a `data:` URI, or a relative path that stays inside the glTF's folder
and names a regular file at least `byteLength` long (exactly `byteLength` bytes are read).
Every decoded value is charged to a budget of BUDGET_FLOOR_VALUES + BUDGET_VALUES_PER_BYTE per
byte of the file and its buffer files, with the same counts as the Rust reader, so both refuse
the same files. KHR_mesh_quantization is integer accessors (decoded as the spec says);
extensions about looks (EXT_texture_webp, materials, lights, ...) are ignored even where
required; Draco and KHR_meshopt_compression are refused by name.

Each glTF animation with morph `weights` channels becomes one weights `Animation` sampled at
`fps` from t = 0 to its last key; translation, rotation and scale channels are ignored.
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import os
import re
import struct
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import FaceretError, file_error
from .files import is_regular, open_regular, read_regular
from .mesh import Animation, GltfSource, Mesh, Part

GLB_MAGIC = 0x46546C67  # "glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

_COMPONENTS: dict[int, tuple[str, float | None]] = {
    5120: ("<i1", 127.0),
    5121: ("<u1", 255.0),
    5122: ("<i2", 32767.0),
    5123: ("<u2", 65535.0),
    5125: ("<u4", 4294967295.0),
    5126: ("<f4", None),
}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_INDEX_TYPES = (5121, 5123, 5125)
# required extensions that change geometry and that faceret cannot decode, with what to do
_UNSUPPORTED_GEOMETRY = {
    "KHR_draco_mesh_compression": "Draco-compressed geometry is not supported: re-encode the file "
    "with meshopt (`npx @gltf-transform/cli meshopt in.glb out.glb`), which faceret reads",
    "KHR_meshopt_compression": "KHR_meshopt_compression is not supported yet "
    "(EXT_meshopt_compression is)",
}
MESHOPT = "EXT_meshopt_compression"
# largest accessor allocated without a buffer behind it, largest sampled animation (values)
MAX_UNBACKED_ELEMENTS = 1 << 26
MAX_SAMPLED_VALUES = 1 << 28
# decoded values (4-byte scalars) every file may use, and more per byte of it and its buffers
BUDGET_FLOOR_VALUES = 1 << 25
BUDGET_VALUES_PER_BYTE = 16

MODE_TRIANGLES = 4
MODE_TRIANGLE_STRIP = 5
MODE_TRIANGLE_FAN = 6


class _MalformedError(Exception):
    """Internal: a readable but inconsistent file; turned into a FaceretError at the boundary."""


class _Budget:
    """Decoded values charged so far against the limit (as `Budget` in gltf_data.rs)."""

    def __init__(self, real_bytes: int) -> None:
        self.real_bytes = real_bytes
        self.limit = BUDGET_FLOOR_VALUES + BUDGET_VALUES_PER_BYTE * real_bytes
        self.used = 0

    def charge(self, values: int, what: str) -> None:
        if self.used + values > self.limit:
            raise _MalformedError(
                f"{what} would take the decoded data past {self.limit // 1_000_000} million "
                f"values, the limit for a file of {self.real_bytes} bytes "
                f"({BUDGET_FLOOR_VALUES // 1_000_000} million + {BUDGET_VALUES_PER_BYTE} per "
                "byte): accessors reused over and over, or a crafted file"
            )
        self.used += values


@dataclass
class _Doc:
    path: Path
    gltf: dict[str, Any]
    buffers: list[memoryview]
    budget: _Budget = field(default_factory=lambda: _Budget(0))
    decoded_views: dict[int, memoryview] = field(default_factory=dict)

    def get(self, key: str) -> list[Any]:
        value = self.gltf.get(key, [])
        if not isinstance(value, list):
            raise _MalformedError(f"'{key}' is not a list")
        return value

    def item(self, key: str, index: Any) -> dict[str, Any]:
        items = self.get(key)
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(items):
            raise _MalformedError(f"{key}[{index!r}] does not exist ({len(items)} {key})")
        value = items[index]
        if not isinstance(value, dict):
            raise _MalformedError(f"{key}[{index}] is not an object")
        return value


def _parse_container(path: Path, data: bytes) -> tuple[dict[str, Any], bytes | None]:
    """JSON document and GLB binary chunk (None for .gltf)."""
    if len(data) >= 4 and struct.unpack_from("<I", data, 0)[0] == GLB_MAGIC:
        if len(data) < 12:
            raise _MalformedError("truncated GLB header")
        _, version, length = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise _MalformedError(f"GLB version {version} (only 2 is supported)")
        if length > len(data):
            raise _MalformedError(f"GLB header says {length} bytes but the file has {len(data)}")
        pos = 12
        json_chunk: bytes | None = None
        bin_chunk: bytes | None = None
        while pos + 8 <= length:
            chunk_len, chunk_type = struct.unpack_from("<II", data, pos)
            pos += 8
            if pos + chunk_len > length:
                raise _MalformedError("truncated GLB chunk")
            chunk = data[pos : pos + chunk_len]
            pos += chunk_len
            if chunk_type == CHUNK_JSON and json_chunk is None:
                json_chunk = chunk
            elif chunk_type == CHUNK_BIN and bin_chunk is None:
                bin_chunk = chunk
        if json_chunk is None:
            raise _MalformedError("GLB has no JSON chunk")
        text = json_chunk.decode("utf-8")
    else:
        text = data.decode("utf-8-sig")
        bin_chunk = None
    doc = json.loads(text)
    if not isinstance(doc, dict):
        raise _MalformedError("the JSON document is not an object")
    return doc, bin_chunk


def _load_buffers(
    path: Path, gltf: dict[str, Any], glb_bin: bytes | None
) -> tuple[list[memoryview], int]:
    """Every buffer's first `byteLength` bytes (views, so accessors read without copying whole
    buffers), and how many bytes came from files beside the glTF."""
    buffers: list[memoryview] = []
    external = 0
    raw = gltf.get("buffers", [])
    if not isinstance(raw, list):
        raise _MalformedError("'buffers' is not a list")
    blob = glb_bin
    for i, buf in enumerate(raw):
        if not isinstance(buf, dict):
            raise _MalformedError(f"buffers[{i}] is not an object")
        length = buf.get("byteLength")
        if not isinstance(length, int) or isinstance(length, bool) or length < 0:
            raise _MalformedError(f"buffers[{i}]: bad byteLength {length!r}")
        uri = buf.get("uri")
        if uri is None:
            if blob is not None:
                data, blob = blob, None
            elif _is_meshopt_fallback(buf):
                buffers.append(memoryview(b""))  # only decoded views refer to it
                continue
            else:
                raise _MalformedError(
                    f"buffers[{i}]: no uri and no GLB binary chunk to hold its data"
                )
        elif not isinstance(uri, str):
            raise _MalformedError(f"buffers[{i}]: uri is not a string")
        elif uri[:5].lower() == "data:":
            data = _decode_data_uri(uri, i)
        elif _has_scheme(uri):
            raise _MalformedError(
                f"buffers[{i}]: URI '{_shorten(uri)}' is not read: only data: URIs and relative "
                "paths inside the glTF's folder are"
            )
        else:
            data = _read_beside(path, uri, length, i)
            external += len(data)
        if len(data) < length:
            raise _MalformedError(
                f"buffers[{i}] holds {len(data)} bytes, its byteLength says {length}"
            )
        buffers.append(memoryview(data)[:length])
    return buffers, external


def _is_meshopt_fallback(buf: dict[str, Any]) -> bool:
    ext = buf.get("extensions")
    ext = ext.get(MESHOPT) if isinstance(ext, dict) else None
    return isinstance(ext, dict) and ext.get("fallback") is True


def _has_scheme(uri: str) -> bool:
    """`scheme:` before any `/` (RFC 3986), as in `file:`, `http:` or a Windows `C:`."""
    scheme, colon, _ = uri.partition(":")
    return bool(colon) and bool(scheme) and re.fullmatch(r"[A-Za-z0-9+.\-]+", scheme) is not None


def _shorten(uri: str) -> str:
    return uri if len(uri) <= 80 else uri[:80] + "…"


def _decode_data_uri(uri: str, i: int) -> bytes:
    header, comma, payload = uri.partition(",")
    if not comma:
        raise _MalformedError(f"buffers[{i}]: data: URI without a comma before its data")
    if header.lower().endswith(";base64"):
        text = re.sub(r"\s", "", payload)
        text += "=" * (-len(text) % 4)  # padding is optional, as in the Rust reader
        try:
            return base64.b64decode(text, validate=True)
        except (binascii.Error, ValueError) as e:
            raise _MalformedError(f"buffers[{i}]: data: URI is not valid base64 ({e})") from None
    return urllib.parse.unquote_to_bytes(payload)


def _stays_inside(relative: str) -> bool:
    """A relative path whose `..` never climb above its start."""
    if relative.startswith(("/", "\\")):
        return False
    depth = 0
    for part in PurePosixPath(relative.replace("\\", "/")).parts:
        if part == "..":
            if depth == 0:
                return False
            depth -= 1
        elif part != ".":
            depth += 1
    return True


def _read_beside(path: Path, uri: str, length: int, i: int) -> bytes:
    """Exactly `length` bytes of the regular file `uri` (percent-encoded, relative) names in
    the glTF's folder. Nothing outside the folder is looked at, so errors tell nothing of it."""
    shown = _shorten(uri)
    try:
        relative = urllib.parse.unquote(uri, errors="strict")
    except UnicodeDecodeError:
        raise _MalformedError(f"buffers[{i}]: URI '{shown}' is not valid UTF-8") from None
    if not _stays_inside(relative):
        raise _MalformedError(
            f"buffers[{i}]: URI '{shown}' leads outside the glTF's folder: only data: URIs "
            "and relative paths inside it are read"
        )
    folder = path.parent.resolve()
    try:
        resolved = (folder / relative).resolve(strict=True)
    except (OSError, RuntimeError) as e:
        why = e.strerror if isinstance(e, OSError) and e.strerror else type(e).__name__
        raise _MalformedError(f"buffers[{i}]: cannot read buffer '{shown}' ({why})") from None
    if not resolved.is_relative_to(folder):
        raise _MalformedError(
            f"buffers[{i}]: '{shown}' is a link that leads outside the glTF's folder: not read"
        )

    if not is_regular(resolved):  # a FIFO would block, a device never end
        raise _MalformedError(f"buffers[{i}]: '{shown}' is not a regular file: not read")
    try:
        with open_regular(resolved) as f:  # checked again on the handle, opened non-blocking
            size = os.fstat(f.fileno()).st_size
            if size < length:
                raise _MalformedError(
                    f"buffers[{i}]: '{shown}' has {size} bytes, its byteLength says {length}"
                )
            return f.read(length)
    except FaceretError:
        raise _MalformedError(f"buffers[{i}]: '{shown}' is not a regular file: not read") from None
    except OSError as e:
        why = e.strerror or type(e).__name__
        raise _MalformedError(f"buffers[{i}]: cannot read buffer '{shown}' ({why})") from None


def _decode_meshopt_views(doc: _Doc) -> None:
    """Decodes every EXT_meshopt_compression buffer view with meshoptimizer's own decoders (the
    `meshopt` package), checking what the C++ code asserts first; as gltf_data.rs does."""
    for v, view in enumerate(doc.get("bufferViews")):
        ext = view.get("extensions") if isinstance(view, dict) else None
        ext = ext.get(MESHOPT) if isinstance(ext, dict) else None
        if ext is None:
            continue
        where = f"buffer view {v}: {MESHOPT}"
        if not isinstance(ext, dict):
            raise _MalformedError(f"{where} is not an object")
        b, offset = ext.get("buffer"), ext.get("byteOffset", 0)
        blen, stride, count = ext.get("byteLength"), ext.get("byteStride"), ext.get("count")
        mode, flt = ext.get("mode"), ext.get("filter", "NONE")
        ints = (b, offset, blen, stride, count)
        if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in ints):
            raise _MalformedError(f"{where}: buffer, byteOffset, byteLength, byteStride, count")
        if not isinstance(b, int) or not 0 <= b < len(doc.buffers):
            raise _MalformedError(f"{where}: no buffer {b!r}")
        source = doc.buffers[b]
        if offset + blen > len(source):
            raise _MalformedError(f"{where}: its data lies outside its buffer")
        view_length = view.get("byteLength")
        if not isinstance(view_length, int) or count * stride > view_length:
            raise _MalformedError(
                f"{where}: {count} elements of {stride} bytes do not fit the view's "
                f"{view_length} bytes"
            )
        doc.budget.charge(-(-view_length // 4), f"decoding buffer view {v}")
        decoded = _meshopt_decode(
            bytes(source[offset : offset + blen]), count, stride, mode, flt, where
        )
        out = bytearray(view_length)
        out[: len(decoded)] = decoded
        doc.decoded_views[v] = memoryview(bytes(out))


def _meshopt_decode(data: bytes, count: int, stride: int, mode: Any, flt: Any, where: str) -> bytes:
    if mode == "ATTRIBUTES":
        if not (0 < stride <= 256 and stride % 4 == 0):
            raise _MalformedError(
                f"{where}: byteStride {stride} (ATTRIBUTES need 4 to 256, in fours)"
            )
        fits = {
            "NONE": True,
            "OCTAHEDRAL": stride in (4, 8),
            "QUATERNION": stride == 8,
            "EXPONENTIAL": True,
        }
        if not fits.get(flt, False):
            raise _MalformedError(f"{where}: filter '{flt}' with byteStride {stride}")
    elif mode in ("TRIANGLES", "INDICES"):
        if flt != "NONE":
            raise _MalformedError(f"{where}: filter {flt} on indices")
        if mode == "TRIANGLES" and count % 3:
            raise _MalformedError(f"{where}: TRIANGLES of {count} indices (not a multiple of 3)")
        if stride not in (2, 4):
            raise _MalformedError(f"{where}: byteStride {stride} for indices (2 or 4)")
    else:
        raise _MalformedError(f"{where}: unknown mode {mode!r}")
    if count == 0:
        return b""
    try:
        import meshopt
    except ImportError:
        raise _MalformedError(
            f"{where}: decoding it needs the Python package 'meshopt' (Python ≥ 3.11; "
            "pip install meshopt)"
        ) from None
    try:
        rows = meshopt.decode_gltf_buffer(data, count, stride, mode, None if flt == "NONE" else flt)
    except (ValueError, RuntimeError) as e:
        raise _MalformedError(f"{where}: the compressed data is malformed ({e})") from None
    return np.ascontiguousarray(rows).tobytes()


def _view_bytes(doc: _Doc, index: Any) -> tuple[memoryview, int | None]:
    view = doc.item("bufferViews", index)
    stride = view.get("byteStride")
    if index in doc.decoded_views:
        return doc.decoded_views[index], (int(stride) if stride is not None else None)
    buffers = doc.buffers
    b = view["buffer"]
    if not isinstance(b, int) or not 0 <= b < len(buffers):
        raise _MalformedError(f"bufferViews[{index}] refers to missing buffer {b!r}")
    data = buffers[b]
    offset = int(view.get("byteOffset", 0))
    length = int(view["byteLength"])
    if offset < 0 or length < 0 or offset + length > len(data):
        raise _MalformedError(f"bufferViews[{index}] runs past the end of buffer {b}")
    stride = view.get("byteStride")
    return data[offset : offset + length], (int(stride) if stride is not None else None)


def _read_elements(
    raw: memoryview,
    offset: int,
    count: int,
    ncomp: int,
    dtype: str,
    stride: int | None,
    what: str,
    doc: _Doc | None = None,
    charge: str = "",
) -> NDArray[Any]:
    """(count, ncomp) elements; charged to `doc`'s budget (when given) once they are known to
    lie inside the view, before they are copied."""
    dt = np.dtype(dtype)
    elem = ncomp * dt.itemsize
    step = stride if stride else elem
    if step < elem or offset < 0:
        raise _MalformedError(
            f"{what}: byteStride {step} is smaller than an element ({elem} bytes)"
        )
    if count == 0:
        return np.zeros((0, ncomp), dt)
    end = offset + step * (count - 1) + elem
    if end > len(raw):
        raise _MalformedError(f"{what}: {count} elements run past the end of the buffer view")
    if doc is not None:
        doc.budget.charge(count * ncomp, charge)
    arr = np.ndarray((count, ncomp), dt, buffer=raw, offset=offset, strides=(step, dt.itemsize))
    return arr.copy()


def _accessor(
    doc: _Doc, index: Any, want: str | None = None, *, as_index: bool = False
) -> NDArray[Any]:
    """Accessor `index` as (count, components): float64 with normalized integers scaled, or
    (`as_index`) int64 from unsigned integer scalars. `want` is the required type (`VEC3`)."""
    acc = doc.item("accessors", index)
    what = f"accessor {index}"
    ctype = acc["componentType"]
    if ctype not in _COMPONENTS:
        raise _MalformedError(f"{what}: unknown componentType {ctype!r}")
    dtype, norm_scale = _COMPONENTS[ctype]
    atype = acc["type"]
    if atype not in _TYPE_SIZES:
        raise _MalformedError(f"{what}: unknown type {atype!r}")
    if as_index and (atype != "SCALAR" or ctype not in _INDEX_TYPES):
        raise _MalformedError(f"index {what} must hold unsigned integer scalars")
    if want is not None and atype != want:
        raise _MalformedError(f"{what} is {atype}, expected {want}")
    normalized = bool(acc.get("normalized", False))
    if not as_index and ctype == 5125 and normalized:
        raise _MalformedError(f"{what} is a normalised unsigned int")
    ncomp = _TYPE_SIZES[atype]
    count = acc["count"]
    if not isinstance(count, int) or count < 0:
        raise _MalformedError(f"{what}: bad count {count!r}")
    if count == 0:
        raise _MalformedError(f"{what} has no elements")
    charge = f"reading {what} ({count} elements)"
    if "bufferView" in acc:
        raw, stride = _view_bytes(doc, acc["bufferView"])
        values = _read_elements(
            raw, int(acc.get("byteOffset", 0)), count, ncomp, dtype, stride, what, doc, charge
        )
    else:
        if count > MAX_UNBACKED_ELEMENTS:
            raise _MalformedError(f"{what}: {count} elements without a buffer view")
        doc.budget.charge(count * ncomp, charge)
        values = np.zeros((count, ncomp), np.dtype(dtype))
    sparse = acc.get("sparse")
    if sparse is not None:
        n = int(sparse["count"])
        ind = sparse["indices"]
        ictype = ind["componentType"]
        if ictype not in _INDEX_TYPES:
            raise _MalformedError(f"{what}: sparse indices componentType {ictype!r}")
        iraw, _ = _view_bytes(doc, ind["bufferView"])
        idx = _read_elements(
            iraw, int(ind.get("byteOffset", 0)), n, 1, _COMPONENTS[ictype][0], None, what
        )[:, 0].astype(np.int64)
        val = sparse["values"]
        vraw, _ = _view_bytes(doc, val["bufferView"])
        sval = _read_elements(vraw, int(val.get("byteOffset", 0)), n, ncomp, dtype, None, what)
        if n and idx.max() >= count:
            raise _MalformedError(f"{what}: sparse index {int(idx.max())} ≥ count {count}")
        values[idx] = sval
    if as_index:
        return values.astype(np.int64)
    out = values.astype(np.float64)
    if normalized and norm_scale is not None:
        out = out / norm_scale
        if dtype.startswith("<i"):
            out = np.maximum(out, -1.0)
    return out


def _local_matrix(node: dict[str, Any]) -> NDArray[np.float64]:
    if "matrix" in node:
        m = np.asarray(node["matrix"], np.float64)
        if m.shape != (16,):
            raise _MalformedError("node matrix must have 16 numbers")
        return m.reshape(4, 4).T  # column-major
    t = np.asarray(node.get("translation", [0.0, 0.0, 0.0]), np.float64)
    q = np.asarray(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), np.float64)
    s = np.asarray(node.get("scale", [1.0, 1.0, 1.0]), np.float64)
    if t.shape != (3,) or q.shape != (4,) or s.shape != (3,):
        raise _MalformedError("node translation/rotation/scale have the wrong size")
    qn = float(np.linalg.norm(q))
    x, y, z, w = q / qn if qn > 0 else (0.0, 0.0, 0.0, 1.0)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def _scene_roots(doc: _Doc) -> list[int]:
    """The default scene's root nodes (or the first scene's, or every parentless node)."""
    if doc.get("scenes"):
        scene_index = doc.gltf.get("scene", 0)
        return list(doc.item("scenes", scene_index).get("nodes", []))
    return _parentless(doc)


def _parentless(doc: _Doc) -> list[int]:
    nodes = doc.get("nodes")
    children = {c for n in nodes for c in n.get("children", [])}
    return [i for i in range(len(nodes)) if i not in children]


def _traverse(doc: _Doc, roots: list[int]) -> list[tuple[int, NDArray[np.float64]]]:
    """(node index, world matrix), parents first, depth-first in child order. Each node is
    visited once (as in the Rust reader), so an invalid cyclic hierarchy cannot loop."""
    visited: set[int] = set()
    stack: list[tuple[int, NDArray[np.float64]]] = [(r, np.eye(4)) for r in reversed(roots)]
    out: list[tuple[int, NDArray[np.float64]]] = []
    while stack:
        i, parent = stack.pop()
        node = doc.item("nodes", i)
        if i in visited:
            continue
        visited.add(i)
        world = parent @ _local_matrix(node)
        stack.extend((c, world) for c in reversed(list(node.get("children", []))))
        out.append((i, world))
    return out


class _Worlds:
    """World transforms of every node, for skin joints: as in the scene where the scene holds
    the node, else down from the parentless nodes, else (a cycle) its own transform."""

    def __init__(self, doc: _Doc, scene: list[tuple[int, NDArray[np.float64]]]) -> None:
        self.doc = doc
        self.scene = dict(scene)
        self.all = dict(_traverse(doc, _parentless(doc)))

    def of(self, node: int) -> NDArray[np.float64]:
        if node in self.scene:
            return self.scene[node]
        if node in self.all:
            return self.all[node]
        return _local_matrix(self.doc.item("nodes", node))


def _bind_pose(
    doc: _Doc, prim: dict[str, Any], skin_index: Any, n: int, worlds: _Worlds
) -> NDArray[np.float64] | None:
    """Joint world · inverse bind matrix of the joint with the largest total weight over the
    primitive's vertices (the first on ties): where glTF viewers draw a skinned mesh in its bind
    pose. None without joint weights (the node's transform is used)."""
    skin = doc.item("skins", skin_index)
    joints = list(skin.get("joints", []))
    totals = np.zeros(len(joints), np.float64)
    attrs = prim["attributes"]
    s = 0
    while f"JOINTS_{s}" in attrs and f"WEIGHTS_{s}" in attrs:
        jacc = doc.item("accessors", attrs[f"JOINTS_{s}"])
        if jacc.get("componentType") not in (5121, 5123):
            raise _MalformedError(f"JOINTS_{s} must hold unsigned bytes or shorts")
        slots = _accessor(doc, attrs[f"JOINTS_{s}"], "VEC4")
        weights = _accessor(doc, attrs[f"WEIGHTS_{s}"], "VEC4")
        if slots.shape[0] != n or weights.shape[0] != n:
            raise _MalformedError(
                f"JOINTS_{s} / WEIGHTS_{s} hold {slots.shape[0]} / {weights.shape[0]} elements "
                f"for {n} vertices"
            )
        w = weights.astype(np.float32).ravel()  # the Rust reader sums float32 weights
        j = slots.ravel().astype(np.int64)
        moving = w > 0  # zero, negative and NaN weights move nothing
        if moving.any() and j[moving].max() >= len(joints):
            raise _MalformedError(
                f"JOINTS_{s} refers to joint {int(j[moving].max())} of a skin with "
                f"{len(joints)} joints"
            )
        for slot, weight in zip(j[moving].tolist(), w[moving].tolist(), strict=True):
            totals[slot] += weight  # in order, in float64, as the Rust reader
        s += 1
    if not (totals > 0).any():
        return None
    best = int(np.argmax(totals))
    if "inverseBindMatrices" in skin:
        m = _accessor(doc, skin["inverseBindMatrices"], "MAT4")
        if m.shape[0] <= best:
            raise _MalformedError(
                f"skin {skin_index}: {m.shape[0]} inverse bind matrices for {len(joints)} joints"
            )
        inverse_bind = m[best].reshape(4, 4).T  # column-major
    else:
        inverse_bind = np.eye(4)
    return worlds.of(joints[best]) @ inverse_bind


def _primitive_triangles(mode: int, idx: NDArray[np.int64]) -> NDArray[np.int64]:
    """Triangles of a primitive's index list; strips and fans as the glTF spec defines them
    (degenerate triangles kept, as in the Rust reader)."""
    n = idx.size
    if mode == MODE_TRIANGLES:
        return idx[: n - n % 3].reshape(-1, 3)
    if n < 3:
        return np.zeros((0, 3), np.int64)
    i = np.arange(n - 2)
    if mode == MODE_TRIANGLE_STRIP:  # glTF: {v_i, v_(i+1+i%2), v_(i+2-i%2)}
        return np.stack([idx[i], idx[i + 1 + i % 2], idx[i + 2 - i % 2]], axis=1)
    # fan, glTF: {v_(i+1), v_(i+2), v_0}
    return np.stack([idx[i + 1], idx[i + 2], np.full(n - 2, idx[0])], axis=1)


def _target_names(mesh: dict[str, Any]) -> list[str]:
    """Names of a mesh's morph targets (as many as its primitive with the most): from
    `extras.targetNames`, `target{i}` where missing or empty, `name#i` for a repeated name."""
    count = max((len(p.get("targets", [])) for p in mesh["primitives"]), default=0)
    extras = mesh.get("extras")
    given = extras.get("targetNames") if isinstance(extras, dict) else None
    if not isinstance(given, list):
        given = []
    names: list[str] = []
    for i in range(count):
        g = given[i] if i < len(given) else None
        name = g if isinstance(g, str) and g else f"target{i}"
        names.append(f"{name}#{i}" if name in names else name)
    return names


def _sample(
    interp: str, times: NDArray[np.float64], values: NDArray[np.float64], t: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Sample a (K, M) key array (CUBICSPLINE: (K, 3, M)) at times `t` → (F, M)."""
    k = times.size
    if interp == "CUBICSPLINE":
        vals = values[:, 1]
    else:
        vals = values
    if k == 1:
        return np.repeat(vals[:1], t.size, axis=0)
    seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, k - 2)
    t0 = times[seg]
    t1 = times[seg + 1]
    dt = t1 - t0
    s = np.where(dt > 0, (t - t0) / np.where(dt > 0, dt, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)[:, None]
    before = (t <= times[0])[:, None]
    after = (t >= times[-1])[:, None]
    if interp == "STEP":
        out = np.where(s >= 1.0, vals[seg + 1], vals[seg])
    elif interp == "CUBICSPLINE":
        v0 = vals[seg]
        v1 = vals[seg + 1]
        b0 = values[seg, 2] * dt[:, None]
        a1 = values[seg + 1, 0] * dt[:, None]
        s2 = s * s
        s3 = s2 * s
        out = (
            (2 * s3 - 3 * s2 + 1) * v0
            + (s3 - 2 * s2 + s) * b0
            + (-2 * s3 + 3 * s2) * v1
            + (s3 - s2) * a1
        )
    else:
        out = vals[seg] * (1 - s) + vals[seg + 1] * s
    out = np.where(before, vals[0], out)
    return np.where(after, vals[-1], out)


def _read_regular(path: Path) -> bytes:
    """A FIFO or device named `x.glb` would block or never end."""
    return read_regular(path)


def _build(path: Path, fps: float) -> tuple[Mesh, list[Animation]]:
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise FaceretError(f"{path}: the sampling rate must be positive, got {fps!r}")
    data = _read_regular(path)
    gltf, glb_bin = _parse_container(path, data)
    required = gltf.get("extensionsRequired", [])
    for ext, why in _UNSUPPORTED_GEOMETRY.items():
        if isinstance(required, list) and ext in required:
            raise file_error(path, f"requires {ext}: {why}")
    buffers, external = _load_buffers(path, gltf, glb_bin)
    doc = _Doc(path, gltf, buffers, _Budget(len(data) + external))
    del data
    _decode_meshopt_views(doc)
    mesh = _build_mesh(doc)
    mesh.validate(str(path))
    return mesh, _animations(doc, fps)


def _build_mesh(doc: _Doc) -> Mesh:
    positions: list[NDArray[np.float64]] = []
    triangles: list[NDArray[np.int64]] = []
    parts: list[Part] = []
    morph_names: list[str] = []  # merged by name, in order of first use
    morph_index: dict[str, int] = {}
    # per primitive block: (vertex offset, count, {morph index: deltas})
    blocks: list[tuple[int, int, dict[int, NDArray[np.float64]]]] = []
    vertex_base = 0
    tri_base = 0
    scene = _traverse(doc, _scene_roots(doc))
    worlds = _Worlds(doc, scene)
    for node_index, world in scene:
        node = doc.item("nodes", node_index)
        if "mesh" not in node:
            continue
        mesh_index = node["mesh"]
        gmesh = doc.item("meshes", mesh_index)
        mesh_name = gmesh.get("name") or f"mesh{mesh_index}"
        names = _target_names(gmesh)
        doc.budget.charge(len(names), f"naming the morph targets of mesh '{mesh_name}'")
        for p_index, prim in enumerate(gmesh["primitives"]):
            where = f"mesh '{mesh_name}' primitive {p_index}"
            attrs = prim["attributes"]
            if "POSITION" not in attrs:
                continue
            mode = prim.get("mode", MODE_TRIANGLES)
            if mode not in (MODE_TRIANGLES, MODE_TRIANGLE_STRIP, MODE_TRIANGLE_FAN):
                continue  # points and lines
            try:
                pos = _accessor(doc, attrs["POSITION"], "VEC3")
                n = pos.shape[0]
                if "indices" in prim:
                    idx = _accessor(doc, prim["indices"], as_index=True)[:, 0]
                else:
                    doc.budget.charge(n, f"listing {n} vertices")
                    idx = np.arange(n, dtype=np.int64)
                if idx.size and idx.max() >= n:
                    raise _MalformedError(f"index {int(idx.max())} ≥ vertex count {n}")
                tris = _primitive_triangles(mode, idx)
                if tris.shape[0] == 0:
                    continue
                doc.budget.charge(
                    3 * n + 3 * tris.shape[0], f"adding {n} vertices and {tris.shape[0]} triangles"
                )
                transform = world
                if "skin" in node:
                    pose = _bind_pose(doc, prim, node["skin"], n, worlds)
                    transform = world if pose is None else pose
                merged: list[int] = []
                for name in names:  # every target the mesh names exists in the merged mesh
                    if name not in morph_index:
                        doc.budget.charge(3 * vertex_base, f"a new morph target '{name}'")
                        morph_index[name] = len(morph_names)
                        morph_names.append(name)
                    merged.append(morph_index[name])
                doc.budget.charge(
                    3 * n * len(morph_names),
                    f"{len(morph_names)} morph targets over {n} more vertices",
                )
                linear = transform[:3, :3]
                deltas: dict[int, NDArray[np.float64]] = {}
                for t_index, target in enumerate(prim.get("targets", [])):
                    if "POSITION" not in target:
                        continue
                    d = _accessor(doc, target["POSITION"], "VEC3")
                    if d.shape[0] != n:
                        raise _MalformedError(
                            f"morph target {t_index} has {d.shape[0]} offsets for {n} vertices"
                        )
                    if t_index < len(merged):
                        deltas[merged[t_index]] = d @ linear.T
            except _MalformedError as e:
                raise _MalformedError(f"{where}: {e}") from None
            positions.append(pos @ linear.T + transform[:3, 3])
            triangles.append(tris + vertex_base)
            material = prim.get("material")
            material_name = None
            if material is not None:
                material_name = doc.item("materials", material).get("name") or None
            source = GltfSource(
                node=node_index,
                node_name=node.get("name") or None,
                mesh=mesh_index,
                mesh_name=gmesh.get("name") or None,
                primitive=p_index,
                skin=node.get("skin"),
                first_vertex=vertex_base,
                vertex_count=n,
                transform=tuple(float(x) for x in transform.T.ravel()),
                targets=tuple(merged),
            )
            name = f"{mesh_name}#{p_index}"
            parts.append(Part(name, material_name, tri_base, tris.shape[0], source))
            blocks.append((vertex_base, n, deltas))
            vertex_base += n
            tri_base += tris.shape[0]
    if not positions:
        raise file_error(doc.path, "no triangle mesh primitive with POSITION")
    morph = np.zeros((len(morph_names), vertex_base, 3), np.float32)
    for base, n, deltas in blocks:
        for m, d in deltas.items():
            morph[m, base : base + n] = d
    return Mesh(
        positions=np.concatenate(positions).astype(np.float32),
        triangles=np.concatenate(triangles).astype(np.int64),
        parts=parts,
        morph_names=morph_names,
        morph_deltas=morph,
    )


def _animations(doc: _Doc, fps: float) -> list[Animation]:
    """One weights animation per glTF animation with `weights` channels. Its curves are the
    morph target names of the animated meshes, in order of first use; a later channel wins
    where two drive the same name. Frame times are rounded to float32 like the key times (as
    in the Rust reader), so a frame that lands on a key sees that key."""
    out: list[Animation] = []
    fps32 = float(np.float32(fps))
    for a_index, anim in enumerate(doc.get("animations")):
        a_name = anim.get("name") or f"animation{a_index}"
        samplers = anim.get("samplers", [])
        curves: list[str] = []
        column_of: dict[str, int] = {}
        channels: list[tuple[list[int], NDArray[np.float64], NDArray[np.float64], str]] = []
        for c_index, channel in enumerate(anim.get("channels", [])):
            target = channel["target"]
            if target.get("path") != "weights":
                continue
            node = doc.item("nodes", target.get("node"))
            if "mesh" not in node:
                continue
            names = _target_names(doc.item("meshes", node["mesh"]))
            doc.budget.charge(len(names), f"animation '{a_name}' channel {c_index}")
            columns: list[int] = []
            for name in names:
                if name not in column_of:
                    column_of[name] = len(curves)
                    curves.append(name)
                columns.append(column_of[name])
            where = f"animation '{a_name}' channel {c_index}"
            s_index = channel["sampler"]
            if not isinstance(s_index, int) or not 0 <= s_index < len(samplers):
                raise _MalformedError(f"{where}: no sampler {s_index!r}")
            sampler = samplers[s_index]
            interp = sampler.get("interpolation", "LINEAR")
            if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
                raise _MalformedError(f"{where}: unknown interpolation {interp!r}")
            times = _accessor(doc, sampler["input"], "SCALAR")[:, 0]  # float32 values
            if not np.isfinite(times).all() or (np.diff(times) < 0).any():
                raise _MalformedError(f"{where}: key times must be finite and increasing")
            values = _accessor(doc, sampler["output"], "SCALAR")[:, 0]
            k = times.size
            m = len(columns)
            per_key = 3 * m if interp == "CUBICSPLINE" else m
            if values.size != k * per_key:
                raise _MalformedError(
                    f"{where}: {values.size} weight values for {k} keys of {m} morph targets "
                    f"({interp})"
                )
            if not np.isfinite(values).all():
                raise _MalformedError(f"{where}: non-finite weight values")
            shape = (k, 3, m) if interp == "CUBICSPLINE" else (k, m)
            channels.append((columns, times, values.reshape(shape), interp))
        if not channels or not curves:
            continue
        duration = max(0.0, max(float(c[1][-1]) for c in channels))
        frames_f = math.floor(duration * fps32 + 1e-4) + 1
        if frames_f * len(curves) > MAX_SAMPLED_VALUES:
            raise _MalformedError(f"animation '{a_name}': {duration} s at {fps} fps is too long")
        frames = int(frames_f)
        sampled = sum(len(c[0]) for c in channels)
        doc.budget.charge(
            frames * (len(curves) + sampled), f"sampling {frames} frames of {len(curves)} curves"
        )
        t = (np.arange(frames, dtype=np.float64) / fps32).astype(np.float32).astype(np.float64)
        weights = np.zeros((frames, len(curves)), np.float32)
        for columns, times, values, interp in channels:
            weights[:, columns] = _sample(interp, times, values, t)
        out.append(Animation(name=a_name, fps=float(fps), curve_names=curves, weights=weights))
    return out


def load_gltf(path: str | Path, fps: float = 30.0) -> tuple[Mesh, list[Animation]]:
    """Load a .gltf/.glb file: the merged triangle mesh and its morph-weight animations.

    Every error, including a malformed or truncated file, is a `FaceretError` naming the file.
    """
    p = Path(path)
    try:
        return _build(p, fps)
    except FaceretError:
        raise
    except _MalformedError as e:
        raise file_error(p, f"malformed glTF: {e}") from None
    except Exception as e:  # any structural problem in untrusted JSON/binary data
        kind = type(e).__name__
        raise file_error(p, f"malformed glTF ({kind}: {e})") from None


__all__ = ["BUDGET_FLOOR_VALUES", "BUDGET_VALUES_PER_BYTE", "load_gltf"]
