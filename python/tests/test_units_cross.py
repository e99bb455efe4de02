"""Rust and Python read a face's unit alike: `faceret run` prints the target's unit read off its
face (crates/faceret/src/output/units.rs) by the rule `faceret-train fit` stores in the bundle
(python/faceret_train/core/units.py: brow middle to chin < 1 → m, ≤ 60 → cm, else mm). The fixture
bundle's target is scaled to put its face on both sides of each threshold; a manifest's
per-character `units` (what `fit` writes) wins over the face."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_cross_rust import faceret_bin

from faceret_train.bundle.read import sha256_of
from faceret_train.core import units
from faceret_train.core.gltf import load_gltf
from faceret_train.core.gltf_write import write_glb
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.paths import REPO_ROOT

FIXTURE = REPO_ROOT / "tests" / "fixtures" / "engine_tiny"


def rust_unit(bundle: Path, tmp: Path) -> str:
    """The unit `faceret run` prints for B (the rig fit's line)."""
    out = subprocess.run(
        [str(faceret_bin()), "run", str(FIXTURE / "a_rest.glb"), "--curves"]
        + [str(take(tmp)), "--model", str(bundle), "--rig", "-o", str(tmp / "out.glb")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    found = re.search(r"B's unit: (\S+) \(([^)]*)", out.stdout)
    assert found, out.stdout
    return f"{found.group(1)} ({found.group(2).split(':')[0]})"


def take(tmp: Path) -> Path:
    path = tmp / "take.csv"
    rows = ["Timecode,BlendShapeCount,JawOpen"]
    rows += [f"00:00:00:{2 * f:02d}.000,1,{f / 4}" for f in range(5)]
    path.write_text("\n".join(rows) + "\n")
    return path


def scaled_bundle(tmp: Path, height: float) -> Path:
    """The fixture bundle with B scaled so that its brow-to-chin distance is `height`."""
    out = tmp / f"bundle_{height}"
    shutil.copytree(FIXTURE, out)
    mesh, _ = load_gltf(FIXTURE / "b_rest.glb")
    landmarks = np.asarray(LandmarkFile.load(FIXTURE / "b_landmarks.json").indices)
    factor = height / units.face_height(mesh.positions, landmarks)
    mesh.positions = (mesh.positions * factor).astype(np.float32)
    mesh.morph_deltas = (mesh.morph_deltas * factor).astype(np.float32)
    write_glb(out / "b_rest.glb", mesh, name="fixture_b")
    # a changed file needs its new checksum, or both readers refuse the bundle
    manifest = json.loads((out / "faceret.json").read_text())
    manifest["checksums"]["b_rest.glb"] = f"sha256:{sha256_of(out / 'b_rest.glb')}"
    (out / "faceret.json").write_text(json.dumps(manifest))
    return out


@pytest.mark.parametrize("height", [0.12, 0.9, 1.2, 11.0, 59.0, 62.0, 110.0])
def test_the_face_gives_the_same_unit_in_rust_and_python(tmp_path: Path, height: float) -> None:
    bundle = scaled_bundle(tmp_path, height)
    mesh, _ = load_gltf(bundle / "b_rest.glb")
    landmarks = np.asarray(LandmarkFile.load(bundle / "b_landmarks.json").indices)
    python = units.infer_units(mesh.positions, landmarks)
    assert rust_unit(bundle, tmp_path) == f"{python} (read off the face)"


def test_the_manifest_unit_written_by_fit_wins(tmp_path: Path) -> None:
    bundle = scaled_bundle(tmp_path, 11.0)
    manifest = json.loads((bundle / "faceret.json").read_text())
    manifest["units"] = {"a": "cm", "b": "mm"}
    (bundle / "faceret.json").write_text(json.dumps(manifest))
    assert rust_unit(bundle, tmp_path) == "mm (the bundle's manifest)"
