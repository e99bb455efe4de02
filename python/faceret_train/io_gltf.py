"""glTF 2.0 reader (.gltf with external/data-URI buffers, .glb), pure numpy + json
(mirrors crates/faceret/src/io/gltf.rs, choice for choice).

The default scene's node tree (or the first scene, or every root node when there are no scenes)
is walked depth-first, parents first, each node once. Every node with a mesh contributes its
TRIANGLES primitives that have POSITION (strips and fans converted as the spec defines them,
degenerate triangles kept; points and lines skipped), positions in world space; index order is
kept even under a mirroring transform. Each primitive becomes one `Part` named
`meshName#primitiveIndex` (`mesh{i}` for an unnamed mesh) with its material's name (None when
unnamed). Morph targets keep position deltas (turned by the node's linear part), are named by
`mesh.extras.targetNames` (`target{i}` where missing or empty, `name#i` for a repeat), merged
by name across meshes in order of first use, and zero where a primitive lacks one.

Each glTF animation with morph `weights` channels becomes one weights `Animation` sampled at
`fps` from t = 0 to its last key; translation, rotation and scale channels are ignored.
"""

from __future__ import annotations

import base64
import json
import math
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import FaceretError, file_error
from .mesh import Animation, Mesh, Part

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
_UNSUPPORTED_EXTENSIONS = ("KHR_draco_mesh_compression", "EXT_meshopt_compression")
# largest accessor allocated without a buffer behind it, largest sampled animation (values)
MAX_UNBACKED_ELEMENTS = 1 << 26
MAX_SAMPLED_VALUES = 1 << 28

MODE_TRIANGLES = 4
MODE_TRIANGLE_STRIP = 5
MODE_TRIANGLE_FAN = 6


class _MalformedError(Exception):
    """Internal: a readable but inconsistent file; turned into a FaceretError at the boundary."""


@dataclass
class _Doc:
    path: Path
    gltf: dict[str, Any]
    buffers: list[memoryview]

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


def _load_buffers(path: Path, gltf: dict[str, Any], glb_bin: bytes | None) -> list[memoryview]:
    """Every buffer's bytes (views, so accessors read without copying whole buffers)."""
    buffers: list[memoryview] = []
    for i, buf in enumerate(gltf.get("buffers", [])):
        uri = buf.get("uri")
        if uri is None:
            if i != 0 or glb_bin is None:
                raise _MalformedError(f"buffers[{i}] has no uri and there is no GLB binary chunk")
            data = glb_bin
        elif uri.startswith("data:"):
            header, _, payload = uri.partition(",")
            if header.endswith(";base64"):
                data = base64.b64decode(payload, validate=False)
            else:
                data = urllib.parse.unquote_to_bytes(payload)
        else:
            file = path.parent / urllib.parse.unquote(uri)
            try:
                data = file.read_bytes()
            except OSError as e:
                raise _MalformedError(f"cannot read buffer '{uri}' ({e.strerror or e})") from None
        length = int(buf.get("byteLength", len(data)))
        if len(data) < length:
            raise _MalformedError(f"buffers[{i}] has {len(data)} bytes, byteLength says {length}")
        buffers.append(memoryview(data)[:length])
    return buffers


def _view_bytes(doc: _Doc, index: Any) -> tuple[memoryview, int | None]:
    view = doc.item("bufferViews", index)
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
    raw: memoryview, offset: int, count: int, ncomp: int, dtype: str, stride: int | None, what: str
) -> NDArray[Any]:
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
    if "bufferView" in acc:
        raw, stride = _view_bytes(doc, acc["bufferView"])
        values = _read_elements(
            raw, int(acc.get("byteOffset", 0)), count, ncomp, dtype, stride, what
        )
    else:
        if count > MAX_UNBACKED_ELEMENTS:
            raise _MalformedError(f"{what}: {count} elements without a buffer view")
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


def _scene_nodes(doc: _Doc) -> list[tuple[int, NDArray[np.float64]]]:
    """(node index, world matrix), parents first, depth-first in child order. Each node is
    visited once (as in the Rust reader), so an invalid cyclic hierarchy cannot loop."""
    scenes = doc.get("scenes")
    nodes = doc.get("nodes")
    if scenes:
        scene_index = doc.gltf.get("scene", 0)
        roots = list(doc.item("scenes", scene_index).get("nodes", []))
    else:
        children = {c for n in nodes for c in n.get("children", [])}
        roots = [i for i in range(len(nodes)) if i not in children]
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


