"""The untriangulated polygons of an OBJ file, for the ICT-FaceKit import alone
(`characters/ict_import.py`): it reads ICT's original quad meshes, keeps their polygons (its
face area is cut by whole quads) and their float64 positions (identity and expression modes are
differences of files, taken exactly). No other reader of the trainer uses it, and the engine
never reads polygons: every triangle mesh — including these files once converted — is read by
the library's OBJ reader (`faceret_train.core.obj.load_obj`, `faceret::io::obj`).

The parse is the library's choice for choice (lines end at `\n`, a BOM is skipped, `#` starts a
comment, parts at every change of object, group or material, at most `MAX_PARTS` of them), so
a file both read gives the same vertices and polygons.
"""

from __future__ import annotations

import io
import re
import warnings
from array import array
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..core.errors import file_error
from ..core.files import open_regular


@dataclass
class ObjPolygons:
    """What an OBJ file holds before triangulation: polygons as a flat index list.

    Polygon `k` has `sizes[k]` vertices, `indices[offsets[k] : offsets[k] + sizes[k]]` (0-based),
    read from 1-based line `lines[k]`. `part_starts[j]` is the first polygon of part `j`.
    """

    positions: NDArray[np.float64]  # (V, 3), as read (float64, so differences are exact)
    sizes: NDArray[np.int64]  # (P,)
    indices: NDArray[np.int64]  # (sum(sizes),)
    lines: NDArray[np.int64]  # (P,)
    part_names: list[str] = field(default_factory=list)
    part_materials: list[str | None] = field(default_factory=list)
    part_starts: list[int] = field(default_factory=list)

    @property
    def offsets(self) -> NDArray[np.int64]:
        return np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(np.int64)

    def polygon(self, k: int) -> NDArray[np.int64]:
        start = int(self.offsets[k])
        return self.indices[start : start + int(self.sizes[k])]


# Rust's `str::trim` (Unicode White_Space) and `split_ascii_whitespace` (no vertical tab), so
# both readers cut lines into the same keywords and tokens
_RUST_WS = "\t\n\x0b\x0c\r \x85\xa0\u1680\u2028\u2029\u202f\u205f\u3000" + "".join(
    map(chr, range(0x2000, 0x200B))
)
_ASCII_WS = re.compile(r"[ \t\n\x0c\r]")
_TOKEN = re.compile(r"[^ \t\n\x0c\r]+")
# Rust's f32 grammar (case-insensitive), ASCII only; Python's float() also takes `1_0`, spaces
# and non-ASCII digits
_FLOAT = re.compile(
    r"[+-]?(?:inf|infinity|nan|(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:e[+-]?[0-9]+)?)", re.I
)
_INTEGER = re.compile(r"[+-]?[0-9]+")
_I64_MAX = 2**63 - 1
_U32_MAX = 2**32 - 1
# the fast paths (numpy over a chunk of lines) take only these bytes; anything else takes the
# exact line-by-line path
_VERTEX_BYTES = b"v0123456789+-.eE \t\r\n"
_FACE_BYTES = b"f0123456789/ \t\r\n"
_CHUNK_BYTES = 1 << 20  # lines buffered before a chunk is parsed
_WHITESPACE_BYTE = re.compile(rb"[ \t\r\n]")
# lines whose keyword the reader never uses: they do not end a run of `v` or `f` lines
_IGNORED_HEADS = frozenset([b"vt", b"vn", b"vp", b"s ", b"l ", b"p ", b"\n", b"\r\n"])
_MAX_FAST_DIGITS = 9  # longer indices (maybe past u32) take the exact path
_MIN_FAST_LINES = 8  # shorter runs take the exact path: numpy's fixed cost is ~100 lines' worth
_BOM = b"\xef\xbb\xbf"
# the most parts a file may have (mesh.rs's MAX_PARTS in io/obj.rs): each costs a few hundred
# bytes here and more in whatever lists them; real files have tens
MAX_PARTS = 10_000


def _text(raw: bytes) -> str:
    """A line as text; bytes that are not UTF-8 replaced (as Rust's `from_utf8_lossy`)."""
    return raw.decode("utf-8", errors="replace")


