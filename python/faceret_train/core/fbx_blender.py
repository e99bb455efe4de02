"""FBX → GLB through Blender, the converter both faceret readers run (`core/fbx.py`, and
`crates/faceret/src/io/fbx.rs`, which embeds this file) with a Python that imports `bpy`:

    python fbx_blender.py IN.fbx OUT.glb

It runs in Blender's Python, not faceret's: it imports nothing of faceret_train, only `bpy`.

Blender's FBX importer (`wm.fbx_import`, built on the ufbx library: binary and ASCII FBX 6.x-7.x)
reads the file into an empty scene, converting its units to metres by its `UnitScaleFactor`
(a centimetre file comes in under a 0.01 scale) and its axes to Blender's; Blender's glTF
exporter writes every mesh with its shape keys as named morph targets (`extras.targetNames`),
its materials, textures, armature and skin, and its animations (shape-key curves become weight
animations). The same file and Blender version give the same bytes.

Vertices: the exporter keeps each mesh's FBX vertices (control points) in their order and
repeats a vertex, next to itself, once for each further UV or normal it has (a UV seam, a hard
edge), so the GLB can have more vertices than the FBX. Landmark indices refer to the GLB's.

On failure it prints one line `error: IN: PROBLEM` on stderr and exits with status 2.
"""

from __future__ import annotations

import sys


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: fbx_blender.py IN.fbx OUT.glb", file=sys.stderr)
        return 2
    source, out = argv
    try:
        convert(source, out)
    except ConversionError as e:
        print(f"error: {source}: {e}", file=sys.stderr)
        return 2
    return 0


class ConversionError(Exception):
    """Blender could not read the file, or found nothing faceret could use in it."""


def convert(source: str, out: str) -> None:
    import bpy  # noqa: PLC0415 - only in Blender's Python

    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        result = bpy.ops.wm.fbx_import(filepath=source)
    except RuntimeError as e:
        raise ConversionError(f"Blender's FBX importer refused it ({one_line(e)})") from None
    if "FINISHED" not in result:
        raise ConversionError(f"Blender's FBX importer did not read it ({sorted(result)})")
    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    if not meshes:
        raise ConversionError("the FBX file holds no mesh")
    try:
        result = bpy.ops.export_scene.gltf(
            filepath=out,
            export_format="GLB",
            export_yup=True,
            export_apply=False,  # applying modifiers would drop the shape keys
            export_morph=True,
            export_morph_normal=True,
            export_animations=True,
            export_skins=True,
            export_extras=False,
            will_save_settings=False,
        )
    except RuntimeError as e:
        raise ConversionError(f"Blender's glTF exporter failed ({one_line(e)})") from None
    if "FINISHED" not in result:
        raise ConversionError(f"Blender's glTF exporter did not finish ({sorted(result)})")


def one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= 300 else text[:300] + "..."


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
