"""Makes FBX test files from a GLB of the project's own (`faceret-train make-avatar`) with
Blender, as FBX heads come from the tools that make them: shape keys renamed with a deformer
prefix (`blendShape1.jawOpen` as Maya writes them, `shapes.jawOpen`), in metres or in
centimetres, binary or ASCII.

    python tests/make_fbx.py AVATAR.glb OUT.fbx [--prefix blendShape1.] [--unit m|cm] [--ascii]

(a Python with `bpy`: scripts/setup.sh puts one in $FACERET_VENV-bpy).

- `--unit m`: FBX `UnitScaleFactor` 100 (a unit is a metre), the geometry in metres (Blender's
  "FBX All" scaling);
- `--unit cm`: `UnitScaleFactor` 1 (a unit is a centimetre) and the geometry in centimetres
  (object transforms baked into the meshes), as Maya, Unity and Face Cap files are.

Blender's exporter writes binary FBX only; `--ascii` writes the same node tree as FBX 7.4 ASCII
(the text form of the same records, read back by Blender's parser of the binary file), which
Blender's ufbx-based importer (`wm.fbx_import`) reads like the SDK's ASCII files.
"""

from __future__ import annotations

import argparse
import base64
import os
import sys
import tempfile


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("glb")
    p.add_argument("out")
    p.add_argument("--prefix", default="")
    p.add_argument("--unit", choices=["m", "cm"], default="m")
    p.add_argument("--ascii", action="store_true")
    args = p.parse_args()

    import bpy  # only in the Blender venv

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=args.glb)
    scene = bpy.context.scene
    # The glTF importer adds a sphere to draw bones with; it is not part of the avatar.
    bone_shapes = {
        b.custom_shape
        for o in scene.objects
        if o.type == "ARMATURE"
        for b in o.pose.bones
    }
    for o in list(scene.objects):
        if o in bone_shapes:
            bpy.data.objects.remove(o)
    for o in scene.objects:
        if o.type == "MESH" and o.data.shape_keys:
            for key in o.data.shape_keys.key_blocks[1:]:
                key.name = args.prefix + key.name
    options = {"add_leaf_bones": False, "bake_anim": False}
    if args.unit == "m":
        options["apply_scale_options"] = "FBX_SCALE_ALL"
    else:
        options["bake_space_transform"] = True
    binary = args.out
    if args.ascii:
        binary = tempfile.mkstemp(suffix=".fbx")[1]
    result = bpy.ops.export_scene.fbx(filepath=binary, **options)
    if "FINISHED" not in result:
        sys.exit(f"error: {args.out}: Blender's FBX exporter failed: {result}")
    if args.ascii:
        write_ascii(binary, args.out)
        os.unlink(binary)


def write_ascii(binary: str, out: str) -> None:
    """The binary FBX's node tree as FBX 7.4 ASCII text."""
    import addon_utils  # Blender's

    addon_utils.enable("io_scene_fbx")
    from io_scene_fbx import parse_fbx  # Blender's FBX add-on

    root, version = parse_fbx.parse(binary)
    lines = [f"; FBX {version // 1000}.{version % 1000 // 100}.0 project file", ""]
    for elem in root.elems:
        if elem.id not in (b"FileId", b"CreationTime", b"Creator"):
            write_elem(elem, 0, lines)
    with open(out, "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")


def write_elem(elem, depth: int, lines: list[str]) -> None:
    tab = "\t" * depth
    name = elem.id.decode()
    props = list(zip(elem.props, elem.props_type, strict=True))
    arrays = [(v, t) for v, t in props if chr(t) in "ilfdbc"]
    if arrays:
        # An array record: `Name: *N { a: v,v,... }`.
        ((values, _kind),) = arrays
        lines.append(f"{tab}{name}: *{len(values)} {{")
        lines.append(f"{tab}\ta: " + ",".join(number(v) for v in values))
        lines.append(f"{tab}}}")
        return
    text = ", ".join(value(v, t) for v, t in props)
    if elem.elems or not props:
        lines.append(f"{tab}{name}: {text} {{")
        for child in elem.elems:
            write_elem(child, depth + 1, lines)
        lines.append(f"{tab}}}")
    else:
        lines.append(f"{tab}{name}: {text}")


def value(v, kind: int) -> str:
    k = chr(kind)
    if k == "S":
        s = v.decode("utf-8", "replace")
        if "\x00\x01" in s:
            # Binary names are "Name\0\1Class"; ASCII ones "Class::Name".
            object_name, object_class = s.split("\x00\x01", 1)
            s = f"{object_class}::{object_name}"
        return '"' + s.replace('"', "&quot;") + '"'
    if k == "R":
        return '"' + base64.b64encode(v).decode() + '"'
    if k == "C":
        return "T" if v in (b"T", b"\x01", 1, True) else "F"
    if k == "B":
        return "1" if v else "0"
    return number(v)


def number(v) -> str:
    if isinstance(v, float):
        return repr(v)
    return str(int(v))


if __name__ == "__main__":
    main()