def _build(path: Path, fps: float) -> tuple[Mesh, list[Animation]]:
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise FaceretError(f"{path}: the sampling rate must be positive, got {fps!r}")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise file_error(path, f"cannot read the file ({e.strerror or e})") from None
    gltf, glb_bin = _parse_container(path, data)
    required = gltf.get("extensionsRequired", [])
    for ext in _UNSUPPORTED_EXTENSIONS:
        if ext in required:
            raise file_error(path, f"compressed geometry ({ext}) is not supported")
    doc = _Doc(path, gltf, _load_buffers(path, gltf, glb_bin))

    positions: list[NDArray[np.float64]] = []
    triangles: list[NDArray[np.int64]] = []
    parts: list[Part] = []
    morph_names: list[str] = []  # merged by name, in order of first use
    # per primitive block: (vertex offset, count, {morph index: deltas})
    blocks: list[tuple[int, int, dict[int, NDArray[np.float64]]]] = []
    vertex_base = 0
    tri_base = 0
    for node_index, world in _scene_nodes(doc):
        node = doc.item("nodes", node_index)
        if "mesh" not in node:
            continue
        mesh_index = node["mesh"]
        gmesh = doc.item("meshes", mesh_index)
        mesh_name = gmesh.get("name") or f"mesh{mesh_index}"
        names = _target_names(gmesh)
        linear = world[:3, :3]
        for p_index, prim in enumerate(gmesh["primitives"]):
            where = f"mesh '{mesh_name}' primitive {p_index}"
            attrs = prim["attributes"]
            if "POSITION" not in attrs:
                continue
            mode = prim.get("mode", MODE_TRIANGLES)
            if mode not in (MODE_TRIANGLES, MODE_TRIANGLE_STRIP, MODE_TRIANGLE_FAN):
                continue  # points and lines
            pos = _accessor(doc, attrs["POSITION"], "VEC3")
            n = pos.shape[0]
            if "indices" in prim:
                idx = _accessor(doc, prim["indices"], as_index=True)[:, 0]
            else:
                idx = np.arange(n, dtype=np.int64)
            if idx.size and idx.max() >= n:
                raise _MalformedError(f"{where}: index {int(idx.max())} ≥ vertex count {n}")
            tris = _primitive_triangles(mode, idx)
            if tris.shape[0] == 0:
                continue
            deltas: dict[int, NDArray[np.float64]] = {}
            for t_index, target in enumerate(prim.get("targets", [])):
                if "POSITION" not in target:
                    continue
                d = _accessor(doc, target["POSITION"], "VEC3")
                if d.shape[0] != n:
                    raise _MalformedError(
                        f"{where}: morph target {t_index} has {d.shape[0]} offsets for {n} vertices"
                    )
                name = names[t_index] if t_index < len(names) else f"target{t_index}"
                if name not in morph_names:
                    morph_names.append(name)
                deltas[morph_names.index(name)] = d @ linear.T
            positions.append(pos @ linear.T + world[:3, 3])
            triangles.append(tris + vertex_base)
            material = prim.get("material")
            material_name = None
            if material is not None:
                material_name = doc.item("materials", material).get("name") or None
            parts.append(Part(f"{mesh_name}#{p_index}", material_name, tri_base, tris.shape[0]))
            blocks.append((vertex_base, n, deltas))
            vertex_base += n
            tri_base += tris.shape[0]
    if not positions:
        raise file_error(path, "no triangle mesh primitive with POSITION")
    morph = np.zeros((len(morph_names), vertex_base, 3), np.float32)
    for base, n, deltas in blocks:
        for m, d in deltas.items():
            morph[m, base : base + n] = d
    mesh = Mesh(
        positions=np.concatenate(positions).astype(np.float32),
        triangles=np.concatenate(triangles).astype(np.int64),
        parts=parts,
        morph_names=morph_names,
        morph_deltas=morph,
    )
    mesh.validate(str(path))
    return mesh, _animations(doc, fps)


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
        channels: list[tuple[list[int], NDArray[np.float64], NDArray[np.float64], str]] = []
        for c_index, channel in enumerate(anim.get("channels", [])):
            target = channel["target"]
            if target.get("path") != "weights":
                continue
            node = doc.item("nodes", target.get("node"))
            if "mesh" not in node:
                continue
            columns: list[int] = []
            for name in _target_names(doc.item("meshes", node["mesh"])):
                if name not in curves:
                    curves.append(name)
                columns.append(curves.index(name))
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


__all__ = ["load_gltf"]
