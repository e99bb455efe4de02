"""`data.rig_of` / `data.frames_of_part`: a rig or animation file that is a whole avatar gives
the mesh that is the bundle's character, picked as `faceret run` picks it (count and shape,
else the mesh with the morph targets, or the part named) and carried into the bundle's space.
What `faceret-train eval` calls for `--source-rig` / `--target-rig`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from faceret_train.bundle.read import load_bundle
from faceret_train.core.errors import FaceretError
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import frames_of_part, load_character, placement, rig_of

FIXTURES = REPO_ROOT / "tests" / "fixtures"
BUNDLE = FIXTURES / "engine_tiny"
AVATAR = FIXTURES / "avatar_tiny" / "avatar.glb"


def take(tmp: Path) -> Path:
    """A Live Link Face take of B's two shapes (the avatar calls one eyeBlinkLeft, the bundle
    eyeBlink_L: the same ARKit shape)."""
    rows = ["Timecode,BlendShapeCount,JawOpen,EyeBlinkLeft"]
    rows += [f"00:00:00:{2 * f:02d}.000,2,{f / 8},{1 - f / 8}" for f in range(9)]
    path = tmp / "take.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def test_an_avatar_rig_is_its_character_in_the_bundles_space(tmp_path: Path) -> None:
    b = load_bundle(BUNDLE).b
    choice = rig_of(AVATAR, b)
    assert choice.description.startswith(
        "using mesh 'Head' (375 vertices) of avatar.glb: its vertices are the bundle's"
    ), choice.description
    assert "carried into the bundle's space" in choice.description
    # The avatar holds B in metres, tilted, at head height; carried back it is B.
    assert placement(b.mesh.positions, choice.mesh.positions)[0] == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(choice.mesh.positions, b.mesh.positions, atol=2e-4)
    assert choice.mesh.morph_names == ["jawOpen", "eyeBlinkLeft"]
    np.testing.assert_allclose(choice.mesh.morph_deltas, b.mesh.morph_deltas, atol=2e-4)
    # The same frames as on the bundle's own rest mesh.
    csv = take(tmp_path)
    on_avatar = frames_of_part(csv, b, rig=AVATAR)
    on_rest = frames_of_part(csv, b)
    assert on_avatar.shape == on_rest.shape == (9, 375, 3)
    np.testing.assert_allclose(on_avatar, on_rest, atol=3e-4)
    # The bundle's own file: all of it, nothing to carry.
    own = rig_of(BUNDLE / "b_rest.glb", b)
    assert own.description == "using all of b_rest.glb" and own.region is None


def test_parts_named_or_missing_are_said(tmp_path: Path) -> None:
    b = load_bundle(BUNDLE).b
    assert rig_of(AVATAR, b, "HeadMesh").mesh.vertex_count == 375
    with pytest.raises(FaceretError, match=r"mesh 'Teeth' has 128 vertices but the bundle's"):
        rig_of(AVATAR, b, "Teeth")
    a = load_bundle(BUNDLE).a
    with pytest.raises(
        FaceretError, match=r"vertices but the bundle's character 'fixture_a' has 324"
    ):
        rig_of(AVATAR, a)


def test_compressed_copies_of_the_avatar_the_bundle_was_fitted_on() -> None:
    """A character fitted on avatar.glb's face: the quantised copy is it (rounding ~1e-5);
    glTF-Transform's meshopt copy reorders the vertices: the mesh with the morph targets is
    taken and said not to be the character in shape."""
    face = load_character("b", FIXTURES / "avatar.glb", FIXTURES / "avatar_landmarks.json")
    quantised = rig_of(FIXTURES / "avatar_quantized.glb", face)
    assert "its vertices are the bundle's character's" in quantised.description
    assert "carried" not in quantised.description
    np.testing.assert_allclose(quantised.mesh.positions, face.mesh.positions, atol=1e-4)
    meshopt = rig_of(FIXTURES / "avatar_anime.glb", face)
    assert meshopt.description.startswith("using mesh 'AvatarHead' (333 vertices, 18 morph")
    assert "but not the bundle's character in shape" in meshopt.description
