"""Writing a model bundle (docs/bundle.md): the rest meshes, landmark files and model, then
the manifest, every file atomically."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.atomic import make_output_folder, write_bytes_atomic, write_text_atomic
from ..core.errors import FaceretError
from ..core.gltf_write import write_glb
from ..core.jsonfile import MAX_VALUES, count_values
from ..core.landmarks import IBUG_COUNT, LANDMARK_COUNT, LandmarkFile
from ..core.mesh import Mesh
from .format import BUNDLE_FORMAT, BUNDLE_VERSION, FILES, MANIFEST, MODEL
from .read import read_manifest, sha256_of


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
    `units` each one's length unit ("m", "cm" or "mm"). The manifest is written last, with the
    SHA-256 of every other file (`checksums`), so a half-written bundle has none."""
    out = Path(out_dir)
    for part, value in (("training", training), ("metrics", metrics)):
        if count_values(value) > MAX_VALUES:  # before any file: no half-written bundle
            raise FaceretError(
                f"{out / MANIFEST}: the manifest's '{part}' would hold more than {MAX_VALUES} "
                "values; not written"
            )
    make_output_folder(out)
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
        # read back from disk: what the engine will hash (bit flips in a copy are refused)
        "checksums": {
            name: f"sha256:{sha256_of(out / name)}"
            for name in [MODEL, *(chars[k][f] for k in ("a", "b") for f in ("rest", "landmarks"))]
        },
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


def update_metrics(path: str | Path, metrics: dict[str, Any]) -> None:
    """Replace the manifest's `metrics` (atomically)."""
    m = read_manifest(path)
    m["metrics"] = metrics
    write_manifest(Path(path), m)
