"""Real avatar structures in, in both languages: the avatar fixtures (multi-mesh, skinned,
centimetres under a metre scale; quantised; meshopt-compressed with a WebP texture; made by
tests/fixtures/make_avatar_fixtures.py) and crafted files read by the Rust CLI
(`faceret inspect --json --full`) and by Python must give the same meshes, positions, morph
targets and animations; `select_part` picks the face, and `fit` trains on it."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_cross_rust import faceret_bin
from test_io_gltf import skinned_builder
from test_io_gltf_data import _meshopt_glb, meshopt_builder

from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf import load_gltf
from faceret_train.core.paths import REPO_ROOT
from faceret_train.core.region import face_piece, pieces, select_part
from faceret_train.data import load_character

FIXTURES = REPO_ROOT / "tests" / "fixtures"
AVATARS = ["avatar.glb", "avatar_quantized.glb", "avatar_anime.glb"]
DEMO = REPO_ROOT / "models" / "demo"


def rust_inspect(path: Path) -> dict[str, Any]:
    out = subprocess.run(
        [str(faceret_bin()), "inspect", str(path), "--json", "--full"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def assert_readers_agree(path: Path) -> None:
    rust = rust_inspect(path)
    mesh, anims = load_gltf(path)
    geometry = rust["geometry"]
    scale = float(np.abs(mesh.positions).max())
    np.testing.assert_allclose(mesh.positions, geometry["positions"], rtol=0, atol=2e-6 * scale)
    np.testing.assert_array_equal(mesh.triangles, geometry["triangles"])
    assert mesh.morph_names == [t["name"] for t in geometry["morph_targets"]]
    if mesh.morph_names:
        deltas = np.asarray([t["deltas"] for t in geometry["morph_targets"]], np.float32)
        np.testing.assert_allclose(mesh.morph_deltas, deltas, rtol=0, atol=2e-6 * scale)
    found = pieces(mesh)
    assert len(found) == len(rust["meshes"])
    for piece, entry in zip(found, rust["meshes"], strict=True):
        names = [mesh.morph_names[t] for t in piece.morph_targets]
        assert (piece.name, piece.vertices, piece.triangles, names) == (
            entry["name"],
            entry["vertices"],
            entry["triangles"],
            entry["target_names"],
        )
        src = mesh.parts[piece.parts[0]].gltf
        assert src is not None
        assert (piece.node, src.node, src.mesh, src.skin, src.first_vertex) == (
            entry["node"],
            entry["node_index"],
            entry["mesh_index"],
            entry["skin"],
            entry["first_vertex"],
        )
        np.testing.assert_allclose(src.transform, entry["transform"], rtol=1e-5, atol=1e-6)
    pick = face_piece(mesh)
    assert (None if pick is None else found[pick].name) == rust["default_mesh"]
    assert [(a.name, a.frame_count, a.curve_names) for a in anims] == [
        (a["name"], a["frames"], a["curves"]) for a in rust["animations"]
    ]


@pytest.mark.parametrize("name", AVATARS)
def test_rust_and_python_read_each_avatar_alike(name: str) -> None:
    assert_readers_agree(FIXTURES / name)


def test_rust_and_python_read_crafted_meshopt_and_skins_alike(tmp_path: Path) -> None:
    b, fallback = meshopt_builder()  # also EXPONENTIAL and QUATERNION filtered streams
    assert_readers_agree(_meshopt_glb(b, fallback, tmp_path / "filters.glb"))
    assert_readers_agree(skinned_builder().glb(tmp_path / "skinned.glb"))


def test_compressed_avatars_read_as_the_plain_one() -> None:
    plain, _ = load_gltf(FIXTURES / "avatar.glb")
    quantized, _ = load_gltf(FIXTURES / "avatar_quantized.glb")
    np.testing.assert_allclose(quantized.positions, plain.positions, atol=1e-4)
    np.testing.assert_allclose(quantized.morph_deltas, plain.morph_deltas, atol=1e-4)
    # meshopt reorders each mesh's vertices: match them by position, mesh by mesh
    packed, _ = load_gltf(FIXTURES / "avatar_anime.glb")
    for a, b in zip(pieces(plain), pieces(packed), strict=True):
        sa, sb = plain.parts[a.parts[0]].gltf, packed.parts[b.parts[0]].gltf
        assert sa is not None and sb is not None and a.name == b.name
        pa = plain.positions[sa.first_vertex : sa.first_vertex + sa.vertex_count]
        pb = packed.positions[sb.first_vertex : sb.first_vertex + sb.vertex_count]
        dist = np.linalg.norm(pb[:, None] - pa[None], axis=2)
        match = dist.argmin(axis=1)
        assert dist.min(axis=1).max() < 2e-4 and len(set(match.tolist())) == len(match)
        da = plain.morph_deltas[:, sa.first_vertex + match]
        db = packed.morph_deltas[:, sb.first_vertex : sb.first_vertex + sb.vertex_count]
        np.testing.assert_allclose(db, da, atol=2e-4)


def test_select_part_picks_the_mesh_with_the_morph_targets() -> None:
    mesh, _ = load_gltf(FIXTURES / "avatar.glb")
    choice = select_part(mesh, None, "avatar.glb", "--source-part")
    assert choice.description.startswith(
        "using mesh 'AvatarHead' (333 vertices, 18 morph targets) of avatar.glb, the one with "
        "the morph targets; other meshes: 'AvatarHair' (50 vertices), 'AvatarBody' (96 "
        "vertices), 'AvatarTeeth' (26 vertices, 1 morph target)"
    )
    assert choice.description.endswith("(--source-part NAME picks another)")
    assert choice.mesh.vertex_count == 333 and len(choice.mesh.morph_names) == 18
    assert choice.region is not None and choice.to_file([0])[0] == 146
    teeth = select_part(mesh, "AvatarTeeth", "avatar.glb")
    assert teeth.mesh.morph_names == ["jawOpen"]  # the teeth's own, not every merged name
    assert (
        teeth.description == "using mesh 'AvatarTeeth' (26 vertices, 1 morph target) of avatar.glb"
    )
    with pytest.raises(FaceretError, match=r'no mesh, node, part or material named \["Face"\]'):
        select_part(mesh, "Face", "avatar.glb")
    # a file with one mesh is used whole
    demo, _ = load_gltf(DEMO / "source_rig.glb")
    whole = select_part(demo, None, "source_rig.glb")
    assert whole.region is None and whole.mesh is demo
    assert (
        whole.description
        == "using mesh 'source' (3,311 vertices, 18 morph targets) of source_rig.glb"
    )


def test_characters_take_the_files_landmark_indices() -> None:
    lm = FIXTURES / "avatar_landmarks.json"
    ch = load_character("source", FIXTURES / "avatar.glb", lm)
    file_indices = json.loads(lm.read_text())["indices"]
    assert ch.vertex_count == 333 and ch.file_vertex_count == 609
    assert ch.to_full is not None
    np.testing.assert_array_equal(ch.to_full[ch.landmarks[:68]], file_indices)
    with pytest.raises(FaceretError, match="landmark vertex .* is not in mesh 'EyeLeft'"):
        load_character("source", FIXTURES / "avatar.glb", lm, ["EyeLeft"])


def test_fit_trains_on_the_face_of_an_avatar(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from faceret_train.cli import main

    out = tmp_path / "bundle"
    args = [
        "fit",
        "--source",
        str(FIXTURES / "avatar.glb"),
        "--source-landmarks",
        str(FIXTURES / "avatar_landmarks.json"),
        "--source-anim",
        str(DEMO / "source_anim.glb"),  # the demo's 18 curves play on the avatar's face by name
        "--target",
        str(DEMO / "target_rig.glb"),
        "--target-landmarks",
        str(DEMO / "target_landmarks.json"),
        "--target-anim",
        str(DEMO / "target_anim.glb"),
        "--out",
        str(out),
        "--quiet",
    ]
    main(args)
    printed = capsys.readouterr().out
    assert (
        "source: using mesh 'AvatarHead' (333 vertices, 18 morph targets) of avatar.glb" in printed
    )
    assert "target: using mesh 'target' (3,207 vertices, 18 morph targets)" in printed
    manifest = json.loads((out / "faceret.json").read_text())
    assert manifest["characters"]["a"]["vertices"] == 333
    rest, _ = load_gltf(out / "a_rest.glb")
    assert rest.vertex_count == 333
    landmarks = json.loads((out / "a_landmarks.json").read_text())["indices"]
    file_landmarks = json.loads((FIXTURES / "avatar_landmarks.json").read_text())["indices"]
    assert landmarks[:68] == [i - 146 for i in file_landmarks]  # the bundle's own vertices
    with pytest.raises(SystemExit):
        main([*args[:-3], "--source-part", "EyeLeft", "--out", str(tmp_path / "eye")])
    assert "is not in mesh 'EyeLeft'" in capsys.readouterr().err
