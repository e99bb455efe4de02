"""The length unit of a face mesh: declared, or read off the face's size (never assumed).

glTF says metres, but faceret's own ICT-FaceKit and demo characters are in centimetres (as
ICT-FaceKit is) and OBJ files carry no unit at all, so a file's convention is not evidence.
The face is: the distance from the brow middle (between ibug 21 and 22) to the chin (ibug 8)
is 8–14 cm on people and stays within 3–40 cm on stylised characters, so that length read in
the file's units says which unit it is (< 1: metres; 1–60: centimetres; more: millimetres).
A bundle stores the unit its fit used (`faceret.json` "units"); `--units` overrides both.
The size and the rule are the library's (`faceret::output::units`, through `faceret_py`), so
`fit` and `faceret run` read the same unit off a face.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .errors import FaceretError
from .native import library, points_arg, translated

MM_PER_UNIT = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


@translated
def face_height(positions: NDArray[np.floating], landmarks: NDArray[np.integer]) -> float:
    """Brow middle to chin, in the mesh's units (landmarks: the 68 ibug or all 88)."""
    height: float = library().face_height(
        points_arg(positions), [int(i) for i in np.ravel(landmarks)]
    )
    return height


@translated
def units_from_size(height: float) -> str:
    """The unit in which a face `height` units tall is a plausible face."""
    unit: str = library().units_from_height(float(height))
    return unit


def infer_units(positions: NDArray[np.floating], landmarks: NDArray[np.integer]) -> str:
    return units_from_size(face_height(positions, landmarks))


def check_units(units: str) -> str:
    if units not in MM_PER_UNIT:
        raise FaceretError(f"unknown units '{units}' (known: {', '.join(MM_PER_UNIT)})")
    return units


__all__ = ["MM_PER_UNIT", "check_units", "face_height", "infer_units", "units_from_size"]
