"""The bytes behind a glTF document, read safely (mirrors crates/faceret/src/io/gltf_data.rs
and io/uri.rs): the container (GLB chunks or JSON), its buffers (the GLB chunk, `data:` URIs and
files inside the glTF's own folder), its EXT_meshopt_compression buffer views decoded with
meshopt's decoders, accessors (quantised, normalised, sparse) and the budget every decoded value
is charged to. `gltf.py` builds the mesh and animations from them.

A glTF file is a small JSON document pointing at data, so a crafted one can point anywhere or
reuse one accessor many times: a buffer URI must be a `data:` URI or a relative path that stays
inside the glTF's folder and names a regular file at least `byteLength` long (exactly
`byteLength` bytes are read), and every decoded value is charged to a budget of
BUDGET_FLOOR_VALUES + BUDGET_VALUES_PER_BYTE per byte of the file and its buffer files, with the
same counts as the Rust reader, so both refuse the same files.
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import re
import struct
import urllib.parse
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import FaceretError
from .files import is_regular, open_regular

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
MESHOPT = "EXT_meshopt_compression"
# largest accessor allocated without a buffer behind it (elements)
MAX_UNBACKED_ELEMENTS = 1 << 26
# decoded values (4-byte scalars) every file may use, and more per byte of it and its buffers
BUDGET_FLOOR_VALUES = 1 << 25
BUDGET_VALUES_PER_BYTE = 16


class MalformedError(Exception):
    """Internal to the glTF reader: a readable but inconsistent file; `gltf.load_gltf` turns it
    into a FaceretError naming the file."""


class Budget:
    """Decoded values charged so far against the limit (as `Budget` in gltf_data.rs)."""

    def __init__(self, real_bytes: int) -> None:
        self.real_bytes = real_bytes
        self.limit = BUDGET_FLOOR_VALUES + BUDGET_VALUES_PER_BYTE * real_bytes
        self.used = 0

    def charge(self, values: int, what: str) -> None:
        if self.used + values > self.limit:
            raise MalformedError(
                f"{what} would take the decoded data past {self.limit // 1_000_000} million "
                f"values, the limit for a file of {self.real_bytes} bytes "
                f"({BUDGET_FLOOR_VALUES // 1_000_000} million + {BUDGET_VALUES_PER_BYTE} per "
                "byte): accessors reused over and over, or a crafted file"
            )
        self.used += values


@dataclass
class Doc:
    """A glTF document being read: its JSON, its buffers, the budget they are charged to and
    the meshopt views decoded so far."""

    path: Path
    gltf: dict[str, Any]
    buffers: list[memoryview]
    budget: Budget = field(default_factory=lambda: Budget(0))
    decoded_views: dict[int, memoryview] = field(default_factory=dict)

    def get(self, key: str) -> list[Any]:
        value = self.gltf.get(key, [])
        if not isinstance(value, list):
            raise MalformedError(f"'{key}' is not a list")
        return value

    def item(self, key: str, index: Any) -> dict[str, Any]:
        items = self.get(key)
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(items):
            raise MalformedError(f"{key}[{index!r}] does not exist ({len(items)} {key})")
        value = items[index]
        if not isinstance(value, dict):
            raise MalformedError(f"{key}[{index}] is not an object")
        return value


def parse_container(path: Path, data: bytes) -> tuple[dict[str, Any], bytes | None]:
    """JSON document and GLB binary chunk (None for .gltf)."""
    if len(data) >= 4 and struct.unpack_from("<I", data, 0)[0] == GLB_MAGIC:
        if len(data) < 12:
            raise MalformedError("truncated GLB header")
        _, version, length = struct.unpack_from("<III", data, 0)
        if version != 2:
            raise MalformedError(f"GLB version {version} (only 2 is supported)")
        if length > len(data):
            raise MalformedError(f"GLB header says {length} bytes but the file has {len(data)}")
        pos = 12
        json_chunk: bytes | None = None
        bin_chunk: bytes | None = None
        while pos + 8 <= length:
            chunk_len, chunk_type = struct.unpack_from("<II", data, pos)
            pos += 8
            if pos + chunk_len > length:
                raise MalformedError("truncated GLB chunk")
            chunk = data[pos : pos + chunk_len]
            pos += chunk_len
            if chunk_type == CHUNK_JSON and json_chunk is None:
                json_chunk = chunk
            elif chunk_type == CHUNK_BIN and bin_chunk is None:
                bin_chunk = chunk
        if json_chunk is None:
            raise MalformedError("GLB has no JSON chunk")
        text = json_chunk.decode("utf-8")
    else:
        text = data.decode("utf-8-sig")
        bin_chunk = None
    doc = json.loads(text)
    if not isinstance(doc, dict):
        raise MalformedError("the JSON document is not an object")
    return doc, bin_chunk


def load_buffers(
    path: Path, gltf: dict[str, Any], glb_bin: bytes | None
) -> tuple[list[memoryview], int]:
    """Every buffer's first `byteLength` bytes (views, so accessors read without copying whole
    buffers), and how many bytes came from files beside the glTF."""
    buffers: list[memoryview] = []
    external = 0
    raw = gltf.get("buffers", [])
    if not isinstance(raw, list):
        raise MalformedError("'buffers' is not a list")
    blob = glb_bin
    for i, buf in enumerate(raw):
        if not isinstance(buf, dict):
            raise MalformedError(f"buffers[{i}] is not an object")
        length = buf.get("byteLength")
        if not isinstance(length, int) or isinstance(length, bool) or length < 0:
            raise MalformedError(f"buffers[{i}]: bad byteLength {length!r}")
        uri = buf.get("uri")
        if uri is None:
            if blob is not None:
                data, blob = blob, None
            elif _is_meshopt_fallback(buf):
                buffers.append(memoryview(b""))  # only decoded views refer to it
                continue
            else:
                raise MalformedError(
                    f"buffers[{i}]: no uri and no GLB binary chunk to hold its data"
                )
        elif not isinstance(uri, str):
            raise MalformedError(f"buffers[{i}]: uri is not a string")
        elif uri[:5].lower() == "data:":
            data = _decode_data_uri(uri, i)
        elif _has_scheme(uri):
            raise MalformedError(
                f"buffers[{i}]: URI '{_shorten(uri)}' is not read: only data: URIs and relative "
                "paths inside the glTF's folder are"
            )
        else:
            data = _read_beside(path, uri, length, i)
            external += len(data)
        if len(data) < length:
            raise MalformedError(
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
        raise MalformedError(f"buffers[{i}]: data: URI without a comma before its data")
    if header.lower().endswith(";base64"):
        text = re.sub(r"\s", "", payload)
        text += "=" * (-len(text) % 4)  # padding is optional, as in the Rust reader
        try:
            return base64.b64decode(text, validate=True)
        except (binascii.Error, ValueError) as e:
            raise MalformedError(f"buffers[{i}]: data: URI is not valid base64 ({e})") from None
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
        raise MalformedError(f"buffers[{i}]: URI '{shown}' is not valid UTF-8") from None
    if not _stays_inside(relative):
        raise MalformedError(
            f"buffers[{i}]: URI '{shown}' leads outside the glTF's folder: only data: URIs "
            "and relative paths inside it are read"
        )
    folder = path.parent.resolve()
    try:
        resolved = (folder / relative).resolve(strict=True)
    except (OSError, RuntimeError) as e:
        why = e.strerror if isinstance(e, OSError) and e.strerror else type(e).__name__
        raise MalformedError(f"buffers[{i}]: cannot read buffer '{shown}' ({why})") from None
    if not resolved.is_relative_to(folder):
        raise MalformedError(
            f"buffers[{i}]: '{shown}' is a link that leads outside the glTF's folder: not read"
        )

    if not is_regular(resolved):  # a FIFO would block, a device never end
        raise MalformedError(f"buffers[{i}]: '{shown}' is not a regular file: not read")
    try:
        with open_regular(resolved) as f:  # checked again on the handle, opened non-blocking
            size = os.fstat(f.fileno()).st_size
            if size < length:
                raise MalformedError(
                    f"buffers[{i}]: '{shown}' has {size} bytes, its byteLength says {length}"
                )
            return f.read(length)
    except FaceretError:
        raise MalformedError(f"buffers[{i}]: '{shown}' is not a regular file: not read") from None
    except OSError as e:
        why = e.strerror or type(e).__name__
        raise MalformedError(f"buffers[{i}]: cannot read buffer '{shown}' ({why})") from None


def decode_meshopt_views(doc: Doc) -> None:
    """Decodes every EXT_meshopt_compression buffer view with meshoptimizer's own decoders (the
    `meshopt` package), checking what the C++ code asserts first; as gltf_data.rs does."""
    for v, view in enumerate(doc.get("bufferViews")):
        ext = view.get("extensions") if isinstance(view, dict) else None
        ext = ext.get(MESHOPT) if isinstance(ext, dict) else None
        if ext is None:
            continue
        where = f"buffer view {v}: {MESHOPT}"
        if not isinstance(ext, dict):
            raise MalformedError(f"{where} is not an object")
        b, offset = ext.get("buffer"), ext.get("byteOffset", 0)
        blen, stride, count = ext.get("byteLength"), ext.get("byteStride"), ext.get("count")
        mode, flt = ext.get("mode"), ext.get("filter", "NONE")
        ints = (b, offset, blen, stride, count)
        if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in ints):
            raise MalformedError(f"{where}: buffer, byteOffset, byteLength, byteStride, count")
        if not isinstance(b, int) or not 0 <= b < len(doc.buffers):
            raise MalformedError(f"{where}: no buffer {b!r}")
        source = doc.buffers[b]
        if offset + blen > len(source):
            raise MalformedError(f"{where}: its data lies outside its buffer")
        view_length = view.get("byteLength")
        if not isinstance(view_length, int) or count * stride > view_length:
            raise MalformedError(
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
            raise MalformedError(
                f"{where}: byteStride {stride} (ATTRIBUTES need 4 to 256, in fours)"
            )
        fits = {
            "NONE": True,
            "OCTAHEDRAL": stride in (4, 8),
            "QUATERNION": stride == 8,
            "EXPONENTIAL": True,
        }
        if not fits.get(flt, False):
            raise MalformedError(f"{where}: filter '{flt}' with byteStride {stride}")
    elif mode in ("TRIANGLES", "INDICES"):
        if flt != "NONE":
            raise MalformedError(f"{where}: filter {flt} on indices")
        if mode == "TRIANGLES" and count % 3:
            raise MalformedError(f"{where}: TRIANGLES of {count} indices (not a multiple of 3)")
        if stride not in (2, 4):
            raise MalformedError(f"{where}: byteStride {stride} for indices (2 or 4)")
    else:
        raise MalformedError(f"{where}: unknown mode {mode!r}")
    if count == 0:
        return b""
    try:
        import meshopt
    except ImportError:
        raise MalformedError(
            f"{where}: decoding it needs the Python package 'meshopt' (Python ≥ 3.11; "
            "pip install meshopt)"
        ) from None
    try:
        rows = meshopt.decode_gltf_buffer(data, count, stride, mode, None if flt == "NONE" else flt)
    except (ValueError, RuntimeError) as e:
        raise MalformedError(f"{where}: the compressed data is malformed ({e})") from None
    return np.ascontiguousarray(rows).tobytes()


def _view_bytes(doc: Doc, index: Any) -> tuple[memoryview, int | None]:
    view = doc.item("bufferViews", index)
    stride = view.get("byteStride")
    if index in doc.decoded_views:
        return doc.decoded_views[index], (int(stride) if stride is not None else None)
    buffers = doc.buffers
    b = view["buffer"]
    if not isinstance(b, int) or not 0 <= b < len(buffers):
        raise MalformedError(f"bufferViews[{index}] refers to missing buffer {b!r}")
    data = buffers[b]
    offset = int(view.get("byteOffset", 0))
    length = int(view["byteLength"])
    if offset < 0 or length < 0 or offset + length > len(data):
        raise MalformedError(f"bufferViews[{index}] runs past the end of buffer {b}")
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
    doc: Doc | None = None,
    charge: str = "",
) -> NDArray[Any]:
    """(count, ncomp) elements; charged to `doc`'s budget (when given) once they are known to
    lie inside the view, before they are copied."""
    dt = np.dtype(dtype)
    elem = ncomp * dt.itemsize
    step = stride if stride else elem
    if step < elem or offset < 0:
        raise MalformedError(f"{what}: byteStride {step} is smaller than an element ({elem} bytes)")
    if count == 0:
        return np.zeros((0, ncomp), dt)
    end = offset + step * (count - 1) + elem
    if end > len(raw):
        raise MalformedError(f"{what}: {count} elements run past the end of the buffer view")
    if doc is not None:
        doc.budget.charge(count * ncomp, charge)
    arr = np.ndarray((count, ncomp), dt, buffer=raw, offset=offset, strides=(step, dt.itemsize))
    return arr.copy()


def accessor(
    doc: Doc, index: Any, want: str | None = None, *, as_index: bool = False
) -> NDArray[Any]:
    """Accessor `index` as (count, components): float64 with normalized integers scaled, or
    (`as_index`) int64 from unsigned integer scalars. `want` is the required type (`VEC3`)."""
    acc = doc.item("accessors", index)
    what = f"accessor {index}"
    ctype = acc["componentType"]
    if ctype not in _COMPONENTS:
        raise MalformedError(f"{what}: unknown componentType {ctype!r}")
    dtype, norm_scale = _COMPONENTS[ctype]
    atype = acc["type"]
    if atype not in _TYPE_SIZES:
        raise MalformedError(f"{what}: unknown type {atype!r}")
    if as_index and (atype != "SCALAR" or ctype not in _INDEX_TYPES):
        raise MalformedError(f"index {what} must hold unsigned integer scalars")
    if want is not None and atype != want:
        raise MalformedError(f"{what} is {atype}, expected {want}")
    normalized = bool(acc.get("normalized", False))
    if not as_index and ctype == 5125 and normalized:
        raise MalformedError(f"{what} is a normalised unsigned int")
    ncomp = _TYPE_SIZES[atype]
    count = acc["count"]
    if not isinstance(count, int) or count < 0:
        raise MalformedError(f"{what}: bad count {count!r}")
    if count == 0:
        raise MalformedError(f"{what} has no elements")
    charge = f"reading {what} ({count} elements)"
    if "bufferView" in acc:
        raw, stride = _view_bytes(doc, acc["bufferView"])
        values = _read_elements(
            raw, int(acc.get("byteOffset", 0)), count, ncomp, dtype, stride, what, doc, charge
        )
    else:
        if count > MAX_UNBACKED_ELEMENTS:
            raise MalformedError(f"{what}: {count} elements without a buffer view")
        doc.budget.charge(count * ncomp, charge)
        values = np.zeros((count, ncomp), np.dtype(dtype))
    sparse = acc.get("sparse")
    if sparse is not None:
        n = int(sparse["count"])
        ind = sparse["indices"]
        ictype = ind["componentType"]
        if ictype not in _INDEX_TYPES:
            raise MalformedError(f"{what}: sparse indices componentType {ictype!r}")
        iraw, _ = _view_bytes(doc, ind["bufferView"])
        idx = _read_elements(
            iraw, int(ind.get("byteOffset", 0)), n, 1, _COMPONENTS[ictype][0], None, what
        )[:, 0].astype(np.int64)
        val = sparse["values"]
        vraw, _ = _view_bytes(doc, val["bufferView"])
        sval = _read_elements(vraw, int(val.get("byteOffset", 0)), n, ncomp, dtype, None, what)
        if n and idx.max() >= count:
            raise MalformedError(f"{what}: sparse index {int(idx.max())} ≥ count {count}")
        values[idx] = sval
    if as_index:
        return values.astype(np.int64)
    out = values.astype(np.float64)
    if normalized and norm_scale is not None:
        out = out / norm_scale
        if dtype.startswith("<i"):
            out = np.maximum(out, -1.0)
    return out
