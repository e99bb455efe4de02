"""Smooth scalar fields on the canonical face (u across, v from chin -1 to top +1) that the
surface, the blendshapes and the performances are built from."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .params import FaceParams

F64 = NDArray[np.float64]


def smoothstep(e0: float, e1: float, x: F64) -> F64:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def kernel(r2: F64) -> F64:
    """Compact smooth bump: (1 - r²)³ inside the unit ball, 0 outside."""
    return np.clip(1.0 - r2, 0.0, None) ** 3


def gauss(u: F64, v: F64, cu: float, cv: float, ru: float, rv: float) -> F64:
    return np.exp(-(((u - cu) / ru) ** 2) - ((v - cv) / rv) ** 2)


def bump(u: F64, v: F64, cu: float, cv: float, ru: float, rv: float) -> F64:
    return kernel(((u - cu) / ru) ** 2 + ((v - cv) / rv) ** 2)


def mouth_line(p: FaceParams, u: F64) -> F64:
    """The canonical v of the closed mouth at u (corners slightly down)."""
    return p.mouth_v - 0.015 * (np.asarray(u) / p.mouth_w) ** 2
