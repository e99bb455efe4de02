"""The 88 landmarks: 68 ibug points from a landmark file plus 20 derived by fixed geometric
rules (mirrors crates/faceret/src/landmarks.rs exactly; tests/vectors/ prove it)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .atomic import write_text_atomic
from .errors import FaceretError, file_error
from .jsonfile import read_json

IBUG_COUNT = 68
EXTRA_COUNT = 20
LANDMARK_COUNT = IBUG_COUNT + EXTRA_COUNT
SCHEME_IBUG68 = "ibug68"

# (name, [(ibug index, weight)]): target = Σ weight · p[ibug index], summed in order in f64,
# snapped to the nearest vertex that is not yet a landmark. "right" is the subject's right.
EXTRA_RULES: list[tuple[str, list[tuple[int, float]]]] = [
    ("forehead_centre", [(21, 0.65), (22, 0.65), (8, -0.3)]),
    ("forehead_right", [(19, 1.0), (21, 0.15), (22, 0.15), (8, -0.3)]),
    ("forehead_left", [(24, 1.0), (21, 0.15), (22, 0.15), (8, -0.3)]),
    ("temple_right", [(17, 1.25), (21, -0.2), (22, 0.05), (8, -0.1)]),
    ("temple_left", [(26, 1.25), (22, -0.2), (21, 0.05), (8, -0.1)]),
    ("glabella", [(21, 0.4), (22, 0.4), (27, 0.2)]),
    ("cheekbone_right", [(1, 0.5), (36, 0.5)]),
    ("cheekbone_left", [(15, 0.5), (45, 0.5)]),
    ("cheek_right", [(2, 0.5), (31, 0.25), (48, 0.25)]),
    ("cheek_left", [(14, 0.5), (35, 0.25), (54, 0.25)]),
    ("under_eye_right", [(41, 1.6), (37, -0.6)]),
    ("under_eye_left", [(46, 1.6), (44, -0.6)]),
    ("nose_side_right", [(31, 1.5), (33, -0.5)]),
    ("nose_side_left", [(35, 1.5), (33, -0.5)]),
    ("nasolabial_right", [(31, 0.5), (48, 0.5)]),
    ("nasolabial_left", [(35, 0.5), (54, 0.5)]),
    ("philtrum", [(33, 0.5), (51, 0.5)]),
    ("jowl_right", [(4, 0.5), (48, 0.5)]),
    ("jowl_left", [(12, 0.5), (54, 0.5)]),
    ("chin", [(8, 0.5), (57, 0.5)]),
]

LANDMARK_NAMES: list[str] = [f"ibug{i}" for i in range(IBUG_COUNT)] + [n for n, _ in EXTRA_RULES]


@dataclass
class LandmarkFile:
    """`{"scheme": "ibug68", "indices": [68 vertex indices], "extra": [20]?}`."""

    indices: list[int]
    extra: list[int] | None = None
    scheme: str = SCHEME_IBUG68

    @staticmethod
    def load(path: str | Path) -> LandmarkFile:
        """Read and check a landmark file as strictly as the Rust reader (`LandmarkFile::parse`
        in landmarks.rs): an object with a string `scheme` "ibug68", `indices` a list of
        integers, `extra` absent, null or a list of integers; other keys are ignored."""
        return LandmarkFile.parse(read_json(path, "a landmark file"), path)

    @staticmethod
    def parse(data: object, path: str | Path) -> LandmarkFile:
        """A landmark file from its parsed JSON; `path` names it in errors."""
        if not isinstance(data, dict):
            raise file_error(path, "not a landmark file: the top level is not an object")
        for key in ("scheme", "indices"):
            if key not in data:
                raise file_error(path, f"not a landmark file: no '{key}'")
        scheme = data["scheme"]
        if not isinstance(scheme, str):
            raise file_error(path, "not a landmark file: 'scheme' must be a string")
        extra = data.get("extra")  # null is absent, as in Rust's Option
        for field, values in (("indices", data["indices"]), ("extra", extra)):
            if (values is not None or field == "indices") and not (
                isinstance(values, list) and all(_is_i64(v) for v in values)
            ):
                raise file_error(path, f"'{field}' must be a list of vertex indices")
        if scheme != SCHEME_IBUG68:
            raise file_error(path, f"unknown scheme '{scheme}' (expected 'ibug68')")
        return LandmarkFile(indices=list(data["indices"]), extra=extra)

    def save(self, path: str | Path) -> None:
        data: dict[str, object] = {"scheme": self.scheme, "indices": self.indices}
        if self.extra is not None:
            data["extra"] = self.extra
        write_text_atomic(Path(path), json.dumps(data, indent=2) + "\n")

    def landmarks88(self, positions: NDArray[np.float32], context: str) -> NDArray[np.int64]:
        """The file's 68 then its `extra` 20 or, without them, the derived ones."""
        n = int(positions.shape[0])
        base = _checked(self.indices, IBUG_COUNT, "indices", n, context)
        if self.extra is not None:
            extra = _checked(self.extra, EXTRA_COUNT, "extra", n, context)
        else:
            extra = derive_extra(positions, base)
        everything = np.concatenate([base, extra])
        _check_distinct(everything, context)
        return everything


