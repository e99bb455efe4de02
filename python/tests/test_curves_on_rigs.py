"""Live Link Face curves (ARKit names) drive a rig with ICT-style morph-target names."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from faceret_train.core.gltf import load_gltf
from faceret_train.core.livelink import parse_livelink_csv
from faceret_train.core.names import bind_curves, canonical_name, rig_weights
from faceret_train.core.paths import REPO_ROOT

CSV = (
    "Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft,BrowInnerUp,TongueOut,HeadYaw\n"
    "00:00:00:00.000,61,0,0,0,0,0\n"
    "00:00:00:02.000,61,1.02,0.5,0.25,1,0\n"
)


def test_arkit_curves_move_the_demo_rig() -> None:
    rig, _ = load_gltf(REPO_ROOT / "models/demo/source_rig.glb")
    anim = parse_livelink_csv(CSV, Path("inline.csv"))
    assert anim.curve_names is not None and anim.weights is not None
    pairs = bind_curves(anim.curve_names, rig.morph_names)
    driven = {rig.morph_names[t] for _, t in pairs}
    assert {"jawOpen", "eyeBlink_L", "browInnerUp_L", "browInnerUp_R"} <= driven
    w = rig_weights(anim.curve_names, anim.weights, rig.morph_names)
    shapes = rig.blend(w)
    assert np.array_equal(shapes[0], rig.positions)
    expected = np.zeros(len(rig.morph_names), np.float32)
    for name, value in [("jawOpen", 1.0), ("eyeBlink_L", 0.5)]:
        expected[rig.morph_names.index(name)] = value
    expected[rig.morph_names.index("browInnerUp_L")] = 0.25
    expected[rig.morph_names.index("browInnerUp_R")] = 0.25
    assert np.array_equal(w[1], expected)  # 1.02 clamped to 1
    assert np.abs(shapes[1] - rig.positions).max() > 0.5


def test_fbx_deformer_prefixes_bind_like_in_rust() -> None:
    """FBX blend-shape channels carry their deformer's name (`blendShape1.jawOpen`, as Maya
    writes them; `shapes.jawOpen`): the ARKit curves still bind (names.rs has the same cases)."""
    for name in ["blendShape1.jawOpen", "shapes.jawOpen", "head:JawOpen", "a|b|jaw_open"]:
        assert canonical_name(name) == "jawopen", name
    assert canonical_name("blendShape1.eyeBlink_L") == "eyeblinkleft"
    assert canonical_name("eye_blink.L") == "eyeblinkleft"
    assert canonical_name("shapes.") == "shapes"
    pairs = bind_curves(["JawOpen", "EyeBlinkLeft"], ["blendShape1.jawOpen", "shapes.eyeBlink_L"])
    assert pairs == [(0, 0), (1, 1)]
