"""Imports a .glb into Blender (the `bpy` module from PyPI) the way a user does (File > Import >
glTF, default options), plays one of its animations and prints what Blender evaluates at the
given times, as JSON (the same layout as tests/three_check.mjs):

    {"blender": "5.0.1", "fps": 30, "clip": "...",
     "samples": [{"time": t, "frame": f, "meshes": {MESH: {
         "weights": {shape key: value, ...},
         "positions": [[x, y, z], ...]}}]}          (with --positions MESH)

Positions are the evaluated mesh (shape keys, then the armature) in world space, turned back from
Blender's Z-up to glTF's Y-up: glTF (x, y, z) = Blender (x, z, -y). MESH is the glTF mesh's name
(the importer names mesh data after it). The scene runs at --fps, so the key at t seconds sits
on frame t·fps (the importer's mapping). Only --clip plays (default: the first the importer
made): it becomes the active action of every datablock it animates, and every other animation
(an avatar's idle loop on its armature, say) is stopped, as three_check.mjs plays one clip.

Usage: python tests/blender_check.py FILE.glb --times 0,1 --fps 30 [--clip NAME] [--positions MESH]
(a Python with `bpy`: scripts/setup.sh puts one in $FACERET_VENV-bpy).
"""

from __future__ import annotations

import argparse
import json
import sys


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("file")
    p.add_argument("--times", default="0")
    p.add_argument("--fps", type=int, default=30)
    p.add_argument("--clip")
    p.add_argument("--positions", action="append", default=[])
    args = p.parse_args()

    import bpy  # noqa: PLC0415 - only in the Blender venv
    import numpy as np

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = args.fps
    scene.render.fps_base = 1.0
    result = bpy.ops.import_scene.gltf(filepath=args.file)
    if "FINISHED" not in result:
        print(f"{args.file}: Blender's glTF importer failed: {result}", file=sys.stderr)
        sys.exit(2)
    # The pose the file shows at t = 0 (its nodes' transforms, as the importer poses them, or
    # its own animations' first keys: faceret's avatars' idle loop starts at the node pose).
    # Blender's rest pose is no stand-in: it is guessed from the inverse bind matrices, which
    # glTF-Transform's quantize rescales (the quantised avatar would stand 2 m lower).
    scene.frame_set(0)
    loaded_pose = {
        (o.name, b.name): b.matrix_basis.copy()
        for o in scene.objects
        if o.type == "ARMATURE"
        for b in o.pose.bones
    }
    # Every animated datablock (objects, armatures, shape-key sets) plays the clip or nothing.
    animated = [o.animation_data for o in scene.objects if o.animation_data]
    animated += [
        o.data.shape_keys.animation_data
        for o in scene.objects
        if o.type == "MESH" and o.data.shape_keys and o.data.shape_keys.animation_data
    ]
    clip = args.clip
    for ad in animated:
        ad.action = None
        for track in ad.nla_tracks:
            track.mute = True
            for strip in track.strips:
                if clip is None:
                    clip = strip.action.name
                if strip.action.name == clip:
                    ad.action = strip.action
                    if getattr(strip, "action_slot", None) is not None:
                        ad.action_slot = strip.action_slot
    # A stopped armature keeps the pose its animation last left: back to the pose at t = 0.
    for o in scene.objects:
        if o.type == "ARMATURE" and not (o.animation_data and o.animation_data.action):
            for bone in o.pose.bones:
                bone.matrix_basis = loaded_pose[(o.name, bone.name)]
    samples = []
    for t in (float(x) for x in args.times.split(",")):
        frame = t * args.fps
        whole = int(np.floor(frame + 1e-6))
        scene.frame_set(whole, subframe=max(0.0, frame - whole))
        depsgraph = bpy.context.evaluated_depsgraph_get()
        meshes = {}
        for o in scene.objects:
            if o.type != "MESH":
                continue
            name = o.data.name
            entry: dict[str, object] = {}
            if o.data.shape_keys:
                entry["weights"] = {k.name: k.value for k in o.data.shape_keys.key_blocks[1:]}
            if name in args.positions:
                evaluated = o.evaluated_get(depsgraph)
                m = evaluated.to_mesh()
                co = np.empty(len(m.vertices) * 3)
                m.vertices.foreach_get("co", co)
                co = co.reshape(-1, 3)
                world = np.asarray(evaluated.matrix_world)
                w = co @ world[:3, :3].T + world[:3, 3]
                entry["positions"] = np.stack([w[:, 0], w[:, 2], -w[:, 1]], axis=1).tolist()
                evaluated.to_mesh_clear()
            meshes[name] = entry
        samples.append({"time": t, "frame": frame, "meshes": meshes})
    out = {"blender": bpy.app.version_string, "fps": args.fps, "clip": clip, "samples": samples}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
