"""ICT-FaceKit import against the shared packed ict_face.npz."""

from __future__ import annotations

import os
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from faceret_train.characters.ict_import import (
    FACE_VERTICES,
    PACKED_KEYS,
    import_facekit,
    load_packed,
    save_packed,
)
from faceret_train.cli import cmd_ict_import
from faceret_train.core.errors import FaceretError

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
ICT = SHARED / "data" / "ict-facekit"
FILES = ("generic_neutral_mesh.obj", "jawOpen.obj", "identity000.obj")


@pytest.fixture(scope="module")
def npz() -> dict[str, np.ndarray]:
    if not (ICT / "ict_face.npz").is_file():
        pytest.skip("shared data (../shared) is absent")
    return load_packed(ICT / "ict_face.npz")


def facexmodel(root: Path, files: tuple[str, ...] = FILES) -> Path:
    folder = root / "ICT-FaceKit" / "FaceXModel"
    folder.mkdir(parents=True)
    for name in files:
        os.symlink(ICT / "obj" / name, folder / name)
    os.symlink(ICT / "vertex_indices.json", folder / "vertex_indices.json")
    return folder


@pytest.fixture(scope="module")
def imported(npz: dict[str, np.ndarray], tmp_path_factory: pytest.TempPathFactory) -> dict:
    return import_facekit(facexmodel(tmp_path_factory.mktemp("ict")))


def test_packed_layout(npz: dict[str, np.ndarray], imported: dict[str, np.ndarray]) -> None:
    assert set(imported) == set(npz) == set(PACKED_KEYS)
    for key in ("neutral", "quads", "triangles", "triangles_extra", "landmarks68"):
        assert imported[key].dtype == npz[key].dtype, key
        assert imported[key].shape == npz[key].shape, key
    assert imported["neutral"].shape == (FACE_VERTICES, 3)
    assert int(imported["narrow_face_vertices"]) == int(npz["narrow_face_vertices"]) == 6706
    assert imported["narrow_face_vertices"].dtype == np.int32


def test_geometry_matches(npz: dict[str, np.ndarray], imported: dict[str, np.ndarray]) -> None:
    np.testing.assert_allclose(imported["neutral"], npz["neutral"], atol=1e-6)
    np.testing.assert_array_equal(imported["quads"], npz["quads"])
    # npz triangles are two blocks: every quad's (0,1,2), then every quad's (0,2,3)
    np.testing.assert_array_equal(imported["triangles"], npz["triangles"])
    np.testing.assert_array_equal(imported["landmarks68"], npz["landmarks68"])


def test_modes_match(npz: dict[str, np.ndarray], imported: dict[str, np.ndarray]) -> None:
    assert list(imported["identity_names"]) == ["identity000"]
    assert list(imported["expression_names"]) == ["jawOpen"]
    assert imported["identity_modes"].shape == (1, FACE_VERTICES, 3)
    assert imported["identity_modes"].dtype == np.float32
    np.testing.assert_allclose(imported["identity_modes"][0], npz["identity_modes"][0], atol=1e-6)
    j = list(npz["expression_names"]).index("jawOpen")
    np.testing.assert_allclose(
        imported["expression_modes"][0], npz["expression_modes"][j], atol=1e-6
    )


def test_clone_root_or_facexmodel_and_command(
    npz: dict[str, np.ndarray], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = facexmodel(tmp_path, FILES[:1])
    a = import_facekit(folder.parent)  # the clone's root works too
    assert a["identity_names"].size == 0 and a["expression_names"].size == 0
    assert a["identity_modes"].shape == (0, FACE_VERTICES, 3)
    out = tmp_path / "face.npz"
    cmd_ict_import(Namespace(facexmodel=folder.parent, out=out))
    assert "9409 face vertices" in capsys.readouterr().out
    back = load_packed(out)
    np.testing.assert_array_equal(back["quads"], npz["quads"])
    assert back["expression_names"].dtype.kind == "U"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ICT-FaceKit", "face.npz"]
    with pytest.raises(FaceretError, match=r"\.npz"):
        cmd_ict_import(Namespace(facexmodel=folder, out=tmp_path / "face.txt"))


def test_missing_neutral_or_index(npz: dict[str, np.ndarray], tmp_path: Path) -> None:
    folder = facexmodel(tmp_path, FILES[1:])
    with pytest.raises(FaceretError, match="generic_neutral_mesh.obj"):
        import_facekit(folder)
    os.symlink(ICT / "obj" / FILES[0], folder / FILES[0])
    (folder / "vertex_indices.json").unlink()
    with pytest.raises(FaceretError, match="vertex_indices.json"):
        import_facekit(folder)
    (folder / "vertex_indices.json").write_text('{"expressions": 3}')
    with pytest.raises(FaceretError, match="'expressions' must be a list"):
        import_facekit(folder)


def test_packed_roundtrip_and_errors(tmp_path: Path) -> None:
    arrays = {
        "neutral": np.zeros((4, 3), np.float32),
        "triangles": np.array([[0, 1, 2]], np.int32),
        "expression_names": np.array(["a", "bb"]),
    }
    save_packed(tmp_path / "p.npz", arrays)
    back = load_packed(tmp_path / "p.npz")
    assert set(back) == set(arrays)
    np.testing.assert_array_equal(back["expression_names"], ["a", "bb"])
    with pytest.raises(FaceretError, match="lack"):
        save_packed(tmp_path / "q.npz", {"neutral": arrays["neutral"]})
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(FaceretError, match=r"bad\.npz"):
        load_packed(tmp_path / "bad.npz")
    np.savez(tmp_path / "n.npz", other=np.zeros(3))
    with pytest.raises(FaceretError, match="no 'neutral'"):
        load_packed(tmp_path / "n.npz")
    with pytest.raises(FaceretError, match="gone.npz"):
        load_packed(tmp_path / "gone.npz")
