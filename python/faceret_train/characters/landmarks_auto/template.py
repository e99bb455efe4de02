"""The landmark template: a small face with known landmarks (`templates/ict_face_template.npz`, the
ICT-FaceKit neutral's narrow face decimated, `make_template`)."""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...core.atomic import write_bytes_atomic
from ...core.errors import FaceretError
from ...core.files import read_regular
from ...core.landmarks import IBUG_COUNT
from ..ict_import import load_packed
from ..remesh import decimate
from .geometry import F64, I64

TEMPLATE_DIR = Path(__file__).resolve().parents[1] / "templates"
DEFAULT_TEMPLATE = TEMPLATE_DIR / "ict_face_template.npz"
TEMPLATE_VERTICES = 1500


def _check_template(p: Path, positions: F64, triangles: I64, landmarks: I64) -> None:
    """A template the placement can use: finite (V, 3) positions of some extent, (T, 3)
    triangles and 68 landmarks that are vertices of it; one-line errors naming the file."""
    if positions.ndim != 2 or positions.shape[1:] != (3,) or len(positions) < IBUG_COUNT:
        raise FaceretError(f"{p}: 'positions' must be at least {IBUG_COUNT} (x, y, z) rows")
    if not np.isfinite(positions).all():
        raise FaceretError(f"{p}: 'positions' holds a NaN or infinite coordinate")
    if np.ptp(positions, axis=0).min() <= 0:
        raise FaceretError(f"{p}: the template is flat or a point (no extent along an axis)")
    n = len(positions)
    if triangles.ndim != 2 or triangles.shape[1:] != (3,) or len(triangles) == 0:
        raise FaceretError(f"{p}: 'triangles' must be (T, 3) vertex indices")
    if triangles.min() < 0 or triangles.max() >= n:
        raise FaceretError(f"{p}: 'triangles' refers past its {n} vertices")
    if landmarks.shape != (IBUG_COUNT,) or landmarks.min() < 0 or landmarks.max() >= n:
        raise FaceretError(f"{p}: 'landmarks68' must be 68 vertex indices")
    if len(np.unique(landmarks)) != IBUG_COUNT:
        raise FaceretError(f"{p}: 'landmarks68' names a vertex twice")


@dataclass
class Template:
    """A face with known landmarks: positions (any unit), triangles, 68 ibug vertex indices."""

    positions: F64
    triangles: I64
    landmarks: I64
    source: str = ""

    @staticmethod
    def load(path: str | Path = DEFAULT_TEMPLATE) -> Template:
        p = Path(path)
        data = read_regular(p)  # a FIFO or /dev/zero would block or never end
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                positions = np.asarray(z["positions"], np.float64)
                triangles = np.asarray(z["triangles"], np.int64)
                landmarks = np.asarray(z["landmarks68"], np.int64)
                source = str(z["source"]) if "source" in z.files else ""
        except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as e:
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise FaceretError(f"{p}: not a landmark template ({first})") from None
        _check_template(p, positions, triangles, landmarks)
        return Template(positions, triangles, landmarks, source)

    def save(self, path: str | Path, kept: I64 | None = None) -> None:
        arrays: dict[str, Any] = {
            "positions": self.positions.astype(np.float32),
            "triangles": self.triangles.astype(np.int32),
            "landmarks68": self.landmarks.astype(np.int32),
            "source": np.array(self.source),
        }
        if kept is not None:
            arrays["source_vertices"] = kept.astype(np.int32)
        write_bytes_atomic(Path(path), _npz_bytes(arrays))


def _npz_bytes(arrays: dict[str, Any]) -> bytes:
    """A compressed .npz with fixed time stamps: the same arrays give the same bytes."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        for name, value in arrays.items():
            member = io.BytesIO()
            np.lib.format.write_array(member, np.asarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(info, member.getvalue())
    return buffer.getvalue()


def make_template(npz: str | Path, vertices: int = TEMPLATE_VERTICES) -> tuple[Template, I64]:
    """The ICT-FaceKit neutral's narrow face area decimated to `vertices` (slits kept open,
    landmarks kept), and the ICT vertex index of each template vertex."""
    arrays = load_packed(npz)
    if "landmarks68" not in arrays:
        raise FaceretError(f"{npz}: no 'landmarks68' (not an ICT face npz?)")
    n = int(arrays.get("narrow_face_vertices", 6706))
    tris = np.asarray(arrays["triangles"], np.int64)
    tris = tris[(tris < n).all(axis=1)]
    rest = np.asarray(arrays["neutral"][:n], np.float64)
    landmarks = np.asarray(arrays["landmarks68"], np.int64)
    dec = decimate(rest, tris, vertices, protected=landmarks)
    new_index = np.full(n, -1, np.int64)
    new_index[dec.kept] = np.arange(dec.kept.size)
    template = Template(
        positions=rest[dec.kept],
        triangles=dec.triangles,
        landmarks=new_index[landmarks],
        source=f"ICT-FaceKit generic neutral, narrow face ({n} vertices) decimated to "
        f"{dec.vertex_count} by faceret_train.characters.remesh.decimate, landmarks kept",
    )
    return template, dec.kept
