"""Reading a model bundle (docs/bundle.md) and checking it exactly as the Rust engine does
(crates/faceret/src/bundle.rs), the graph's input tensors for given frames (the tables computed
from the bundle's own rest meshes and landmark files, as the engine does), and its model run
in onnxruntime."""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.errors import FaceretError, file_error
from ..core.files import not_regular_error, read_regular
from ..core.jsonfile import read_json
from ..core.landmarks import LANDMARK_COUNT, LandmarkFile
from ..core.load import load_mesh
from ..data import Character
from .format import (
    BUNDLE_FORMAT,
    BUNDLE_VERSION,
    INPUT_NAMES,
    MANIFEST,
    OUTPUT_NAMES,
    table_inputs,
)


@dataclass(frozen=True)
class CharacterEntry:
    """`characters.a` or `characters.b` of a manifest, checked."""

    name: str
    rest: str
    landmarks: str
    vertices: int


@dataclass
class Bundle:
    """A checked bundle: its manifest and both characters (rest mesh, landmarks, tables)."""

    path: Path
    manifest: dict[str, Any]
    a: Character
    b: Character

    @property
    def model_path(self) -> Path:
        return self.path / self.manifest["model"]


QUOTE_MAX = 60  # the most characters of a manifest value an error message quotes


def _kind(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, int | float):
        return "a number"
    if isinstance(v, str):
        return "a string"
    return "a list" if isinstance(v, list) else "an object"


def _quote(v: Any) -> str:
    text = json.dumps(v, ensure_ascii=False, separators=(",", ":"))
    return text if len(text) <= QUOTE_MAX else text[:QUOTE_MAX] + "..."


def _escaped(text: str) -> str:
    """Control characters escaped (`\\0`, `\\n`), as Rust's `escape_debug` shows them."""
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode() for c in text)


def _u64(v: Any) -> int | None:
    """A JSON whole number Rust reads as u64 (`1.0`, `"1"`, `true` are not)."""
    return v if type(v) is int and 0 <= v < 2**64 else None


def _field(d: dict[str, Any], name: str) -> Any:
    """A field that is present and not null (null counts as absent, as in Rust)."""
    return d.get(name)


def _file_name(d: dict[str, Any], name: str, label: str, what: str = "") -> str:
    """A string field naming a file inside the bundle folder: not empty, not absolute, no
    `..` (the check of bundle.rs's `Manifest::parse`)."""
    v = _field(d, name)
    if v is None:
        raise ValueError(f"no '{label}'{what}")
    if not isinstance(v, str):
        raise ValueError(f"'{label}' must be a file name (a string), not {_kind(v)}")
    rel = PurePosixPath(v)
    if not v or "\0" in v or rel.is_absolute() or any(part == ".." for part in rel.parts):
        raise ValueError(
            f"'{label}' = '{_escaped(v)}' must be a file name inside the bundle folder"
        )
    return v


def _character_entry(chars: dict[str, Any], key: str) -> CharacterEntry:
    label = f"characters.{key}"
    c = _field(chars, key)
    if c is None:
        raise ValueError(f"no '{label}'")
    if not isinstance(c, dict):
        raise ValueError(f"'{label}' must be an object, not {_kind(c)}")
    name = c.get("name", "")
    if "name" in c and not isinstance(name, str):
        raise ValueError(f"'{label}.name' must be a string, not {_kind(name)}")
    rest = _file_name(c, "rest", f"{label}.rest")
    landmarks = _file_name(c, "landmarks", f"{label}.landmarks")
    v = _field(c, "vertices")
    if v is None:
        raise ValueError(f"no '{label}.vertices'")
    vertices = _u64(v)
    if vertices is None:
        raise ValueError(f"'{label}.vertices' must be a whole number, not {_quote(v)}")
    return CharacterEntry(name, rest, landmarks, vertices)


