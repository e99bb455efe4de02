"""Training data: animations of every kind on a rig, frame picking, split, standardisation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf import load_gltf
from faceret_train.core.mesh import Mesh
from faceret_train.core.obj import write_obj
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import (
    Standardisation,
    animation_frames,
    deformation,
    load_character,
    pick_frames,
    prepare_character,
    split_frames,
)

DEMO = REPO_ROOT / "models" / "demo"
CSV = (
    "Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft,BrowInnerUp,HeadYaw\n"
    "00:00:00:00.000,61,0,0,0,0\n"
    "00:00:00:02.000,61,1.0,0.5,0.25,0\n"
    "00:00:00:04.000,0,1.0,0.5,0.25,0\n"
    "00:00:00:06.000,61,0.5,1.0,0,0\n"
)


@pytest.fixture(scope="module")
def rig() -> Mesh:
    return load_gltf(DEMO / "source_rig.glb")[0]


def test_glb_csv_and_obj_sequence_animations_play_on_the_rig(rig: Mesh, tmp_path: Path) -> None:
    frames = animation_frames(DEMO / "source_anim.glb", rig)
    mesh, anims = load_gltf(DEMO / "source_anim.glb")
    assert frames.shape == (anims[0].frame_count, rig.vertex_count, 3)
    np.testing.assert_allclose(frames[40], mesh.blend(anims[0].weights[40]), atol=1e-6)
    # Live Link Face: ARKit names bound by name, tracking losses skipped
    csv = tmp_path / "take.csv"
    csv.write_text(CSV)
    f = animation_frames(csv, rig)
    assert f.shape[0] == 3
    w = np.zeros(len(rig.morph_names), np.float32)
    w[rig.morph_names.index("jawOpen")] = 1.0
    w[rig.morph_names.index("eyeBlink_L")] = 0.5
    w[rig.morph_names.index("browInnerUp_L")] = 0.25
    w[rig.morph_names.index("browInnerUp_R")] = 0.25
    np.testing.assert_allclose(f[1], rig.blend(w), atol=1e-6)
    np.testing.assert_array_equal(f[0], rig.positions)
    # a folder of OBJ frames: absolute positions
    seq = tmp_path / "seq"
    seq.mkdir()
    for i in (0, 1, 2):
        write_obj(seq / f"frame_{i}.obj", Mesh(positions=frames[i * 30], triangles=rig.triangles))
    s = animation_frames(seq, rig)
    np.testing.assert_allclose(s, frames[[0, 30, 60]], atol=1e-5)


def test_bad_animations_name_the_file(rig: Mesh, tmp_path: Path) -> None:
    with pytest.raises(FaceretError, match="unknown animation type"):
        animation_frames(tmp_path / "take.bvh", rig)
    seq = tmp_path / "seq"
    seq.mkdir()
    small = Mesh(
        positions=np.zeros((3, 3), np.float32) + np.eye(3, dtype=np.float32),
        triangles=np.array([[0, 1, 2]]),
    )
    write_obj(seq / "f0.obj", small)
    with pytest.raises(FaceretError, match="seq.*3 vertices"):
        animation_frames(seq, rig)
    bare = Mesh(positions=rig.positions, triangles=rig.triangles)
    with pytest.raises(FaceretError, match="no morph targets"):
        animation_frames(DEMO / "source_anim.glb", bare)
    with pytest.raises(FaceretError, match="no morph-weight animation"):
        animation_frames(DEMO / "source_rig.glb", rig)


def test_frames_are_picked_by_deformation_and_split_8_to_2(rig: Mesh) -> None:
    frames = animation_frames(DEMO / "source_anim.glb", rig)
    d = deformation(frames, rig.positions)
    picked = pick_frames(frames, rig.positions, 50)
    assert picked.size == 50 and (np.diff(picked) > 0).all()
    assert d[picked].min() >= np.sort(d)[-50]  # the 50 that deform most
    assert pick_frames(frames, rig.positions, None).size == frames.shape[0]
    train, test = split_frames(picked, 0.2, seed=3)
    assert (train.size, test.size) == (40, 10)
    assert set(train) | set(test) == set(picked) and not set(train) & set(test)
    again = split_frames(picked, 0.2, seed=3)
    assert np.array_equal(again[0], train) and np.array_equal(again[1], test)
    assert not np.array_equal(split_frames(picked, 0.2, seed=4)[1], test)


def test_standardisation_is_per_vertex_with_a_floor() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 10, 3)).astype(np.float32) * np.arange(10)[None, :, None]
    s = Standardisation.fit(x, floor_rel=0.1)
    np.testing.assert_allclose(s.mean, x.mean(0), atol=1e-5)
    assert s.std[0].min() == pytest.approx(0.1 * x.std(0).mean(), rel=1e-5)  # still vertex
    z = s.apply(x)
    np.testing.assert_allclose(z[:, 5:].std(0), 1.0, atol=1e-4)
    with pytest.raises(FaceretError, match="never moves"):
        Standardisation.fit(np.zeros((4, 3, 3), np.float32), 0.01)


def test_prepare_character_gathers_every_animation() -> None:
    ch = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    anims = [DEMO / "source_anim.glb", DEMO / "source_test_anim.glb"]
    d = prepare_character(ch, anims, frame_count=100, test_fraction=0.2, std_floor_rel=0.01, seed=0)
    assert d.frames.shape[0] == 180 + 90 and d.anim_frame_counts == [180, 90]
    assert (d.train_idx.size, d.test_idx.size) == (80, 20)
    info = d.describe()
    assert info["frames_train"] == 80 and len(str(info["fingerprint"])) == 16
