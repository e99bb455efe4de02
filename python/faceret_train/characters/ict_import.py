"""ICT-FaceKit import: pack an ICT-FaceKit clone's `FaceXModel/` OBJ files into the arrays of
`ict_face.npz` (see shared/README.md).

The face area is the first `FACE_VERTICES` vertices of the head mesh; its polygons are the head's
polygons whose vertices all lie inside it (all quads: the `M_Face` material run), split into
triangles in two blocks: every quad's (0, 1, 2), then every quad's (0, 2, 3).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.atomic import write_bytes_atomic
from ..core.errors import FaceretError, file_error
from ..core.files import read_regular
from .obj_polygons import load_obj_polygons

FACE_VERTICES = 9409
NARROW_FACE_VERTICES = 6706
IDENTITY_COUNT = 100
NEUTRAL_FILE = "generic_neutral_mesh.obj"
INDEX_FILE = "vertex_indices.json"
LANDMARK_KEY = "idx_to_landmark_verts"

PACKED_KEYS = (
    "neutral",
    "quads",
    "triangles_extra",
    "triangles",
    "expression_names",
    "expression_modes",
    "identity_names",
    "identity_modes",
    "landmarks68",
    "narrow_face_vertices",
)


def facexmodel_folder(src: str | Path) -> Path:
    """`src` itself when it holds the neutral OBJ, else `src/FaceXModel` (a clone's root)."""
    root = Path(src)
    if (root / NEUTRAL_FILE).is_file():
        return root
    if (root / "FaceXModel" / NEUTRAL_FILE).is_file():
        return root / "FaceXModel"
    raise file_error(root, f"no {NEUTRAL_FILE} here or in FaceXModel/ (is this ICT-FaceKit?)")


def _read_index(folder: Path) -> dict[str, Any]:
    path = folder / INDEX_FILE
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise file_error(path, f"cannot read the file ({e.strerror or e})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise file_error(path, f"not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise file_error(path, "expected a JSON object")
    for key, want in (("expressions", str), (LANDMARK_KEY, int)):
        value = data.get(key)
        if not isinstance(value, list) or not all(isinstance(x, want) for x in value):
            raise file_error(path, f"'{key}' must be a list of {want.__name__}")
    return data


def _face_positions(path: Path, head_vertices: int | None) -> NDArray[np.float64]:
    poly = load_obj_polygons(path)
    if head_vertices is not None and poly.positions.shape[0] != head_vertices:
        raise file_error(
            path,
            f"has {poly.positions.shape[0]} vertices but {NEUTRAL_FILE} has {head_vertices}",
        )
    if poly.positions.shape[0] < FACE_VERTICES:
        raise file_error(
            path, f"has {poly.positions.shape[0]} vertices (the face area needs {FACE_VERTICES})"
        )
    return poly.positions[:FACE_VERTICES]


def _modes(
    folder: Path, names: list[str], neutral: NDArray[np.float64], head_vertices: int
) -> tuple[list[str], NDArray[np.float32]]:
    found: list[str] = []
    modes: list[NDArray[np.float32]] = []  # differences taken in float64, then rounded
    for name in names:
        path = folder / f"{name}.obj"
        if not path.is_file():
            continue
        found.append(name)
        modes.append((_face_positions(path, head_vertices) - neutral).astype(np.float32))
    stack = np.stack(modes) if modes else np.zeros((0, FACE_VERTICES, 3), np.float32)
    return found, stack.astype(np.float32)


def import_facekit(facexmodel_dir: str | Path) -> dict[str, NDArray[Any]]:
    """Read ICT-FaceKit's `FaceXModel/` (or a clone's root) into the packed face arrays.

    Identity (`identity000.obj` .. `identity099.obj`) and expression files that are missing are
    left out (the name arrays list what was imported); the neutral mesh and the index file are
    required.
    """
    folder = facexmodel_folder(facexmodel_dir)
    neutral_path = folder / NEUTRAL_FILE
    index = _read_index(folder)
    head = load_obj_polygons(neutral_path)
    head_vertices = int(head.positions.shape[0])
    if head_vertices < FACE_VERTICES:
        raise file_error(
            neutral_path, f"has {head_vertices} vertices (the face area needs {FACE_VERTICES})"
        )
    neutral = head.positions[:FACE_VERTICES].copy()

    offsets = head.offsets
    inside = np.ones(head.sizes.size, bool)
    corner_in = head.indices < FACE_VERTICES
    face_of_corner = np.repeat(np.arange(head.sizes.size), head.sizes)
    inside[face_of_corner[~corner_in]] = False
    quad_rows = np.flatnonzero(inside & (head.sizes == 4))
    tri_rows = np.flatnonzero(inside & (head.sizes == 3))
    ngons = np.flatnonzero(inside & (head.sizes > 4))
    if ngons.size:
        raise file_error(
            neutral_path,
            f"face-area polygon with {int(head.sizes[ngons[0]])} vertices",
            int(head.lines[ngons[0]]),
        )
    quads = head.indices[offsets[quad_rows][:, None] + np.arange(4)].astype(np.int32)
    triangles_extra = head.indices[offsets[tri_rows][:, None] + np.arange(3)].astype(np.int32)
    triangles = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]], triangles_extra]).astype(
        np.int32
    )

    landmarks = np.asarray(index[LANDMARK_KEY], np.int32)
    if landmarks.size and (landmarks.min() < 0 or landmarks.max() >= FACE_VERTICES):
        raise file_error(folder / INDEX_FILE, "a landmark vertex lies outside the face area")

    identity_names, identity_modes = _modes(
        folder, [f"identity{i:03d}" for i in range(IDENTITY_COUNT)], neutral, head_vertices
    )
    expression_names, expression_modes = _modes(
        folder, list(index["expressions"]), neutral, head_vertices
    )
    return {
        "neutral": neutral.astype(np.float32),
        "quads": quads,
        "triangles_extra": triangles_extra,
        "triangles": triangles,
        "expression_names": np.array(expression_names, dtype=str),
        "expression_modes": expression_modes,
        "identity_names": np.array(identity_names, dtype=str),
        "identity_modes": identity_modes,
        "landmarks68": landmarks,
        "narrow_face_vertices": np.array(NARROW_FACE_VERTICES, np.int32),
    }


