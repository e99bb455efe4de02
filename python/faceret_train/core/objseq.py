"""A folder of OBJ frames as one vertex animation, read by the faceret library
(`faceret::io::objseq` through `faceret_py`, the engine's reader).

Files ending in `.obj` (any case) are ordered naturally (`frame_2` before `frame_10`); every
frame must have the first frame's vertex count and triangles. The first frame is the mesh.
"""

from __future__ import annotations

from pathlib import Path

from .errors import file_error
from .mesh import Animation, Mesh
from .native import animation_from_dict, library, mesh_from_dict, translated


@translated
def load_obj_sequence(folder: str | Path, fps: float = 30.0) -> tuple[Mesh, Animation]:
    """Every OBJ frame in `folder`: the first frame's mesh and an (F, V, 3) animation."""
    root = Path(folder)
    mesh, animations = library().load_obj_sequence(root, float(fps))
    if mesh is None or len(animations) != 1:
        raise file_error(root, "no .obj frames in the folder")
    return mesh_from_dict(mesh), animation_from_dict(animations[0])


__all__ = ["load_obj_sequence"]
