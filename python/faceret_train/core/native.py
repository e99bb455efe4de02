"""The one implementation of faceret's shared ground, from Python: the binding `faceret_py`
(crates/faceret-py, the Rust library built with maturin by scripts/setup.sh) and the
conversions between its dicts and this package's dataclasses.

The readers, landmarks, pooling tables and face parts in `faceret_train.core` are thin
adapters over it, so the trainer and the engine read every file and compute every table with
the same code. Errors of the library arrive as `faceret_py.FaceretError` and leave as this
package's `FaceretError`, with the library's message (it names the file and the problem).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import wraps
from typing import Any, ParamSpec, TypeVar

import numpy as np

from .errors import FaceretError
from .mesh import Animation, GltfSource, Mesh, Part

P = ParamSpec("P")
R = TypeVar("R")

try:
    import faceret_py as _lib
except ImportError:  # one line for the user, not a traceback of the first reader
    _lib = None

MISSING = (
    "the faceret library's Python binding (faceret_py) is not installed: run "
    "scripts/setup.sh, or `pip install ./crates/faceret-py` in this venv"
)


def library() -> Any:
    """The binding module; a `FaceretError` saying how to install it when it is missing."""
    if _lib is None:
        raise FaceretError(MISSING)
    return _lib


def limit(name: str, fallback: int) -> int:
    """One of the library's limits (`faceret_py.NAME`), so the trainer states the engine's;
    `fallback` only where the binding is missing (and every reader then says so)."""
    return int(getattr(_lib, name, fallback))


def translated(fn: Callable[P, R]) -> Callable[P, R]:
    """`fn` with the library's errors raised as `FaceretError` (same message, no chain)."""

    @wraps(fn)
    def call(*args: P.args, **kwargs: P.kwargs) -> R:
        lib = library()
        try:
            return fn(*args, **kwargs)
        except lib.FaceretError as e:
            raise FaceretError(str(e)) from None

    return call


def mesh_from_dict(d: dict[str, Any]) -> Mesh:
    """A `Mesh` from the binding's dict (arrays already in this package's dtypes)."""
    parts = [
        Part(
            name=p["name"],
            material=p["material"],
            first_triangle=p["first_triangle"],
            triangle_count=p["triangle_count"],
            gltf=None if p["gltf"] is None else _gltf_source(p["gltf"]),
        )
        for p in d["parts"]
    ]
    return Mesh(
        positions=d["positions"],
        triangles=d["triangles"],
        parts=parts,
        morph_names=list(d["morph_names"]),
        morph_deltas=d["morph_deltas"],
    )


def _gltf_source(g: dict[str, Any]) -> GltfSource:
    return GltfSource(
        node=g["node"],
        node_name=g["node_name"],
        mesh=g["mesh"],
        mesh_name=g["mesh_name"],
        primitive=g["primitive"],
        skin=g["skin"],
        first_vertex=g["first_vertex"],
        vertex_count=g["vertex_count"],
        transform=tuple(g["transform"]),
        targets=tuple(g["targets"]),
    )


def animation_from_dict(d: dict[str, Any]) -> Animation:
    """An `Animation` from the binding's dict: curves and weights, or vertex shapes."""
    return Animation(
        name=d["name"],
        fps=float(d["fps"]),
        curve_names=list(d["curve_names"]) if "curve_names" in d else None,
        weights=d.get("weights"),
        shapes=d.get("shapes"),
    )


def mesh_arg(mesh: Mesh) -> Mesh:
    """`mesh` with the C-ordered float32 / int64 arrays the binding reads (copied only when
    they are not already)."""
    return Mesh(
        positions=np.ascontiguousarray(mesh.positions, np.float32),
        triangles=np.ascontiguousarray(np.asarray(mesh.triangles, np.int64).reshape(-1, 3)),
        parts=mesh.parts,
        morph_names=mesh.morph_names,
        morph_deltas=np.ascontiguousarray(mesh.morph_deltas, np.float32),
    )


def points_arg(positions: Any) -> np.ndarray:
    """(N, 3) C-ordered float32 positions for the binding."""
    return np.ascontiguousarray(np.asarray(positions, np.float32).reshape(-1, 3))


def edges_arg(edges: Any) -> np.ndarray:
    """(E, 2) C-ordered int64 edges for the binding."""
    return np.ascontiguousarray(np.asarray(edges, np.int64).reshape(-1, 2))


__all__ = [
    "MISSING",
    "animation_from_dict",
    "edges_arg",
    "library",
    "limit",
    "mesh_arg",
    "mesh_from_dict",
    "points_arg",
    "translated",
]