def _is_i64(v: object) -> bool:
    """A JSON integer Rust reads as i64 (not a boolean, not a float like 3.0)."""
    return type(v) is int and -(2**63) <= v < 2**63


def _checked(raw: list[int], expected: int, field: str, n: int, context: str) -> NDArray[np.int64]:
    if len(raw) != expected:
        raise FaceretError(f"{context}: '{field}' has {len(raw)} landmarks, expected {expected}")
    for i, v in enumerate(raw):
        if v < 0 or v >= n:
            raise FaceretError(
                f"{context}: '{field}'[{i}] = {v} is not a vertex of the mesh ({n} vertices)"
            )
    return np.asarray(raw, np.int64)


def _check_distinct(indices: NDArray[np.int64], context: str) -> None:
    seen: dict[int, int] = {}
    for i, v in enumerate(indices.tolist()):
        if v in seen:
            raise FaceretError(f"{context}: landmarks {seen[v]} and {i} are the same vertex {v}")
        seen[v] = i


def rule_target(
    positions: NDArray[np.float32], ibug: NDArray[np.int64], rule_index: int
) -> list[float]:
    """Σ weight · position, term by term in f64 (Python floats), as the Rust side does."""
    acc = [0.0, 0.0, 0.0]
    for landmark, weight in EXTRA_RULES[rule_index][1]:
        p = positions[int(ibug[landmark])]
        for c in range(3):
            acc[c] += weight * float(p[c])
    return acc


def squared_distances(
    positions: NDArray[np.float32], point: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(V,) squared distances in f64, summed x, y, z in that order (no fused multiply-add)."""
    p = positions.astype(np.float64)
    dx = p[:, 0] - point[0]
    dy = p[:, 1] - point[1]
    dz = p[:, 2] - point[2]
    return dx * dx + dy * dy + dz * dz


def derive_extra(positions: NDArray[np.float32], ibug: NDArray[np.int64]) -> NDArray[np.int64]:
    """The 20 extra landmarks from the 68 ibug landmark vertices."""
    if len(ibug) != IBUG_COUNT:
        raise FaceretError(f"landmarks: {len(ibug)} ibug landmarks, expected {IBUG_COUNT}")
    taken = np.zeros(positions.shape[0], bool)
    taken[np.asarray(ibug)] = True
    extra: list[int] = []
    for r, (name, _) in enumerate(EXTRA_RULES):
        d = squared_distances(positions, np.asarray(rule_target(positions, ibug, r)))
        d[taken] = np.inf
        if not np.isfinite(d).any():
            raise FaceretError(f"landmarks: no free vertex left for landmark '{name}'")
        v = int(np.argmin(d))  # first minimum: the lowest index wins ties
        taken[v] = True
        extra.append(v)
    return np.asarray(extra, np.int64)