def _bytes_outside(data: bytes, allowed: bytes) -> bool:
    return bool(data.translate(None, allowed))


def part_name(obj_name: str, group: str) -> str:
    """`object/group`, or "" when the file names neither."""
    return f"{obj_name}/{group}" if obj_name or group else ""


def _split_keyword(line: str) -> tuple[str, str]:
    """(keyword, rest) as the Rust reader cuts a line: trimmed, split at the first ASCII
    whitespace, the rest trimmed."""
    line = line.strip(_RUST_WS)
    m = _ASCII_WS.search(line)
    if m is None:
        return line, ""
    return line[: m.start()], line[m.end() :].strip(_RUST_WS)


def _coordinate(token: str, path: str | Path, line: int) -> float:
    if not _FLOAT.fullmatch(token):
        raise file_error(path, f"bad vertex coordinate '{token}'", line)
    return float(token)


def _corner(token: str, known: int, path: str | Path, line: int) -> int:
    """One face corner (`v`, `v/vt`, `v//vn`, `v/vt/vn`) → 0-based vertex index, as the Rust
    reader resolves it: negative indices count back from the `known` vertices read so far;
    positive ones are checked against the final count once the file is read."""
    head = token.split("/", 1)[0]
    if not _INTEGER.fullmatch(head) or abs(int(head)) > _I64_MAX:
        raise file_error(path, f"bad face vertex '{token}' (no integer index)", line)
    k = int(head)
    if k == 0:
        raise file_error(path, f"face vertex '{token}': index 0 (OBJ indices start at 1)", line)
    resolved = k - 1 if k > 0 else known + k
    if resolved < 0:
        raise file_error(
            path, f"face vertex '{token}' refers before the first vertex ({known} so far)", line
        )
    if resolved > _U32_MAX:
        raise file_error(path, f"face vertex index '{token}' is too large", line)
    return resolved


def _vertex_chunk(lines: list[bytes]) -> NDArray[np.float64] | None:
    """`v x y z` lines parsed together by numpy, or None when any line is not that simple
    (a fourth coordinate, a comment, a name for a number): the exact path then reads them."""
    chunk = b"".join(lines)
    if _bytes_outside(chunk, _VERTEX_BYTES) or chunk.count(b"v") != len(lines):
        return None
    with warnings.catch_warnings():
        # numpy warns (here: raises) when a token is not a number and it stops early
        warnings.simplefilter("error")
        try:
            xyz = np.fromstring(chunk.replace(b"v", b" "), dtype=np.float64, sep=" ")
        except (ValueError, DeprecationWarning):
            return None
    if xyz.size != 3 * len(lines):
        return None
    return xyz.reshape(-1, 3)


def _corner_tokens(b: NDArray[np.uint8]) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """Start offsets and values of the vertex indices in face text of digits, `/`, `f` and
    whitespace (the texture and normal indices after `/` skipped), or None when a corner does
    not start with its vertex index or an index has more than `_MAX_FAST_DIGITS` digits."""
    digit = (b >= 48) & (b <= 57)
    slash = b == 47
    boundary = ~(digit | slash)  # whitespace or the keyword
    if (slash & np.concatenate([[True], boundary[:-1]])).any():
        return None  # `/2`: no vertex index
    idx = np.arange(b.size, dtype=np.int64)
    last_boundary = np.maximum.accumulate(np.where(boundary, idx, -1))
    last_slash = np.maximum.accumulate(np.where(slash, idx, -1))
    index_digit = digit & (last_slash < last_boundary)
    del idx, last_boundary, last_slash
    after = np.concatenate([index_digit[1:], [False]])
    before = np.concatenate([[False], index_digit[:-1]])
    starts = np.flatnonzero(index_digit & ~before)
    ends = np.flatnonzero(index_digit & ~after)
    lengths = ends - starts + 1
    if lengths.size and int(lengths.max()) > _MAX_FAST_DIGITS:
        return None
    values = np.zeros(starts.size, np.int64)
    for k in range(int(lengths.max()) if lengths.size else 0):
        more = lengths > k
        values[more] = values[more] * 10 + (b[starts[more] + k].astype(np.int64) - 48)
    return starts, values


