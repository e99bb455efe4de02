"""The procedural avatar (faceret_train.characters.avatar): deterministic, the committed
fixture is what the generator writes, valid glTF structure, the face where `faceret run --into`
finds it."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from faceret_train.characters.avatar import arkit_face_targets, arkit_target_names, make_avatar
from faceret_train.cli import main
from faceret_train.core.gltf import load_gltf

REPO = Path(__file__).resolve().parents[2]
FIXTURE = REPO / "tests" / "fixtures" / "avatar_tiny"
TINY_FACE = REPO / "tests" / "fixtures" / "engine_tiny" / "b_rest.glb"


def _glb_json(path: Path) -> dict:
    data = path.read_bytes()
    (n,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20 : 20 + n])


def test_the_committed_fixture_is_what_the_generator_writes(tmp_path: Path) -> None:
    main(["make-avatar", "--out", str(tmp_path), "--face", str(TINY_FACE)])
    for name in ["avatar.glb", "avatar.gltf", "avatar.bin", "avatar_skin.png"]:
        assert (tmp_path / name).read_bytes() == (FIXTURE / name).read_bytes(), name


def test_the_demo_avatar_is_a_real_avatar_around_the_demo_target(tmp_path: Path) -> None:
    summary = make_avatar(tmp_path)
    doc = _glb_json(tmp_path / "avatar.glb")
    assert [m["name"] for m in doc["meshes"]] == ["Head", "Teeth", "EyeLeft", "EyeRight", "Body"]
    assert len(doc["skins"]) == 1 and len(doc["skins"][0]["joints"]) == 4
    head = doc["meshes"][0]
    names = head["extras"]["targetNames"]
    assert "eyeBlinkLeft" in names and "cheekPuff" in names and "browInnerUp" in names
    assert not any(n.endswith(("_L", "_R")) for n in names)
    assert doc["meshes"][1]["extras"]["targetNames"] == ["jawOpen", "jawLeft", "jawRight"]
    assert "KHR_materials_emissive_strength" in doc["extensionsUsed"]
    assert doc["animations"][0]["name"] == "Idle"
    # Metres: the head at head height, face-sized.
    mesh, _ = load_gltf(tmp_path / "avatar.glb")
    head_part = next(p for p in mesh.parts if p.name.startswith("Head#"))
    assert head_part.material == "Skin"
    # The head mesh's own positions are the demo target, scaled and turned (a similarity).
    from faceret_train.characters.demo import TARGET, build_character

    face = build_character(TARGET).mesh
    s, rot, t = (
        summary["face_scale"],
        np.asarray(summary["face_rotation"]),
        np.asarray(summary["face_translation"]),
    )
    want = s * face.positions.astype(np.float64) @ rot.T + t
    assert 1.4 < want[:, 1].min() < want[:, 1].max() < 1.8
    size = np.linalg.norm(want.max(axis=0) - want.min(axis=0))
    assert 0.15 < size < 0.4
    # The .gltf variant is the same avatar.
    mesh2, _ = load_gltf(tmp_path / "avatar.gltf")
    np.testing.assert_array_equal(mesh.positions, mesh2.positions)
    assert mesh.morph_names == mesh2.morph_names


def test_arkit_names_and_unsided_shapes() -> None:
    assert arkit_target_names(["eyeBlink_L", "jawOpen", "mouthSmile_R"]) == [
        "eyeBlinkLeft",
        "jawOpen",
        "mouthSmileRight",
    ]
    deltas = np.arange(3 * 2 * 3, dtype=np.float32).reshape(3, 2, 3)
    names, out = arkit_face_targets(["cheekPuff_L", "jawOpen", "cheekPuff_R"], deltas)
    assert names == ["cheekPuff", "jawOpen"]
    np.testing.assert_array_equal(out[0], deltas[0] + deltas[2])
    np.testing.assert_array_equal(out[1], deltas[1])


def test_a_face_without_targets_is_an_error(tmp_path: Path) -> None:
    from faceret_train.core.errors import FaceretError

    face, _ = load_gltf(TINY_FACE)
    face.morph_names = []
    face.morph_deltas = np.zeros((0, face.vertex_count, 3), np.float32)
    with pytest.raises(FaceretError, match="morph targets"):
        make_avatar(tmp_path, face)
