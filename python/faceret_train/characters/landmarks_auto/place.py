"""The placement (steps 1 and 5): the orientation chosen, the template registered, each landmark
snapped to the mesh, and the quality figures (`Placement`)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from ...core.errors import FaceretError
from ...core.landmarks import IBUG_COUNT, LandmarkFile
from ...core.mesh import Mesh
from .geometry import (
    F64,
    I64,
    all_orientations,
    axis_name,
    axis_rotation,
    boundary_mask,
    similarity,
    vertex_normals,
)
from .register import Cloud, Coarse, cloud, coarse_align, nicp, subsample
from .slits import slit_sides
from .surface import Surface, build_surface, select_part
from .template import Template

# ibug landmarks on an upper / lower lip or eyelid: snapped on their side of an open slit
UPPER = frozenset((37, 38, 43, 44, 49, 50, 51, 52, 53, 61, 62, 63))
LOWER = frozenset((40, 41, 46, 47, 55, 56, 57, 58, 59, 65, 66, 67))
# residual / face size and matched share past which the result is reported as poor
POOR_RESIDUAL = 0.03
POOR_MATCHED = 0.6
# how far the template bent away from its best similarity, / face size: faces (realistic,
# stylised, the demo masks) measured 0.02..0.07, a sphere 0.58, a face turned wrongly 0.14
POOR_BEND = 0.12


def snap_landmarks(deformed: F64, template: Template, target: Surface) -> tuple[I64, F64]:
    """Each deformed template landmark (in ibug order) to the nearest target vertex not taken
    whose normal agrees; a landmark of an upper lip or lid snaps to no vertex below an open
    slit of the target (`slit_sides`), a lower one to none above. `target` is in the
    template's frame (+Y up). Returns the target (welded) vertex indices and snap distances."""
    tnormals = vertex_normals(deformed, template.triangles)
    tree = cKDTree(target.positions)
    side = slit_sides(target)
    taken: set[int] = set()
    out = np.empty(IBUG_COUNT, np.int64)
    dist = np.empty(IBUG_COUNT)
    k = min(32, len(target.positions))
    for i, lm in enumerate(template.landmarks.tolist()):
        p = deformed[lm]
        want = 1.0 if i in UPPER else -1.0 if i in LOWER else 0.0
        d, js = tree.query(p, k=k)
        choice = None
        for dj, j in zip(np.atleast_1d(d).tolist(), np.atleast_1d(js).tolist(), strict=True):
            if j in taken or float(target.normals[j] @ tnormals[lm]) < 0.0:
                continue
            if want and side[j] == -want:
                continue
            choice = (j, dj)
            break
        if choice is None:  # no candidate passes: the nearest free vertex
            dd = np.linalg.norm(target.positions - p, axis=1)
            dd[list(taken)] = np.inf
            j = int(np.argmin(dd))
            choice = (j, float(dd[j]))
        taken.add(choice[0])
        out[i] = choice[0]
        dist[i] = choice[1]
    return out, dist


@dataclass
class Placement:
    """The 68 landmarks placed on a mesh (file vertex indices) and how well it went."""

    indices: I64
    residual: float  # registration mean residual / face size
    matched: float  # share of template vertices that found the mesh
    snap: float  # mean landmark snap distance / face size
    bend: float  # mean distance of the deformed template from its best similarity / face size
    face_size: float  # outer eye corners' distance on the mesh, in the mesh's unit
    rotation: F64  # file axes → faceret's (+Y up, +Z forward)
    orientation_note: str = ""
    seconds: dict[str, float] = field(default_factory=dict)
    deformed: F64 | None = None  # the deformed template in faceret's axes (for pictures)
    dropped_components: int = 0

    @property
    def poor(self) -> bool:
        return self.residual > POOR_RESIDUAL or self.matched < POOR_MATCHED or self.bend > POOR_BEND

    def summary(self) -> str:
        verdict = "POOR: check and correct them" if self.poor else "good"
        return (
            f"registration residual {100 * self.residual:.2f}% of the face size, "
            f"{100 * self.matched:.0f}% of the template matched, bent {100 * self.bend:.1f}% "
            f"from its best similarity, landmarks snapped {100 * self.snap:.2f}% away on "
            f"average: {verdict}"
        )


def bend_of(rest: F64, deformed: F64, face_size: float) -> float:
    """Mean distance of the deformed template from the similarity that best fits it to its
    rest shape, relative to the face size (in the deformed template's scale)."""
    s, r, t = similarity(rest, deformed, np.ones(len(rest)))
    fitted = s * rest @ r.T + t
    return float(np.linalg.norm(deformed - fitted, axis=1).mean()) / (s * face_size)