def _face_chunk(lines: list[bytes]) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """`f a b c ...` lines (`a/vt/vn` corners too) parsed together: (sizes, 0-based indices),
    or None when any line needs the exact path (negative or zero indices, fewer than three
    corners, comments, anything unusual)."""
    chunk = b"".join(lines)
    if _bytes_outside(chunk, _FACE_BYTES) or chunk.count(b"f") != len(lines):
        return None
    b = np.frombuffer(chunk, np.uint8)
    found = _corner_tokens(b)
    if found is None:
        return None
    starts, values = found
    line_ends = np.cumsum([len(x) for x in lines])
    line_of = np.searchsorted(line_ends, starts, side="right")
    sizes = np.bincount(line_of, minlength=len(lines)).astype(np.int64)
    if (sizes < 3).any() or (values.size and int(values.min()) < 1):
        return None
    return sizes, values - 1


def _long_face(raw: bytes) -> NDArray[np.int64] | None:
    """The 0-based corners of one huge `f` line, parsed a window of about `_CHUNK_BYTES` at a
    time (cut at whitespace), or None when it needs the exact path."""
    if _bytes_outside(raw, _FACE_BYTES) or raw.count(b"f") != 1:
        return None
    parts: list[NDArray[np.int64]] = []
    start = 1  # after the keyword
    while start < len(raw):
        end = len(raw)
        if start + _CHUNK_BYTES < len(raw):
            cut = _WHITESPACE_BYTE.search(raw, start + _CHUNK_BYTES)
            end = cut.start() if cut else len(raw)
        window = np.frombuffer(raw, np.uint8, count=end - start, offset=start)
        found = _corner_tokens(window)
        if found is None:
            return None
        parts.append(found[1])
        start = end
    values = np.concatenate(parts) if parts else np.zeros(0, np.int64)
    if values.size < 3 or int(values.min()) < 1:
        return None
    return values - 1