def check_manifest(m: Any, p: Path) -> dict[str, CharacterEntry]:
    """Check a parsed manifest exactly as crates/faceret/src/bundle.rs's `Manifest::parse`
    does (same order, same refusals): a JSON object, the known format and version, a
    `landmark_count` of 88 when given, plain file names inside the folder, whole-number
    vertex counts. Returns both character entries."""

    def bad(message: str) -> FaceretError:
        return file_error(p, message)

    if not isinstance(m, dict):
        raise bad(f"not a faceret bundle manifest: the top level is {_kind(m)}, not an object")
    fmt = _field(m, "format")
    if fmt is None:
        raise bad(f"no 'format' (expected '{BUNDLE_FORMAT}')")
    if fmt != BUNDLE_FORMAT:
        shown = f"'{_escaped(fmt)}'" if isinstance(fmt, str) else _quote(fmt)
        raise bad(f"unknown format {shown} (expected '{BUNDLE_FORMAT}')")
    v = _field(m, "version")
    if v is None:
        raise bad("no 'version'")
    version = _u64(v)
    if version is None:
        raise bad(f"'version' must be a whole number, not {_quote(v)}")
    if version != BUNDLE_VERSION:
        raise bad(
            f"bundle version {version} is not known to this faceret (it reads version "
            f"{BUNDLE_VERSION})"
        )
    k = _field(m, "landmark_count")
    if k is not None:
        count = _u64(k)
        if count is None:
            raise bad(f"'landmark_count' must be a whole number, not {_quote(k)}")
        if count != LANDMARK_COUNT:
            raise bad(f"landmark_count is {count}; faceret pools over {LANDMARK_COUNT} landmarks")
    try:
        _file_name(m, "model", "model", " (the ONNX file's name)")
        chars = _field(m, "characters")
        if chars is None:
            raise ValueError("no 'characters'")
        if not isinstance(chars, dict):
            raise ValueError(f"'characters' must be an object, not {_kind(chars)}")
        entries = {key: _character_entry(chars, key) for key in ("a", "b")}
        manifest_checksums(m)
        return entries
    except ValueError as e:
        raise bad(str(e)) from None


_SHA256 = "sha256:"
_HEX64 = re.compile(r"[0-9A-Fa-f]{64}")


def manifest_checksums(m: dict[str, Any]) -> dict[str, str]:
    """`checksums` (optional): file name → SHA-256 in lowercase hex; ValueError (with the
    message bundle.rs gives) when it is not an object of file name → "sha256:HEX"."""
    c = _field(m, "checksums")
    if c is None:
        return {}
    if not isinstance(c, dict):
        raise ValueError(
            f"'checksums' must be an object of file name → \"sha256:HEX\", not {_kind(c)}"
        )
    out: dict[str, str] = {}
    for name, digest in c.items():
        _file_name({"checksums": name}, "checksums", "checksums")
        hex_ = digest[len(_SHA256) :] if isinstance(digest, str) else ""
        if not (isinstance(digest, str) and digest.startswith(_SHA256) and _HEX64.fullmatch(hex_)):
            raise ValueError(
                f"'checksums.{_escaped(name)}' must be \"sha256:\" and 64 hex digits, not "
                f"{_quote(digest)}"
            )
        out[name] = hex_.lower()
    return out


def sha256_of(path: Path) -> str:
    return hashlib.sha256(read_regular(path)).hexdigest()


