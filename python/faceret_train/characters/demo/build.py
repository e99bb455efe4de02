"""A demo character built: its triangulation cut at the mouth, the surface, the blendshapes
and the snapped landmarks."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...core.mesh import Mesh
from .blendshapes import blendshape_deltas
from .fields import F64
from .geometry import (
    DemoCharacter,
    cut_slit,
    grid_mesh,
    jaw_weight,
    lip_sign_of,
    mouth_path,
    ring_mesh,
    surface,
)
from .landmarks import snap_landmarks
from .params import BLENDSHAPES, REST_LIP_GAP, FaceParams


def build_character(p: FaceParams) -> DemoCharacter:
    """A (`SOURCE`) on a regular grid, B (`TARGET`) on a jittered ring triangulation."""
    if p.name == "A":
        uv, tri = grid_mesh(47, 70)
    else:
        uv, tri = ring_mesh(31, 0.0272, p.half_width / p.half_height, (0.0, -0.08), p.seed)
    return character_on(p, uv, tri)


def character_on(p: FaceParams, uv: F64, tri: NDArray[np.int64]) -> DemoCharacter:
    """The character of shape `p` on the canonical triangulation (`uv`, `tri`)."""
    path = mouth_path(p, uv, tri)
    n_before = len(uv)
    uv, tri, side = cut_slit(uv, tri, path)
    slit = np.stack([np.asarray(path[1:-1]), n_before + np.arange(len(path) - 2)], axis=1)
    lip_sign = lip_sign_of(p, uv, tri, side)
    rest = surface(p, uv[:, 0], uv[:, 1])
    # lips lightly parted at rest, so no two vertices (and no two landmarks) coincide
    rest[:, 1] -= REST_LIP_GAP * p.s_h * jaw_weight(p, uv, lip_sign)
    ch = DemoCharacter(p, uv, side, lip_sign, slit, Mesh(rest.astype(np.float32), tri))
    deltas = blendshape_deltas(ch)
    ch.mesh.morph_names = list(BLENDSHAPES)
    ch.mesh.morph_deltas = deltas
    ch.landmarks = snap_landmarks(ch)
    ch.mesh.validate(f"demo character {p.name}")
    return ch
