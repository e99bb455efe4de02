"""A mesh from any file faceret reads, by its suffix."""

from __future__ import annotations

from pathlib import Path

from .errors import file_error
from .fbx import glb_of_fbx
from .gltf import load_gltf
from .mesh import Mesh
from .obj import load_obj


def load_mesh(path: str | Path) -> Mesh:
    """A rest mesh from .glb/.gltf (with morph targets), .fbx (through Blender: `core/fbx.py`)
    or .obj."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".glb", ".gltf"):
        return load_gltf(p)[0]
    if suffix == ".fbx":
        return load_gltf(glb_of_fbx(p))[0]
    if suffix == ".obj":
        return load_obj(p)
    raise file_error(p, "unknown mesh type (expected .glb, .gltf, .fbx or .obj)")
