"""OBJ sequences: natural frame order, frame checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from faceret_train.core.errors import FaceretError
from faceret_train.core.objseq import load_obj_sequence

FACES = "f 1 2 3\nf 1 3 4\n"


def frame(path: Path, z: float, faces: str = FACES, extra: str = "") -> None:
    path.write_text(f"v 0 0 {z}\nv 1 0 {z}\nv 1 1 {z}\nv 0 1 {z}\n{extra}{faces}")


def test_natural_order(tmp_path: Path) -> None:
    for i in (10, 2, 1, 33, 100):
        frame(tmp_path / f"frame_{i}.obj", float(i))
    frame(tmp_path / "frame_7.OBJ", 7.0)
    (tmp_path / "notes.txt").write_text("not a frame")
    (tmp_path / "sub.obj").mkdir()  # a folder named like a frame is not a frame
    mesh, anim = load_obj_sequence(tmp_path, fps=24.0)
    assert anim.fps == 24.0
    assert anim.name == tmp_path.name
    assert anim.shapes is not None and anim.shapes.shape == (6, 4, 3)
    np.testing.assert_array_equal(anim.shapes[:, 0, 2], [1, 2, 7, 10, 33, 100])
    np.testing.assert_array_equal(mesh.positions, anim.shapes[0])
    assert anim.frame_count == 6
    assert anim.weights is None


def test_natural_order_of_names(tmp_path: Path) -> None:
    # the engine's order: numbers by value, ties by plain string order (each frame's z is its
    # rank in the expected order)
    expected = ["B", "a2", "a10", "a10b", "b", "frame_1", "frame_02", "frame_2", "frame_10"]
    expected += ["x99999999999999999999999", "x100000000000000000000000"]
    for rank, name in enumerate(expected):
        frame(tmp_path / f"{name}.obj", float(rank))
    _, anim = load_obj_sequence(tmp_path)
    assert anim.shapes is not None
    np.testing.assert_array_equal(anim.shapes[:, 0, 2], np.arange(len(expected)))


def test_vertex_count_mismatch(tmp_path: Path) -> None:
    frame(tmp_path / "f1.obj", 0.0)
    frame(tmp_path / "f2.obj", 1.0, extra="v 5 5 5\n")
    with pytest.raises(FaceretError) as err:
        load_obj_sequence(tmp_path)
    msg = str(err.value)
    assert "f2.obj" in msg and "5 vertices" in msg and "f1.obj has 4" in msg


def test_triangle_mismatch(tmp_path: Path) -> None:
    frame(tmp_path / "f1.obj", 0.0)
    frame(tmp_path / "f2.obj", 1.0, faces="f 1 2 4\nf 2 3 4\n")
    with pytest.raises(
        FaceretError,
        match=r"f2\.obj: has different triangles \(2\) from the first frame .*f1\.obj \(2\)",
    ):
        load_obj_sequence(tmp_path)
    frame(tmp_path / "f2.obj", 1.0, faces="f 1 2 3\n")
    with pytest.raises(
        FaceretError,
        match=r"f2\.obj: has different triangles \(1\) from the first frame .*f1\.obj \(2\)",
    ):
        load_obj_sequence(tmp_path)


def test_bad_frame_and_empty_folder(tmp_path: Path) -> None:
    with pytest.raises(FaceretError, match="no .obj files"):
        load_obj_sequence(tmp_path)
    with pytest.raises(FaceretError, match=r"missing: No such file or directory"):
        load_obj_sequence(tmp_path / "missing")
    frame(tmp_path / "f1.obj", 0.0)
    (tmp_path / "f2.obj").write_text("v 0 0 0\nv 1 0\n")
    with pytest.raises(FaceretError, match=r"f2\.obj:2: "):
        load_obj_sequence(tmp_path)
    with pytest.raises(FaceretError, match="positive"):
        load_obj_sequence(tmp_path, fps=0.0)
