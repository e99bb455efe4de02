"""Rust writes, Python checks: the `faceret tables --json --full` output of the Rust CLI must be
bit-identical to the Python tables, here on the ICT-FaceKit neutral face (from ../shared)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.mesh import Mesh
from faceret_train.core.paths import REPO_ROOT
from faceret_train.core.vectors import table_differences, tables_for, tables_from_json

ICT_NPZ = REPO_ROOT.parent / "shared" / "data" / "ict-facekit" / "ict_face.npz"


def faceret_bin() -> Path:
    """The CLI built by scripts/test.sh; CI demands it (FACERET_REQUIRE_BIN=1)."""
    candidates = [os.environ.get("FACERET_BIN", ""), str(REPO_ROOT / "target/debug/faceret")]
    for c in candidates:
        if c and Path(c).is_file():
            return Path(c)
    if os.environ.get("FACERET_REQUIRE_BIN") == "1":
        pytest.fail(f"the faceret CLI was not found (FACERET_BIN={candidates[0]!r})")
    pytest.skip("the faceret CLI is not built (cargo build -p faceret-cli)")


def write_quad_obj(path: Path, positions: np.ndarray, quads: np.ndarray) -> None:
    # %.9g round-trips float32 exactly; quads make the Rust side do the (0,1,2)+(0,2,3) split.
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in positions.tolist()]
    lines += ["f " + " ".join(str(i + 1) for i in q) for q in quads.tolist()]
    path.write_text("\n".join(lines) + "\n")


def rust_tables(mesh_file: Path, landmark_file: Path) -> dict:
    out = subprocess.run(
        [str(faceret_bin()), "tables", str(mesh_file), "--landmarks", str(landmark_file)]
        + ["--json", "--full"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_rust_tables_on_the_ict_face_match_python(tmp_path: Path) -> None:
    if not ICT_NPZ.exists():
        pytest.skip(f"{ICT_NPZ} is not here")
    ict = np.load(ICT_NPZ)
    neutral = ict["neutral"].astype(np.float32)
    obj, lm_file = tmp_path / "ict_neutral.obj", tmp_path / "ict_landmarks.json"
    write_quad_obj(obj, neutral, ict["quads"])
    landmarks = LandmarkFile(indices=ict["landmarks68"].tolist())
    landmarks.save(lm_file)

    rust = rust_tables(obj, lm_file)
    mesh = Mesh(positions=neutral, triangles=ict["triangles"].astype(np.int64))
    python = tables_for(mesh, landmarks, "ict")
    assert rust["vertices"] == 9409
    assert len(rust["landmarks"]) == 88
    assert sum(rust["region_sizes"]) == 9409
    assert table_differences(tables_from_json(rust["tables"]), python) == []


def test_rust_rejects_a_short_landmark_file(tmp_path: Path) -> None:
    obj, lm_file = tmp_path / "quad.obj", tmp_path / "short.json"
    write_quad_obj(obj, np.eye(4, 3, dtype=np.float32), np.array([[0, 1, 2, 3]]))
    lm_file.write_text(json.dumps({"scheme": "ibug68", "indices": list(range(67))}))
    out = subprocess.run(
        [str(faceret_bin()), "tables", str(obj), "--landmarks", str(lm_file)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert out.returncode != 0
    assert "short.json" in out.stderr and "67 landmarks" in out.stderr
