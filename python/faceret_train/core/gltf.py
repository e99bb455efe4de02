"""glTF 2.0 files (.gltf with external or data-URI buffers, .glb), read by the faceret library
(`faceret::io::gltf` through `faceret_py`): the same reader as the engine's, so trainer and
engine take the same triangles, parts, morph targets and animations from a file and refuse
the same files.

What it reads (crates/faceret/src/io/gltf/mod.rs says it in full): the default scene's nodes
depth-first; every TRIANGLES primitive with POSITION placed by its node's world transform (a
skinned mesh by its bind pose); one `Part` per primitive (`meshName#primitiveIndex`, with its
`GltfSource`); morph targets' position deltas merged by name across meshes; meshopt
compression and KHR_mesh_quantization decoded; each animation with morph `weights` channels
sampled at `fps`. Every decoded value is charged to a budget, so a small file cannot claim
gigabytes.
"""

from __future__ import annotations

from pathlib import Path

from .errors import file_error
from .mesh import Animation, Mesh
from .native import animation_from_dict, library, mesh_from_dict, translated


@translated
def load_gltf(path: str | Path, fps: float = 30.0) -> tuple[Mesh, list[Animation]]:
    """A .gltf/.glb file's merged triangle mesh and its morph-weight animations.

    Every error, including a malformed or truncated file, is a `FaceretError` naming the file.
    """
    p = Path(path)
    mesh, animations = library().load_gltf(p, float(fps))
    if mesh is None:
        raise file_error(p, "the file holds no mesh")
    return mesh_from_dict(mesh), [animation_from_dict(a) for a in animations]


__all__ = ["load_gltf"]
