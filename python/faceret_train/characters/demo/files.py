"""The demo pair's files: both rigs, their training and test animations and landmark files,
deterministic byte for byte."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from ...core.gltf_write import glb_bytes, write_bytes_atomic
from .build import build_character
from .params import BLENDSHAPES, FPS, SOURCE, TARGET
from .performance import performance


def _landmark_json(indices: list[int]) -> str:
    return json.dumps({"scheme": "ibug68", "indices": indices}) + "\n"


def generate_demo(out_dir: Path) -> dict[str, object]:
    """Write the demo pair into `out_dir`; returns a summary (files, counts, frames)."""
    out_dir = Path(out_dir)
    a = build_character(SOURCE)
    b = build_character(TARGET)
    src_anim = performance("source")
    tgt_anim = performance("target")
    test_anim = performance("test")
    gt_anim = replace(test_anim, name="demo_test_gt")
    files: dict[str, bytes] = {
        "source_rig.glb": glb_bytes(a.mesh, [], name="source", sparse_targets=True),
        "source_anim.glb": glb_bytes(a.mesh, [src_anim], name="source", sparse_targets=True),
        "source_test_anim.glb": glb_bytes(a.mesh, [test_anim], name="source", sparse_targets=True),
        "source_landmarks.json": _landmark_json(a.landmarks).encode(),
        "target_rig.glb": glb_bytes(b.mesh, [], name="target", sparse_targets=True),
        "target_anim.glb": glb_bytes(b.mesh, [tgt_anim], name="target", sparse_targets=True),
        "target_test_gt.glb": glb_bytes(b.mesh, [gt_anim], name="target", sparse_targets=True),
        "target_landmarks.json": _landmark_json(b.landmarks).encode(),
    }
    for fname, data in files.items():
        write_bytes_atomic(out_dir / fname, data)
    return {
        "out_dir": str(out_dir),
        "files": {k: len(v) for k, v in files.items()},
        "source": {"vertices": a.mesh.vertex_count, "triangles": a.mesh.triangle_count},
        "target": {"vertices": b.mesh.vertex_count, "triangles": b.mesh.triangle_count},
        "blendshapes": list(BLENDSHAPES),
        "frames": {
            "source": src_anim.frame_count,
            "target": tgt_anim.frame_count,
            "test": test_anim.frame_count,
        },
        "fps": FPS,
    }