class _Reader:
    """The OBJ reader's state: lines go in one by one (bytes, as read), compact arrays come
    out. Runs of simple `v` and `f` lines are buffered and parsed by numpy a chunk at a time;
    every other line, and any chunk numpy cannot take whole, goes through the exact path, which
    mirrors the Rust reader. A buffered chunk is parsed before any other line is looked at, so
    the first error in the file is the one reported."""

    def __init__(self, path: str | Path) -> None:
        self.path = path
        self.positions: list[NDArray[np.float64]] = []
        self.vertex_count = 0  # `v` lines parsed so far
        self.sizes: list[NDArray[np.int64]] = []
        self.indices: list[NDArray[np.int64]] = []
        self.face_lines = array("q")
        self.polygon_count = 0
        self.part_names: list[str] = []
        self.part_materials: list[str | None] = []
        self.part_starts: list[int] = []
        self.state: tuple[str, str, str | None] = ("", "", None)
        self.open_state: tuple[str, str, str | None] | None = None
        self.buffer: list[bytes] = []
        self.buffer_lines: list[int] = []
        self.buffer_kind = b""

    # ------------------------------------------------------------------ lines

    def other(self, n: int, raw: bytes) -> tuple[bytes, int]:
        """A line that does not continue the buffered run (`_read_lines` appends those): the
        run is parsed, then this line starts a new one or takes the exact path. Returns the
        kind of run now buffered (`b"v "`, `b"f "` or `b""`) and its size in bytes."""
        self.flush()
        head = raw[:2]
        if head in (b"v ", b"f ") and len(raw) < _CHUNK_BYTES:
            if head == b"f ":
                self._open_part_if_needed(n)
            self.buffer.append(raw)
            self.buffer_lines.append(n)
            self.buffer_kind = head
            return head, len(raw)
        if head == b"f ":
            corners = _long_face(raw)
            if corners is not None:
                self._open_part_if_needed(n)
                self._add_face(n, corners)
                return b"", 0
        if head in _IGNORED_HEADS or raw[:1] == b"#":
            return b"", 0
        self._exact_line(n, raw)
        return b"", 0

    def _exact_line(self, n: int, raw: bytes) -> None:
        keyword, rest = _split_keyword(_text(raw))
        if keyword == "v":
            self._exact_vertex(n, rest)
        elif keyword in ("f", "fo"):
            self._exact_face(n, rest)
        elif keyword == "o":
            self.state = (rest, self.state[1], self.state[2])
        elif keyword == "g":
            self.state = (self.state[0], " ".join(_TOKEN.findall(rest)), self.state[2])
        elif keyword == "usemtl":
            self.state = (self.state[0], self.state[1], rest or None)
        # vt, vn, vp, s, mtllib, l, p, comments and anything unknown are ignored

    def _exact_vertex(self, n: int, rest: str) -> None:
        self._add_positions(np.array([self._xyz(n, rest)], np.float64), [n])
        self.vertex_count += 1

    def _xyz(self, n: int, rest: str) -> list[float]:
        """`x y z` of a vertex line's data; components after the third are ignored."""
        data = rest.split("#", 1)[0]  # a trailing comment ends the data
        tokens = [m.group() for m in islice(_TOKEN.finditer(data), 3)]
        if len(tokens) < 3:
            raise file_error(self.path, f"vertex with {len(tokens)} coordinates (need 3)", n)
        return [_coordinate(t, self.path, n) for t in tokens]

    def _exact_face(self, n: int, rest: str) -> None:
        data = rest.split("#", 1)[0]
        known = self.vertex_count
        corners = array("q")
        for m in _TOKEN.finditer(data):  # a generator: a huge face stays 8 bytes a corner
            corners.append(_corner(m.group(), known, self.path, n))
        if len(corners) < 3:
            raise file_error(self.path, f"face with {len(corners)} vertices (need 3)", n)
        self._open_part_if_needed(n)
        self._add_face(n, np.frombuffer(corners, np.int64).copy())

    def _add_face(self, n: int, corners: NDArray[np.int64]) -> None:
        self.polygon_count += 1
        self.sizes.append(np.array([corners.size], np.int64))
        self.indices.append(corners)
        self.face_lines.append(n)

    def _open_part_if_needed(self, n: int) -> None:
        """A part starts at a face whenever the (object, group, material) in effect differs
        from the part opened last."""
        if self.state != self.open_state:
            if len(self.part_names) >= MAX_PARTS:
                raise file_error(
                    self.path,
                    f"more than {MAX_PARTS} parts (runs of faces under one object, group and "
                    f"material): faceret reads at most {MAX_PARTS}",
                    n,
                )
            self.part_names.append(part_name(self.state[0], self.state[1]))
            self.part_materials.append(self.state[2])
            self.part_starts.append(self.polygon_count)
            self.open_state = self.state

    # ------------------------------------------------------------------ chunks

    def flush(self) -> None:
        if not self.buffer:
            return
        lines, numbers, kind = self.buffer, self.buffer_lines, self.buffer_kind
        self.buffer, self.buffer_lines, self.buffer_kind = [], [], b""
        if kind == b"v ":
            xyz = _vertex_chunk(lines) if len(lines) >= _MIN_FAST_LINES else None
            if xyz is None:  # the exact path, line by line, for its error or its result
                pairs = zip(numbers, lines, strict=True)
                rows = [self._xyz(n, _split_keyword(_text(raw))[1]) for n, raw in pairs]
                xyz = np.array(rows, np.float64)
            self._add_positions(xyz.reshape(-1, 3), numbers)
            self.vertex_count += len(lines)
            return
        parsed = _face_chunk(lines) if len(lines) >= _MIN_FAST_LINES else None
        if parsed is not None:
            self.sizes.append(parsed[0])
            self.indices.append(parsed[1])
            self.face_lines.extend(numbers)
            self.polygon_count += len(lines)
            return
        for n, raw in zip(numbers, lines, strict=True):  # the exact path (its part is open)
            self._exact_face(n, _split_keyword(_text(raw))[1])

    def _add_positions(self, xyz: NDArray[np.float64], lines: list[int]) -> None:
        bad = np.flatnonzero(~np.isfinite(xyz).all(axis=1))
        if bad.size:
            raise file_error(self.path, "vertex coordinate is NaN or infinite", lines[bad[0]])
        with np.errstate(over="ignore"):
            big = np.flatnonzero(~np.isfinite(xyz.astype(np.float32)).all(axis=1))
        if big.size:
            raise file_error(
                self.path, "vertex coordinate overflows 32-bit float", lines[int(big[0])]
            )
        self.positions.append(xyz)

    # ------------------------------------------------------------------ the end

    def finish(self) -> ObjPolygons:
        self.flush()
        positions = (
            np.concatenate(self.positions) if self.positions else np.zeros((0, 3), np.float64)
        )
        self.positions = []
        sizes = np.concatenate(self.sizes) if self.sizes else np.zeros(0, np.int64)
        indices = np.concatenate(self.indices) if self.indices else np.zeros(0, np.int64)
        self.sizes, self.indices = [], []
        lines = np.frombuffer(self.face_lines, np.int64).copy()
        nv = positions.shape[0]
        if indices.size and int(indices.max()) >= nv:
            corner = int(np.flatnonzero(indices >= nv)[0])
            face = int(np.searchsorted(np.cumsum(sizes), corner, side="right"))
            raise file_error(
                self.path,
                f"face vertex {int(indices[corner]) + 1} is past the last vertex ({nv} vertices)",
                int(lines[face]),
            )
        return ObjPolygons(
            positions=positions,
            sizes=sizes,
            indices=indices,
            lines=lines,
            part_names=self.part_names,
            part_materials=self.part_materials,
            part_starts=self.part_starts,
        )


