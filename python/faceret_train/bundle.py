"""The model bundle (docs/bundle.md): writing one, reading and checking one, and the graph's
input tensors for given frames (the tables computed from the bundle's own rest meshes and
landmark files, as the Rust engine does)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .atomic import write_bytes_atomic, write_text_atomic
from .data import Character, load_character
from .errors import FaceretError, file_error
from .gltf_write import write_glb
from .landmarks import IBUG_COUNT, LANDMARK_COUNT, LandmarkFile
from .mesh import Mesh

BUNDLE_FORMAT = "faceret-bundle"
BUNDLE_VERSION = 1
MANIFEST = "faceret.json"
MODEL = "model.onnx"
FILES = {
    "a": {"rest": "a_rest.glb", "landmarks": "a_landmarks.json"},
    "b": {"rest": "b_rest.glb", "landmarks": "b_landmarks.json"},
}
TABLE_INPUTS = [
    "mesh_nbr_idx",
    "mesh_nbr_w",
    "assign",
    "pool_w",
    "pooled_nbr_idx",
    "pooled_nbr_w",
]
INPUT_NAMES = ["a_vertices", "b_vertices"] + [f"{c}_{t}" for c in ("a", "b") for t in TABLE_INPUTS]
OUTPUT_NAMES = ["b_from_a", "a_from_b"]


def landmark_file_88(landmarks: NDArray[np.int64]) -> LandmarkFile:
    lm = [int(v) for v in np.asarray(landmarks).tolist()]
    if len(lm) != LANDMARK_COUNT:
        raise FaceretError(f"bundle: {len(lm)} landmarks, expected {LANDMARK_COUNT}")
    return LandmarkFile(indices=lm[:IBUG_COUNT], extra=lm[IBUG_COUNT:])


def write_bundle(
    out_dir: str | Path,
    onnx_bytes: bytes,
    characters: dict[str, tuple[str, Mesh, NDArray[np.int64]]],
    normalisation: dict[str, Any],
    training: dict[str, Any],
    metrics: dict[str, Any] | None = None,
    units: dict[str, str] | None = None,
) -> Path:
    """Write every bundle file; `characters` maps "a"/"b" to (name, rest mesh, 88 landmarks),
    `units` each one's length unit ("m", "cm" or "mm"). The manifest is written last, so a
    half-written bundle has none."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out / MODEL, onnx_bytes)
    chars: dict[str, Any] = {}
    for key in ("a", "b"):
        name, mesh, lm = characters[key]
        write_glb(out / FILES[key]["rest"], mesh, name=name, sparse_targets=True)
        landmark_file_88(lm).save(out / FILES[key]["landmarks"])
        chars[key] = {
            "name": name,
            "rest": FILES[key]["rest"],
            "landmarks": FILES[key]["landmarks"],
            "vertices": mesh.vertex_count,
        }
    manifest: dict[str, Any] = {
        "format": BUNDLE_FORMAT,
        "version": BUNDLE_VERSION,
        "model": MODEL,
        "landmark_count": LANDMARK_COUNT,
        "characters": chars,
        **({"units": units} if units else {}),
        "normalisation": normalisation,
        "training": training,
        "metrics": metrics or {},
    }
    write_manifest(out, manifest)
    return out


def write_manifest(out_dir: Path, manifest: dict[str, Any]) -> None:
    text = json.dumps(manifest, indent=2, allow_nan=False, default=_json_default) + "\n"
    write_text_atomic(Path(out_dir) / MANIFEST, text)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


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


def read_manifest(path: str | Path) -> dict[str, Any]:
    p = Path(path) / MANIFEST
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise file_error(Path(path), f"not a bundle: no {MANIFEST}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise file_error(p, f"unreadable manifest ({e})") from None
    if not isinstance(m, dict) or m.get("format") != BUNDLE_FORMAT:
        raise file_error(p, f"not a faceret bundle (format {m.get('format')!r})")
    if m.get("version") != BUNDLE_VERSION:
        raise file_error(p, f"bundle version {m.get('version')!r} is not supported")
    return m


def load_bundle(path: str | Path) -> Bundle:
    """Read and check a bundle: known format and version, every file present, the rest
    meshes' vertex counts equal to the manifest's."""
    root = Path(path)
    m = read_manifest(root)
    p = root / MANIFEST
    try:
        model = root / m["model"]
        chars = m["characters"]
        entries = {k: chars[k] for k in ("a", "b")}
    except (KeyError, TypeError) as e:
        raise file_error(p, f"manifest lacks {e}") from None
    if not model.is_file():
        raise file_error(model, "missing (named by the bundle's manifest)")
    loaded: dict[str, Character] = {}
    for key, c in entries.items():
        rest, lmf = root / c["rest"], root / c["landmarks"]
        for f in (rest, lmf):
            if not f.is_file():
                raise file_error(f, "missing (named by the bundle's manifest)")
        ch = load_character(str(c.get("name", key)), rest, lmf)
        if ch.vertex_count != int(c["vertices"]):
            raise file_error(
                rest, f"has {ch.vertex_count} vertices, the manifest says {c['vertices']}"
            )
        loaded[key] = ch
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
        t = ch.tables
        feeds[f"{key}_mesh_nbr_idx"] = t.mesh_neighbors.indices.astype(np.int64)
        feeds[f"{key}_mesh_nbr_w"] = t.mesh_neighbors.weights.astype(np.float32)
        feeds[f"{key}_assign"] = t.assignment.astype(np.int64)
        feeds[f"{key}_pool_w"] = t.pool_weights.astype(np.float32)
        feeds[f"{key}_pooled_nbr_idx"] = t.pooled_neighbors.indices.astype(np.int64)
        feeds[f"{key}_pooled_nbr_w"] = t.pooled_neighbors.weights.astype(np.float32)
    return feeds


class OrtRetargeter:
    """The bundle's model.onnx in onnxruntime (CPU)."""

    def __init__(self, bundle: Bundle, threads: int | None = None) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        self.bundle = bundle
        self.session = ort.InferenceSession(
            str(bundle.model_path), opts, providers=["CPUExecutionProvider"]
        )

    def run(
        self, a_frames: NDArray[np.float32], b_frames: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        feeds = graph_inputs(self.bundle.a, self.bundle.b, a_frames, b_frames)
        b_from_a, a_from_b = self.session.run(OUTPUT_NAMES, feeds)
        return b_from_a, a_from_b

    def a_to_b(self, a_frames: NDArray[np.float32], chunk: int = 256) -> NDArray[np.float32]:
        empty = np.zeros((0, self.bundle.b.vertex_count, 3), np.float32)
        parts = [
            self.run(a_frames[s : s + chunk], empty)[0] for s in range(0, len(a_frames), chunk)
        ]
        if not parts:
            return np.zeros((0, self.bundle.b.vertex_count, 3), np.float32)
        return np.concatenate(parts)


def update_metrics(path: str | Path, metrics: dict[str, Any]) -> None:
    """Replace the manifest's `metrics` (atomically)."""
    m = read_manifest(path)
    m["metrics"] = metrics
    write_manifest(Path(path), m)
