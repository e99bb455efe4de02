"""Writes the fuzz targets' seed corpora (fuzz/seeds/TARGET/) from faceret's own demo data.

Small valid files of every form the readers take, cut from `models/demo` (a 96-vertex patch
of the demo source around its nose tip, with three of its blendshapes and an animation), plus
the format features the demo does not use (quads, negative and `v/vt/vn` indices, parts,
comments, CRLF). Run from the repository root: `python fuzz/make_seeds.py`.
"""

from __future__ import annotations

import base64
import json
import shutil
import struct
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))

SEEDS = ROOT / "fuzz" / "seeds"
DEMO = ROOT / "models" / "demo"
PATCH_VERTICES = 96


def demo_patch() -> Any:
    """The demo source's vertices nearest its nose tip (ibug 30), with the triangles among
    them and three blendshapes."""
    from faceret_train.core.gltf import load_gltf
    from faceret_train.core.mesh import Mesh

    mesh, _ = load_gltf(DEMO / "source_rig.glb")
    ibug = json.loads((DEMO / "source_landmarks.json").read_text())["indices"]
    tip = mesh.positions[ibug[30]]
    keep = np.sort(
        np.argsort(np.linalg.norm(mesh.positions - tip, axis=1))[:PATCH_VERTICES]
    )
    new = np.full(mesh.vertex_count, -1, np.int64)
    new[keep] = np.arange(keep.size)
    tris = new[mesh.triangles]
    tris = tris[(tris >= 0).all(axis=1)]
    names = ["jawOpen", "mouthSmile_L", "cheekPuff_R"]
    idx = [mesh.morph_names.index(n) for n in names]
    return Mesh(
        positions=mesh.positions[keep],
        triangles=tris,
        morph_names=names,
        morph_deltas=mesh.morph_deltas[idx][:, keep],
    )


def obj_text(mesh: Any) -> str:
    lines = [f"v {x:.6g} {y:.6g} {z:.6g}" for x, y, z in mesh.positions.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.triangles.tolist()]
    return "# demo patch\n" + "\n".join(lines) + "\n"


FEATURES = (
    "mtllib head.mtl\no head\ng face lips\nusemtl skin\n"
    "v 0 0 0\nv 1 0 0 1.0\nv 1 1 0 0.5 0.5 0.5\nv 0 1 0 # a comment\nvt 0 0\nvn 0 0 1\n"
    "f 1/1/1 2/1/1 3/1/1 4/1/1\ns 1\nusemtl eye\ng eyes\nf -4//1 -3//1 -2//1\n"
    "l 1 2\np 3\nf 1 3 4 # a trailing comment\n"
)
QUADS = (
    "v 0 0 0\r\nv 1 0 0\r\nv 1 1 0\r\nv 0 1 0\r\nv 2 0 0\r\nv 2 1 0\r\n"
    "f 1 2 3 4\r\nf 2 5 6 3\r\n"
)
FORWARD = "f 1 2 3\nv 0 0 0\nv 1 0 0\nv 0 1 0\n"

ARKIT = [
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft",
    "EyeSquintLeft", "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight",
    "EyeLookOutRight", "EyeLookUpRight", "EyeSquintRight", "EyeWideRight", "JawForward",
    "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel", "MouthPucker", "MouthRight",
    "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight",
    "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper",
    "MouthPressLeft", "MouthPressRight", "MouthLowerDownLeft", "MouthLowerDownRight",
    "MouthUpperUpLeft", "MouthUpperUpRight", "BrowDownLeft", "BrowDownRight", "BrowInnerUp",
    "BrowOuterUpLeft", "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft", "CheekSquintRight",
    "NoseSneerLeft", "NoseSneerRight", "TongueOut",
]  # fmt: skip
ROTATIONS = ["HeadYaw", "HeadPitch", "HeadRoll", "LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll",
             "RightEyeYaw", "RightEyePitch", "RightEyeRoll"]  # fmt: skip


def livelink_csv(rows: int, loss_at: int | None) -> str:
    out = [",".join(["Timecode", "BlendShapeCount", *ARKIT, *ROTATIONS])]
    for r in range(rows):
        tc = f"12:34:{r // 30:02d}:{(r % 30) * 2:02d}.{r % 7}00"
        if r == loss_at:
            out.append(f"{tc},0")
            continue
        vals = [f"{0.5 + 0.5 * np.sin(0.3 * r + k):.4f}" for k in range(len(ARKIT))]
        out.append(",".join([tc, "61", *vals, *["0.01"] * len(ROTATIONS)]))
    return "\n".join(out) + "\n"


