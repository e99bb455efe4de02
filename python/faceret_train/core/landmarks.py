"""The 88 landmarks: 68 ibug points from a landmark file plus 20 derived by fixed geometric
rules, computed by the faceret library (`faceret::landmarks` through `faceret_py`), so the
trainer's landmarks are the engine's by construction.

Landmark files are read and checked by the library too; writing one stays here (the trainer's
`landmarks` command and the bundle export write them with its atomic writer).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .atomic import write_text_atomic
from .native import library, points_arg, translated

IBUG_COUNT = 68
EXTRA_COUNT = 20
LANDMARK_COUNT = IBUG_COUNT + EXTRA_COUNT
SCHEME_IBUG68 = "ibug68"


def _extra_rules() -> list[tuple[str, list[tuple[int, float]]]]:
    """The library's rules, or none without the binding (each reader then says it is missing)."""
    try:
        return [(name, list(terms)) for name, terms in library().extra_rules()]
    except Exception:  # the binding is missing: reported by the first call that needs it
        return []


# (name, [(ibug index, weight)]): target = Σ weight · p[ibug index], summed in order in f64,
# snapped to the nearest vertex that is not yet a landmark. "right" is the subject's right.
EXTRA_RULES: list[tuple[str, list[tuple[int, float]]]] = _extra_rules()

LANDMARK_NAMES: list[str] = [f"ibug{i}" for i in range(IBUG_COUNT)] + [n for n, _ in EXTRA_RULES]


@dataclass
class LandmarkFile:
    """`{"scheme": "ibug68", "indices": [68 vertex indices], "extra": [20]?}`."""

    indices: list[int]
    extra: list[int] | None = None
    scheme: str = SCHEME_IBUG68

    @staticmethod
    @translated
    def load(path: str | Path) -> LandmarkFile:
        """Read and check a landmark file (`LandmarkFile::load` in landmarks.rs): an object
        with a string `scheme` "ibug68", `indices` a list of integers, `extra` absent, null or
        a list of integers; other keys are ignored."""
        scheme, indices, extra = library().load_landmark_file(Path(path))
        return LandmarkFile(indices=list(indices), extra=extra, scheme=scheme)

    def save(self, path: str | Path) -> None:
        data: dict[str, object] = {"scheme": self.scheme, "indices": self.indices}
        if self.extra is not None:
            data["extra"] = self.extra
        write_text_atomic(Path(path), json.dumps(data, indent=2) + "\n")

    @translated
    def landmarks88(self, positions: NDArray[np.float32], context: str) -> NDArray[np.int64]:
        """The file's 68 then its `extra` 20 or, without them, the derived ones; each checked
        (a vertex of the mesh, all distinct), errors naming `context`."""
        return library().landmarks88(
            [int(i) for i in self.indices],
            None if self.extra is None else [int(i) for i in self.extra],
            points_arg(positions),
            context,
        )


@translated
def derive_extra(positions: NDArray[np.float32], ibug: NDArray[np.int64]) -> NDArray[np.int64]:
    """The 20 extra landmarks from the 68 ibug landmark vertices."""
    return library().derive_extra(points_arg(positions), [int(i) for i in ibug])