def _read_lines(lines: Iterable[bytes], path: str | Path) -> ObjPolygons:
    """The reader's loop: a line that continues the buffered run of `v` or `f` lines is
    appended right here (the hot path, a few operations a line); every other goes to
    `_Reader.other`."""
    reader = _Reader(path)
    kind, size = b"", 0
    buffer, numbers = reader.buffer, reader.buffer_lines
    for n, raw in enumerate(_without_bom(lines), start=1):
        head = raw[:2]
        if head == kind:
            size += len(raw)
            if size < _CHUNK_BYTES:
                buffer.append(raw)
                numbers.append(n)
                continue
        elif head in _IGNORED_HEADS or raw[:1] == b"#":
            continue
        kind, size = reader.other(n, raw)
        buffer, numbers = reader.buffer, reader.buffer_lines
    return reader.finish()


def _without_bom(lines: Iterable[bytes]) -> Iterator[bytes]:
    """The lines, the first without a UTF-8 byte order mark (Windows editors write one; it is
    not part of the first keyword)."""
    it = iter(lines)
    first = next(it, None)
    if first is None:
        return
    yield first.removeprefix(_BOM)
    yield from it


def parse_obj_polygons(text: str | bytes, path: str | Path) -> ObjPolygons:
    """Parse OBJ text into untriangulated polygons; errors name `path` and the 1-based line.

    Lines end at `\n` only, as in the Rust reader (Python's `splitlines` would also end them
    at form feeds and other separators). A part starts at a face whenever the (object, group,
    material) in effect differs from the part opened last; `usemtl` with no name means no
    material. Lines starting with `#` are comments, and a trailing `# comment` ends a `v` or
    `f` line (names may hold `#`).
    """
    data = text.encode("utf-8") if isinstance(text, str) else text
    return _read_lines(io.BytesIO(data), path)


def load_obj_polygons(path: str | Path) -> ObjPolygons:
    """Read an OBJ file's vertices and untriangulated polygons (see `parse_obj_polygons`),
    streamed: the file is read line by line into compact arrays, never whole into memory."""
    p = Path(path)
    if p.is_dir():
        raise file_error(path, "is a folder, not an OBJ file")
    try:
        with open_regular(p) as f:  # a FIFO or /dev/zero would block or never end
            return _read_lines(f, path)
    except OSError as e:
        raise file_error(path, f"cannot read the file ({e.strerror or e})") from None