def _verify_checksums(root: Path, m: dict[str, Any], names: list[str]) -> None:
    """With `checksums` in the manifest: every file of the bundle listed, each matching (as
    bundle.rs's `verify_checksums`); a bundle without them (older exports) loads unchecked."""
    sums = {PurePosixPath(k): v for k, v in manifest_checksums(m).items()}
    if not sums:
        return
    p = root / MANIFEST
    for name in names:
        expected = sums.get(PurePosixPath(name))
        if expected is None:
            raise file_error(p, f"'checksums' lists no '{name}', a file of the bundle")
        got = sha256_of(root / name)
        if got != expected:
            raise file_error(
                root / name,
                f"its SHA-256 is {got}, but {p} says {_SHA256}{expected}: the file changed or "
                "was damaged after export",
            )


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The checked manifest of the bundle folder `path` (see `check_manifest`)."""
    m, _ = _read_checked_manifest(Path(path))
    return m


def _read_checked_manifest(root: Path) -> tuple[dict[str, Any], dict[str, CharacterEntry]]:
    if not root.is_dir():
        raise file_error(
            root,
            "no such model bundle folder (a bundle is a folder with faceret.json, model.onnx, "
            "a_rest.glb, b_rest.glb and two landmark files)",
        )
    p = root / MANIFEST
    if not p.exists():
        raise file_error(p, "missing: this folder is not a faceret model bundle (no faceret.json)")
    m = read_json(p, "a faceret bundle manifest")
    return m, check_manifest(m, p)


def bundle_members(path: str | Path) -> list[Path]:
    """The files of the bundle folder `path` its manifest names, the manifest first: what
    reading the bundle reads (a command must not write over them)."""
    root = Path(path)
    m, entries = _read_checked_manifest(root)
    names = [MANIFEST, str(m["model"])]
    for entry in entries.values():
        names += [entry.rest, entry.landmarks]
    return [root / n for n in names]


def _member(root: Path, manifest: Path, label: str, name: str) -> Path:
    path = root / name
    wrong = not_regular_error(path)  # a symlink to /dev/zero or a FIFO is there, not a file
    if wrong is not None:
        raise wrong
    if not path.is_file():
        raise file_error(path, f"missing: {manifest} names it as '{label}'")
    return path


def load_bundle(path: str | Path) -> Bundle:
    """Read and check a bundle as the Rust engine does (`Bundle::load`): the manifest (see
    `check_manifest`), every file it names present, the rest meshes' vertex counts equal to
    the manifest's, 88 distinct landmarks and the tables of each character."""
    root = Path(path)
    m, entries = _read_checked_manifest(root)
    p = root / MANIFEST
    _member(root, p, "model", m["model"])
    loaded: dict[str, Character] = {}
    for key, c in entries.items():
        rest = _member(root, p, f"characters.{key}.rest", c.rest)
        lmf = _member(root, p, f"characters.{key}.landmarks", c.landmarks)
        mesh = load_mesh(rest)
        if mesh.vertex_count != c.vertices:
            raise file_error(
                rest,
                f"the rest mesh has {mesh.vertex_count} vertices but {p} says "
                f"characters.{key}.vertices = {c.vertices}",
            )
        lm = LandmarkFile.load(lmf).landmarks88(mesh.positions, str(lmf))
        try:
            ch = Character.from_mesh(c.name or key, mesh, lm)
        except FaceretError as e:
            raise FaceretError(f"{rest} with {lmf}: {e}") from None
        ch.rig_path, ch.landmarks_path = str(rest), str(lmf)
        loaded[key] = ch
    names = [str(m["model"])] + [n for c in entries.values() for n in (c.rest, c.landmarks)]
    _verify_checksums(root, m, names)
    return Bundle(root, m, loaded["a"], loaded["b"])


def graph_inputs(
    a: Character, b: Character, a_frames: NDArray[np.float32], b_frames: NDArray[np.float32]
) -> dict[str, NDArray[Any]]:
    """The graph's named inputs for frames of A and of B (either may have 0 frames)."""
    feeds: dict[str, NDArray[Any]] = {
        "a_vertices": np.ascontiguousarray(a_frames, np.float32).reshape(-1, a.vertex_count, 3),
        "b_vertices": np.ascontiguousarray(b_frames, np.float32).reshape(-1, b.vertex_count, 3),
    }
    for key, ch in (("a", a), ("b", b)):
        feeds.update(table_inputs(key, ch.tables))
    return feeds


class OrtRetargeter:
    """The bundle's model.onnx in onnxruntime (CPU)."""

    def __init__(self, bundle: Bundle, threads: int | None = None) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        self.bundle = bundle
        model = bundle.model_path
        try:
            self.session = ort.InferenceSession(
                str(model), opts, providers=["CPUExecutionProvider"]
            )
        except Exception as e:  # onnxruntime's own types: InvalidProtobuf, Fail, ...
            raise file_error(model, f"not a usable ONNX model ({_first_line(e)})") from None
        inputs = {i.name for i in self.session.get_inputs()}
        outputs = {o.name for o in self.session.get_outputs()}
        missing = [n for n in INPUT_NAMES if n not in inputs]
        missing += [n for n in OUTPUT_NAMES if n not in outputs]
        if missing:
            raise file_error(
                model, f"not a faceret model: no {', '.join(missing[:4])} (docs/bundle.md)"
            )

    def run(
        self, a_frames: NDArray[np.float32], b_frames: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        feeds = graph_inputs(self.bundle.a, self.bundle.b, a_frames, b_frames)
        try:
            b_from_a, a_from_b = self.session.run(OUTPUT_NAMES, feeds)
        except Exception as e:  # a graph that does not fit the bundle's tables
            raise file_error(
                self.bundle.model_path, f"the model fails on this bundle ({_first_line(e)})"
            ) from None
        return b_from_a, a_from_b

    def a_to_b(self, a_frames: NDArray[np.float32], chunk: int = 256) -> NDArray[np.float32]:
        empty = np.zeros((0, self.bundle.b.vertex_count, 3), np.float32)
        parts = [
            self.run(a_frames[s : s + chunk], empty)[0] for s in range(0, len(a_frames), chunk)
        ]
        if not parts:
            return np.zeros((0, self.bundle.b.vertex_count, 3), np.float32)
        return np.concatenate(parts)


def _first_line(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0][:300] if text else type(e).__name__
