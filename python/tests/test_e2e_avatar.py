"""End to end, as a user goes from an avatar file to the animated avatar, with both CLIs:

1. `faceret-train fit` with no landmark files (placed for you) and the default config: the demo
   source character A, and as B the meshopt-compressed, quantised, skinned avatar fixture
   `avatar_anime.glb` (its face picked as the mesh with the morph targets), each trained on a
   few frames of its own animations (the demo's weight curves play on the avatar's face by
   name);
2. `faceret run` of A's held-out take `--rig --into` the avatar;
3. the output has no Khronos validator error the avatar did not have, keeps the avatar, and
   its face moves with the take: the jaw opens when A's does (teeth included).

About 30-40 s on a shared 2-core CPU (the two landmark registrations and the fit)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_cross_rust import faceret_bin

from faceret_train.bundle.read import load_bundle
from faceret_train.core.gltf import load_gltf
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import rig_of

DEMO = REPO_ROOT / "models" / "demo"
AVATAR = REPO_ROOT / "tests" / "fixtures" / "avatar_anime.glb"
VALIDATOR = REPO_ROOT / "tests" / "validate_gltf.mjs"


def validator_errors(path: Path) -> int | None:
    """The Khronos validator's error count (None when it is not installed and not required)."""
    node = shutil.which("node")
    installed = (REPO_ROOT / "tests" / "node_modules" / "gltf-validator").is_dir()
    if node is None or not installed:
        if os.environ.get("FACERET_REQUIRE_VALIDATOR") == "1":
            pytest.fail("the glTF validator is not installed (npm ci --prefix tests)")
        return None
    out = subprocess.run([node, str(VALIDATOR), str(path)], capture_output=True, text=True)
    assert out.returncode in (0, 1), out.stderr
    return int(json.loads(out.stdout)["numErrors"])


def test_an_avatar_file_to_the_animated_avatar(tmp_path: Path) -> None:
    binary = faceret_bin()
    bundle = tmp_path / "model"
    fit = subprocess.run(
        [sys.executable, "-m", "faceret_train", "fit", "--quiet"]
        + ["--source", str(DEMO / "source_rig.glb"), "--source-anim", str(DEMO / "source_anim.glb")]
        + ["--target", str(AVATAR), "--target-anim", str(AVATAR), str(DEMO / "target_anim.glb")]
        + ["--frames", "120", "--out", str(bundle)],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO_ROOT / "python")},
    )
    assert fit.returncode == 0, fit.stderr
    said = fit.stdout
    assert "source: no --source-landmarks given: placed the 68 landmarks" in said, said
    assert "target: no --target-landmarks given: placed the 68 landmarks" in said, said
    assert "target: using mesh 'AvatarHead' (333 vertices, 18 morph targets)" in said, said
    manifest = json.loads((bundle / "faceret.json").read_text())
    assert manifest["characters"]["b"]["vertices"] == 333

    out = tmp_path / "avatar_animated.glb"
    run = subprocess.run(
        [str(binary), "run", str(DEMO / "source_test_anim.glb"), "--model", str(bundle)]
        + ["--rig", "--into", str(AVATAR), "-o", str(out)],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    assert "the animation drives 'AvatarHead' (18 targets), 'AvatarTeeth' (1 target)" in (
        run.stdout
    ), run.stdout

    errors, before = validator_errors(out), validator_errors(AVATAR)
    if errors is not None and before is not None:
        assert errors <= before, f"{errors} validator errors, the avatar has {before}"

    # The whole avatar is there, with one animation more.
    mesh, animations = load_gltf(out)
    original, original_animations = load_gltf(AVATAR)
    np.testing.assert_array_equal(mesh.positions, original.positions)
    assert [a.name for a in animations][: len(original_animations)] == [
        a.name for a in original_animations
    ]
    (take,) = [a for a in animations if a.name not in {a.name for a in original_animations}]
    assert take.weights is not None and take.curve_names is not None
    # The face moves: mean vertex motion over the take, in mm (the avatar is in metres).
    face = rig_of(out, load_bundle(bundle).b).mesh
    weights = take.weights[:, [take.curve_names.index(n) for n in face.morph_names]]
    frames = face.blend(weights)
    motion_mm = 1000 * np.linalg.norm(frames - face.positions, axis=2).mean(axis=1)
    assert motion_mm.max() > 0.5, motion_mm.max()
    # ... with the take: B's jawOpen follows A's (A's test take's own jawOpen curve).
    (source_take,) = load_gltf(DEMO / "source_test_anim.glb")[1]
    assert source_take.curve_names is not None and source_take.weights is not None
    a_jaw = source_take.weights[:, source_take.curve_names.index("jawOpen")]
    b_jaw = take.weights[:, take.curve_names.index("jawOpen")]
    assert b_jaw.shape == a_jaw.shape
    correlation = float(np.corrcoef(a_jaw, b_jaw)[0, 1])
    assert correlation > 0.8, correlation
    print(
        f"e2e: validator errors {errors} (avatar {before}); face motion up to "
        f"{motion_mm.max():.2f} mm (mean {motion_mm.mean():.2f}); jawOpen correlation "
        f"{correlation:.3f}; {out.stat().st_size} bytes"
    )
    # The teeth follow: the new animation has a weights channel for the teeth's node too.
    doc = glb_json(out)
    nodes = {doc["nodes"][c["target"]["node"]]["name"] for c in doc["animations"][-1]["channels"]}
    assert nodes == {"AvatarHead", "AvatarTeeth"}, nodes


def glb_json(path: Path) -> dict:
    data = path.read_bytes()
    length = int.from_bytes(data[12:16], "little")
    return json.loads(data[20 : 20 + length])
