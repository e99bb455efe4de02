"""The whole-avatar walkthrough on a real avatar as its maker ships it: Ready Player Me's
`FemaleAvatar_XR.glb` (../shared/data/avatars/rpm-female-xr, MIT; nine meshes, one skin, the
eyes' morph targets stored as accessors without `bufferView`), with nothing given but the file:

1. `faceret-train fit` with the demo source character as A and the avatar as B: no part (the
   head is picked as the mesh with the morph targets), no landmarks (placed for it);
2. `faceret run --rig --into` the same file;
3. the output has no Khronos validator error the avatar did not have, and three.js and
   Blender's glTF importer play the new animation with the weights faceret wrote, on the head
   and on the teeth and eyes that share its shape names.

Skips when ../shared is absent (the avatar is never copied into the project); the Blender half
skips without a Python that imports `bpy`, the three.js half without tests/node_modules (unless
FACERET_REQUIRE_BLENDER / FACERET_REQUIRE_VALIDATOR say they must run). About 40 s on a shared
2-core CPU (the fit, the landmark placement and Blender's import)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_cross_rust import faceret_bin
from test_e2e_avatar import validator_errors

from faceret_train.cli import main as fit_command
from faceret_train.core import fbx
from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf import load_gltf
from faceret_train.core.paths import REPO_ROOT

AVATAR = REPO_ROOT.parent / "shared" / "data" / "avatars" / "rpm-female-xr" / "FemaleAvatar_XR.glb"
DEMO = REPO_ROOT / "models" / "demo"
#: Times the clients are asked about: rest, and two frames of the 90-frame test take (30 fps).
TIMES = [0.0, 1.0, 43 / 30]
#: The meshes the take drives: the head's shapes, and the same names on the teeth and eyes.
DRIVEN = ["Wolf3D_Head", "Wolf3D_Teeth", "EyeLeft", "EyeRight"]


def client_report(command: list[str]) -> dict:
    """The last JSON line a client check printed (Blender prints its log before it)."""
    out = subprocess.run(command, capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    line = next(x for x in reversed(out.stdout.splitlines()) if x.startswith("{"))
    return json.loads(line)


def played(report: dict, mesh: str) -> np.ndarray:
    """(times, targets) weights a client played on `mesh`, by target name order of the file."""
    return np.asarray([list(s["meshes"][mesh]["weights"].values()) for s in report["samples"]])


def test_ready_player_me_avatar_as_shipped(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    if not AVATAR.is_file():
        pytest.skip(f"{AVATAR} is absent (../shared)")
    binary = faceret_bin()
    bundle = tmp_path / "model"
    # `faceret-train fit` in this process (the command's own entry point; test_e2e_avatar.py
    # runs it as a process): torch's ONNX exporter is warm from the tests before.
    fit_command(
        ["fit", "--quiet"]
        + ["--source", str(DEMO / "source_rig.glb")]
        + ["--source-landmarks", str(DEMO / "source_landmarks.json")]
        + ["--source-anim", str(DEMO / "source_anim.glb")]
        + ["--target", str(AVATAR), "--target-anim", str(DEMO / "target_anim.glb")]
        + ["--frames", "120", "--out", str(bundle)]
    )
    said = capsys.readouterr().out
    assert "target: no --target-landmarks given: placed the 68 landmarks" in said, said
    assert "target: using mesh 'Wolf3D_Head' (2,123 vertices, 52 morph targets)" in said, said

    out = tmp_path / "avatar_animated.glb"
    run = subprocess.run(
        [str(binary), "run", str(DEMO / "source_test_anim.glb"), "--model", str(bundle)]
        + ["--rig", "--into", str(AVATAR), "-o", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    for mesh in DRIVEN:
        assert f"'{mesh}' (52 targets)" in run.stdout, run.stdout

    errors, before = validator_errors(out), validator_errors(AVATAR)
    if errors is not None and before is not None:
        assert errors <= before, f"{errors} validator errors, the avatar has {before}"

    # What faceret wrote: the new animation's weights at the asked times (keys at frames).
    take = load_gltf(out)[1][-1]
    assert take.curve_names is not None and take.weights is not None
    frames = [round(t * take.fps) for t in TIMES]
    written = take.weights[frames]
    assert written[1:].max() > 0.3, "the face moves in the take"
    clip = take.name
    times = ",".join(f"{t:.6f}" for t in TIMES)

    if shutil.which("node") and (REPO_ROOT / "tests" / "node_modules" / "three").is_dir():
        three = client_report(
            ["node", str(REPO_ROOT / "tests" / "three_check.mjs"), str(out)]
            + ["--times", times, "--clip", clip]
        )
        for mesh in DRIVEN:
            names = list(three["samples"][0]["meshes"][mesh]["weights"])
            assert names == take.curve_names, mesh
            np.testing.assert_allclose(played(three, mesh), written, atol=1e-5, err_msg=mesh)
    elif os.environ.get("FACERET_REQUIRE_VALIDATOR") == "1":
        pytest.fail("three.js is not installed (cd tests && npm ci)")

    try:
        python = fbx.blender_python()
    except FaceretError as e:
        if os.environ.get("FACERET_REQUIRE_BLENDER") == "1":
            pytest.fail(str(e))
        print(f"note: the Blender half skipped: {e}")
        return
    blender = client_report(
        [str(python), str(REPO_ROOT / "tests" / "blender_check.py"), str(out)]
        + ["--times", times, "--fps", "30", "--clip", clip]
    )
    for mesh in DRIVEN:
        weights = blender["samples"][0]["meshes"][mesh]["weights"]
        assert list(weights) == take.curve_names, mesh
        np.testing.assert_allclose(played(blender, mesh), written, atol=1e-5, err_msg=mesh)