def save_packed(path: str | Path, arrays: dict[str, NDArray[Any]]) -> None:
    """Write the packed arrays as a compressed .npz, atomically (temp file, then rename)."""
    target = Path(path)
    missing = [k for k in ("neutral", "triangles") if k not in arrays]
    if missing:
        raise FaceretError(f"{target}: packed arrays lack {', '.join(missing)}")
    payload: dict[str, Any] = {k: np.asarray(v) for k, v in arrays.items()}
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **payload)
    write_bytes_atomic(target, buffer.getvalue())


def load_packed(npz_path: str | Path) -> dict[str, NDArray[Any]]:
    """Read a packed face .npz (such as shared `ict_face.npz`) into a dict of arrays."""
    path = Path(npz_path)
    try:
        loaded = np.load(io.BytesIO(read_regular(path)), allow_pickle=False)
    except OSError as e:
        raise file_error(path, f"cannot read the file ({e.strerror or e})") from None
    except Exception as e:  # not a zip/npy file (BadZipFile, ValueError, EOFError)
        raise file_error(path, f"not a valid .npz ({type(e).__name__}: {e})") from None
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise file_error(path, "a single .npy array, not an .npz of named arrays")
    try:
        with loaded as z:
            arrays = {k: z[k] for k in z.files}
    except Exception as e:
        raise file_error(path, f"not a valid .npz ({type(e).__name__}: {e})") from None
    for key in ("neutral", "triangles"):
        if key not in arrays:
            raise file_error(path, f"no '{key}' array (found {', '.join(sorted(arrays))})")
    neutral = arrays["neutral"]
    if neutral.ndim != 2 or neutral.shape[1] != 3:
        raise file_error(path, f"'neutral' must be (V, 3), got {neutral.shape}")
    return arrays


__all__ = [
    "FACE_VERTICES",
    "NARROW_FACE_VERTICES",
    "PACKED_KEYS",
    "facexmodel_folder",
    "import_facekit",
    "load_packed",
    "save_packed",
]