def livelink_packet(subject: str, frame: int, face: bool) -> bytes:
    """A Live Link Face UDP packet (version 6, big-endian), with or without the 61 values."""
    device = b"0E2A5B5C-11D3-4B8E-9F0A-6C1D2E3F4A5B"
    name = subject.encode()
    out = bytes([6]) + struct.pack(">i", len(device)) + device
    out += (
        struct.pack(">i", len(name)) + name + struct.pack(">ifii", frame, 0.25, 60, 1)
    )
    if face:
        out += bytes([61]) + struct.pack(">61f", *[i / 64 for i in range(61)])
    return out


def gltf_json(glb: bytes) -> bytes:
    """The same asset as a .gltf with the buffer embedded as a data URI."""
    json_len = struct.unpack_from("<I", glb, 12)[0]
    doc = json.loads(glb[20 : 20 + json_len])
    bin_start = 20 + json_len + 8
    blob = glb[bin_start : bin_start + doc["buffers"][0]["byteLength"]]
    uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    doc["buffers"][0]["uri"] = uri
    return json.dumps(doc, separators=(",", ":")).encode()


def write(target: str, name: str, data: str | bytes) -> None:
    d = SEEDS / target
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(data.encode() if isinstance(data, str) else data)


def write_livelink_udp() -> None:
    write("livelink_udp", "face.bin", livelink_packet("Ahmeds_iPhone", 2890123, True))
    write(
        "livelink_udp", "no_face.bin", livelink_packet("Ahmeds_iPhone", 2890124, False)
    )
    write("livelink_udp", "empty_names.bin", livelink_packet("", 0, True))


def main() -> None:
    from faceret_train.core.gltf_write import glb_bytes
    from faceret_train.core.mesh import Animation, Mesh

    if SEEDS.exists():
        shutil.rmtree(SEEDS)
    patch = demo_patch()
    weights = np.linspace(0, 1, 15, dtype=np.float32).reshape(5, 3)
    anim = Animation("take", 30.0, curve_names=list(patch.morph_names), weights=weights)
    glb_dense = glb_bytes(patch, [anim], name="patch")
    glb_sparse = glb_bytes(patch, [anim], name="patch", sparse_targets=True)
    bare = Mesh(positions=patch.positions, triangles=patch.triangles)
    write("gltf", "patch_anim.glb", glb_dense)
    write("gltf", "patch_sparse.glb", glb_sparse)
    write("gltf", "patch_rest.glb", glb_bytes(bare, name="rest"))
    write("gltf", "patch_embedded.gltf", gltf_json(glb_sparse))

    write("obj", "patch.obj", obj_text(patch))
    write("obj", "features.obj", FEATURES)
    write("obj", "quads_crlf.obj", QUADS)
    write("obj", "forward.obj", FORWARD)

    frames = []
    for f in range(3):
        moved = Mesh(positions=patch.blend(weights[f]), triangles=patch.triangles)
        frames.append(f"frame_{f + 1}\n" + obj_text(moved))
    write("obj_sequence", "patch_3.txt", "\n%%\n".join(frames))
    write("obj_sequence", "two.txt", f"a_2\n{QUADS}\n%%\na_10\n{QUADS}")

    write("livelink_csv", "take.csv", livelink_csv(8, loss_at=3))
    write("livelink_csv", "one_row.csv", livelink_csv(1, loss_at=None))
    write_livelink_udp()

    for name in ("source_landmarks.json", "a_landmarks.json"):
        src = DEMO / name
        lm = json.loads(src.read_text())
        # indices that exist on the fuzz target's 30 × 30 grid keep the seed meaningful there
        lm["indices"] = [(i * 13) % 900 for i in range(68)]
        if "extra" in lm:
            lm["extra"] = [(i * 13 + 5) % 900 for i in range(20)]
        write("landmark_json", name, json.dumps(lm))
    write(
        "landmark_json",
        "demo_source.json",
        (DEMO / "source_landmarks.json").read_text(),
    )

    write("bundle_manifest", "demo.json", (DEMO / "faceret.json").read_text())
    write(
        "bundle_manifest",
        "demo_paper.json",
        (ROOT / "models/demo_paper/faceret.json").read_text(),
    )
    minimal = {
        "format": "faceret-bundle",
        "version": 1,
        "model": "model.onnx",
        "characters": {
            "a": {
                "rest": "a_rest.glb",
                "landmarks": "a_landmarks.json",
                "vertices": 3311,
            },
            "b": {
                "rest": "b_rest.glb",
                "landmarks": "b_landmarks.json",
                "vertices": 3207,
            },
        },
    }
    write("bundle_manifest", "minimal.json", json.dumps(minimal))
    total = sum(p.stat().st_size for p in SEEDS.rglob("*") if p.is_file())
    print(f"wrote {SEEDS} ({total / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
