"""`faceret-train landmarks-eval`: how far the automatic landmarks are from the true ones.

Faces the template was not made from: faceret's procedural demo pair (another face design
entirely), the demo at metre scale and turned Z-up, and — with the ICT-FaceKit model in
../shared — ICT characters of other identities, stylised, re-meshed to other vertex counts,
the full face area, a closed-mouth variant, a metre-scale copy and the original full head OBJ
(every part: eyes, teeth, lashes, mouth socket). Prints mean and max distance in mm per face
(all 68, and the inner 51 without the jaw line, whose definition differs most between designs)
and the time each placement took; `--json` writes the table, `--pictures DIR` one picture per
face (automatic blue, true green).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.landmarks import LandmarkFile
from ..core.load import load_mesh
from ..core.mesh import Mesh
from ..core.obj import load_obj
from ..core.paths import DEMO_DIR
from .ict import CharacterSpec, build_character
from .ict_import import load_packed
from .landmarks_auto import place_landmarks
from .remesh import boundary_edges, boundary_loops, decimate, nearest_distinct


@dataclass
class Face:
    name: str
    mesh: Mesh
    truth: NDArray[np.int64]  # (68,) true ibug vertex indices
    mm_per_unit: float
    part: str | None = None
    up: str | None = None
    forward: str | None = None


def turned_z_up(mesh: Mesh, offset: tuple[float, float, float]) -> Mesh:
    """The mesh as a Z-up, −Y-forward tool (Blender) exports it, moved by `offset`."""
    p = mesh.positions.astype(np.float64)
    turned = np.stack([p[:, 0], -p[:, 2], p[:, 1]], axis=1) + np.asarray(offset)
    return Mesh(positions=turned.astype(np.float32), triangles=mesh.triangles, parts=mesh.parts)


def scaled(mesh: Mesh, factor: float) -> Mesh:
    return Mesh(
        positions=(mesh.positions * np.float32(factor)).astype(np.float32),
        triangles=mesh.triangles,
        parts=mesh.parts,
    )


def capped(mesh: Mesh, loop: list[int]) -> Mesh:
    """The mesh with a boundary loop closed by a fan around its centroid: lips touching as one
    connected surface."""
    p = mesh.positions.astype(np.float64)
    centre = p[loop].mean(axis=0)
    edges = boundary_edges(mesh.triangles, mesh.vertex_count)
    on_loop = np.isin(edges, loop).all(axis=1)
    c = mesh.vertex_count
    fan = np.stack([edges[on_loop, 1], edges[on_loop, 0], np.full(int(on_loop.sum()), c)], 1)
    return Mesh(
        positions=np.concatenate([p, centre[None]]).astype(np.float32),
        triangles=np.concatenate([mesh.triangles, fan]).astype(np.int64),
    )


def demo_faces() -> Iterator[Face]:
    for key, name in (("source", "demo A (grid)"), ("target", "demo B (rings)")):
        rig = DEMO_DIR / f"{key}_rig.glb"
        truth = np.asarray(LandmarkFile.load(DEMO_DIR / f"{key}_landmarks.json").indices, np.int64)
        mesh = load_mesh(rig)
        yield Face(name, mesh, truth, 10.0)
        if key == "target":
            yield Face("demo B ×0.01 (metres)", scaled(mesh, 0.01), truth, 1000.0)
        else:
            yield Face("demo A Z-up, moved", turned_z_up(mesh, (30.0, -5.0, 120.0)), truth, 10.0)


def _ict_face(
    arrays: dict[str, Any],
    name: str,
    seed: int,
    *,
    area: str = "narrow",
    stylise: tuple[tuple[str, float], ...] = (),
    vertices: int | None = None,
    remesh_seed: int | None = None,
) -> tuple[str, Mesh, NDArray[np.int64]]:
    """An ICT character's rest mesh and its true landmarks. A re-mesh (over the rest shape only:
    quicker than make-ict, which also weighs the 53 expressions) does not keep the landmark
    vertices, as an artist's mesh would not have them: the truth is then the vertex nearest to
    each landmark (make-ict keeps them, which would favour snapping onto them)."""
    ch = build_character(arrays, CharacterSpec(identity_seed=seed, area=area, stylise=stylise))
    mesh, truth = ch.mesh, ch.landmarks
    if vertices is not None:
        rest = mesh.positions.astype(np.float64)
        dec = decimate(rest, mesh.triangles, vertices, seed=remesh_seed)
        mesh = Mesh(positions=mesh.positions[dec.kept], triangles=dec.triangles)
        truth = nearest_distinct(rest[truth], rest[dec.kept])
    return name, Mesh(positions=mesh.positions, triangles=mesh.triangles), truth


STRONG_STYLE = (("wide-mouth", 0.5), ("big-eyes", 0.4), ("long-chin", 0.5))


def ict_faces(npz: Path) -> Iterator[Face]:
    arrays = load_packed(npz)
    specs: list[tuple[str, dict[str, Any]]] = [
        ("ICT id 3, 2500 v", {"seed": 3, "vertices": 2500, "remesh_seed": 5}),
        (
            "ICT id 4, strong stylise, 3000 v",
            {"seed": 4, "stylise": STRONG_STYLE, "vertices": 3000, "remesh_seed": 5},
        ),
        (
            "ICT id 5, full area, 4000 v",
            {"seed": 5, "area": "full", "vertices": 4000, "remesh_seed": 7},
        ),
        ("ICT id 6, native 6706 v", {"seed": 6}),
        (
            "ICT id 8, stylise, 2000 v",
            {
                "seed": 8,
                "stylise": (("wide-mouth", 0.3), ("big-eyes", 0.3), ("long-chin", 0.3)),
                "vertices": 2000,
                "remesh_seed": 2,
            },
        ),
    ]
    for label, kw in specs:
        name, mesh, truth = _ict_face(arrays, label, **kw)
        yield Face(name, mesh, truth, 10.0)
    name, mesh, truth = _ict_face(arrays, "", 7, vertices=2500, remesh_seed=5)
    yield Face("ICT id 7, 2500 v, ×0.01 (metres)", scaled(mesh, 0.01), truth, 1000.0)
    loops = boundary_loops(mesh.triangles, mesh.vertex_count)
    mouth = min(loops[1:], key=lambda loop: float(mesh.positions[loop, 1].mean()))
    yield Face("ICT id 7, 2500 v, mouth closed", capped(mesh, mouth), truth, 10.0)
    head = npz.parent / "obj" / "identity000.obj"
    if head.is_file():
        full = load_obj(head)
        truth = np.asarray(arrays["landmarks68"], np.int64)
        yield Face("ICT identity000 full head OBJ, all parts", full, truth, 10.0)
        # its own face part: ICT's topology, which holds the template's vertices
        yield Face("ICT identity000 head OBJ, --part M_Face", full, truth, 10.0, part="M_Face")


def evaluate_face(face: Face) -> dict[str, Any]:
    t0 = time.perf_counter()
    placement = place_landmarks(face.mesh, part=face.part, up=face.up, forward=face.forward)
    seconds = time.perf_counter() - t0
    p = face.mesh.positions.astype(np.float64)
    err = np.linalg.norm(p[placement.indices] - p[face.truth], axis=1) * face.mm_per_unit
    return {
        "face": face.name,
        "vertices": face.mesh.vertex_count,
        "mean_mm": float(err.mean()),
        "max_mm": float(err.max()),
        "inner_mean_mm": float(err[17:].mean()),
        "inner_max_mm": float(err[17:].max()),
        "residual": placement.residual,
        "matched": placement.matched,
        "bend": placement.bend,
        "poor": placement.poor,
        "seconds": seconds,
        "orientation": placement.orientation_note,
        "errors_mm": err.round(3).tolist(),
        "_placement": placement,
    }


__all__ = ["Face", "capped", "demo_faces", "evaluate_face", "ict_faces"]