def _template_frame(template: Template) -> tuple[F64, F64, float]:
    p = template.positions
    lm = template.landmarks
    face = float(np.linalg.norm(p[lm[45]] - p[lm[36]]))
    return p, p[lm[30]], face


def _choose_orientation(
    tcloud: Cloud,
    nose: F64,
    face: float,
    surface: Surface,
    rotation: F64,
    fixed: bool,
    check: bool,
) -> tuple[F64, Surface, Coarse, str]:
    """The coarse fit in the given axes; with `check`, also in the other 23 axis-aligned
    turns: one that fits clearly better (truncated chamfer under 0.7×) is used when the axes
    were not `fixed` by the caller, and named in the note either way."""
    chosen = surface.rotated(rotation)
    coarse = coarse_align(tcloud, nose, face, chosen)
    if not check:
        return rotation, chosen, coarse, ""
    best_r, best_score = rotation, coarse.score
    for r in all_orientations():
        if not np.allclose(r, rotation):
            c = coarse_align(tcloud, nose, face, surface.rotated(r), thorough=False)
            if c.score < best_score:
                best_r, best_score = r, c.score
    if not best_score < 0.7 * coarse.score:
        return rotation, chosen, coarse, ""
    hint = f"--up={axis_name(best_r[1])} --forward={axis_name(best_r[2])}"
    if fixed:
        return rotation, chosen, coarse, f"warning: the face fits better with {hint}"
    trial = surface.rotated(best_r)
    c = coarse_align(tcloud, nose, face, trial)
    if not c.score < 0.7 * coarse.score:
        return rotation, chosen, coarse, ""
    note = f"note: the mesh is not +Y up, +Z forward; it fits as {hint} (used; --up/--forward)"
    return best_r, trial, c, note


def place_landmarks(
    mesh: Mesh,
    *,
    part: str | None = None,
    up: str | None = None,
    forward: str | None = None,
    template: Template | None = None,
    check_orientation: bool = True,
) -> Placement:
    """The 68 ibug landmarks on `mesh` (see the module docstring)."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    tpl = template if template is not None else Template.load()
    region = select_part(mesh, part)
    fixed = up is not None or forward is not None
    rotation = axis_rotation(up or "+y", forward or "+z")
    surface = build_surface(region.mesh.positions, region.mesh.triangles, region.to_full, np.eye(3))
    if len(surface.positions) < IBUG_COUNT:
        raise FaceretError(
            f"the face has {len(surface.positions)} vertices, fewer than the 68 landmarks"
        )
    tp, nose, tpl_face = _template_frame(tpl)
    tnormals = vertex_normals(tp, tpl.triangles)
    pick = subsample(len(tp), 600)
    tcloud = cloud(tp[pick], tnormals[pick])
    timings["prepare"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rotation, chosen, coarse, note = _choose_orientation(
        tcloud, nose, tpl_face, surface, rotation, fixed, check_orientation
    )
    timings["rigid"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    # the target in the template's frame: inverse of the similarity (template → target)
    s, r, t = coarse.scale, coarse.rotation, coarse.translation
    in_template = Surface(
        positions=((chosen.positions - t) @ r) / s,
        triangles=chosen.triangles,
        normals=chosen.normals @ r,
        boundary=chosen.boundary,
        to_file=chosen.to_file,
        rotation=chosen.rotation,
    )
    t_boundary = boundary_mask(tpl.triangles, len(tp))
    fit = nicp(tp, tpl.triangles, t_boundary, in_template, tpl_face)
    timings["nonrigid"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    welded, snap = snap_landmarks(fit.positions, tpl, in_template)
    indices = chosen.to_file[welded]
    timings["snap"] = time.perf_counter() - t0
    lm = chosen.positions[welded]
    face_size = float(np.linalg.norm(lm[45] - lm[36]))
    return Placement(
        indices=indices.astype(np.int64),
        residual=fit.residual,
        matched=fit.matched,
        snap=float(snap.mean()) / tpl_face,
        bend=bend_of(tp, fit.positions, tpl_face),
        face_size=face_size,
        rotation=rotation,
        orientation_note=note,
        seconds=timings,
        deformed=s * fit.positions @ r.T + t,
        dropped_components=surface.dropped_components,
    )


def landmark_file(placement: Placement) -> LandmarkFile:
    return LandmarkFile(indices=[int(i) for i in placement.indices])
