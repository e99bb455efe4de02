"""OBJ reading and writing: face forms, polygons, parts, bad input, the shared ICT head."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from faceret_train.characters.obj_polygons import load_obj_polygons
from faceret_train.core.errors import FaceretError
from faceret_train.core.mesh import Mesh, Part
from faceret_train.core.obj import load_obj, parse_obj, write_obj

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
ICT_OBJ = SHARED / "data" / "ict-facekit" / "obj"

SQUARE = """\
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
"""


def need_shared() -> None:
    if not ICT_OBJ.is_dir():
        pytest.skip("shared data (../shared) is absent")


def test_triangle_and_quad_split() -> None:
    mesh = parse_obj(SQUARE + "f 1 2 3 4\nf 1 2 3\n", "sq.obj")
    assert mesh.positions.dtype == np.float32
    assert mesh.triangles.dtype == np.int64
    np.testing.assert_array_equal(mesh.triangles, [[0, 1, 2], [0, 2, 3], [0, 1, 2]])
    assert mesh.parts == [Part("", None, 0, 3)]  # no object or group: name ""


def test_ngon_fan() -> None:
    text = SQUARE + "v 0.5 2 0\nv -1 1 0\nf 1 2 3 5 4 6\n"
    mesh = parse_obj(text, "ngon.obj")
    np.testing.assert_array_equal(mesh.triangles, [[0, 1, 2], [0, 2, 4], [0, 4, 3], [0, 3, 5]])


@pytest.mark.parametrize(
    "face",
    [
        "f 1 2 3",
        "f 1/1 2/2 3/3",
        "f 1//1 2//2 3//3",
        "f 1/1/1 2/2/2 3/3/3",
        "f -4 -3 -2",
        "f -4/1 -3/2/2 -2//3",
    ],
)
def test_face_forms(face: str) -> None:
    text = SQUARE + "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\nvn 0 0 1\nvn 0 0 1\n" + face + "\n"
    np.testing.assert_array_equal(parse_obj(text, "f.obj").triangles, [[0, 1, 2]])


def test_negative_indices_are_relative_to_the_line() -> None:
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\nv 5 5 5\nf -1 -2 -3\n"
    np.testing.assert_array_equal(parse_obj(text, "n.obj").triangles, [[0, 1, 2], [3, 2, 1]])


def test_vertex_order_kept_with_unused_vertices_and_ignored_statements() -> None:
    text = (
        "mtllib a.mtl\n# comment\nv 9 9 9\n"
        + SQUARE
        + "v 1 2 3 0.5 0.5 0.5\n"  # vertex colours are ignored
        + "s off\nvp 0.1\nl 1 2\np 3\nfoo bar\n"
        + "fo 2 3 4 # old-style face keyword, trailing comment\n"
        + "o name#1\n"  # names keep '#'
        + "f 1 2 3#4\n"
    )
    mesh = parse_obj(text, "k.obj")
    assert mesh.vertex_count == 6
    np.testing.assert_array_equal(mesh.positions[0], [9, 9, 9])
    np.testing.assert_array_equal(mesh.positions[5], [1, 2, 3])
    np.testing.assert_array_equal(mesh.triangles, [[1, 2, 3], [0, 1, 2]])
    assert [p.name for p in mesh.parts] == ["", "name#1/"]


def test_parts_from_objects_groups_materials() -> None:
    text = (
        SQUARE
        + "f 1 2 3\n"  # before any o/g/usemtl
        + "o head\ng skin\nusemtl M_Skin\nf 1 2 3 4\n"
        + "usemtl M_Skin\nf 1 3 4\n"  # same material: same part
        + "g\n"  # group reset
        + "usemtl M_Eye\n"  # no faces follow before the next change: dropped
        + "o eyes\ng left\nusemtl M_Eye\nf 1 2 4\nf 2 3 4\n"
        + "o empty\n"  # trailing, no faces
    )
    mesh = parse_obj(text, "p.obj")
    assert mesh.parts == [
        Part("", None, 0, 1),
        Part("head/skin", "M_Skin", 1, 3),
        Part("eyes/left", "M_Eye", 4, 2),
    ]
    assert sum(p.triangle_count for p in mesh.parts) == mesh.triangle_count


def test_part_runs_compare_with_the_part_opened_last() -> None:
    text = (
        SQUARE
        + "usemtl A\nf 1 2 3\nusemtl B\nusemtl A\nf 1 3 4\n"  # back to A before a face
        + "o  two  words \ng a   b\nusemtl\nf 1 2 4\n"  # usemtl without a name: none
    )
    mesh = parse_obj(text, "ab.obj")
    assert mesh.parts == [Part("", "A", 0, 2), Part("two  words/a b", None, 2, 1)]


def test_polygons_keep_quads(tmp_path: Path) -> None:
    path = tmp_path / "q.obj"
    path.write_text(SQUARE + "v 2 2 2\nf 1 2 3 4\nf 2 3 5\n")
    poly = load_obj_polygons(path)
    np.testing.assert_array_equal(poly.sizes, [4, 3])
    np.testing.assert_array_equal(poly.polygon(0), [0, 1, 2, 3])
    np.testing.assert_array_equal(poly.polygon(1), [1, 2, 4])
    np.testing.assert_array_equal(poly.lines, [6, 7])


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("v 0 0 0\nv 1 0\n", 2, "coordinates"),
        ("v 0 0 0\nv 1 x 0\n", 2, "is not a number"),
        ("v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n", 2, "is not finite"),
        ("v 0 0 0\nv 1 0 inf\nv 0 1 0\nf 1 2 3\n", 2, "'inf' is not finite"),
        ("v 0 0 0\nv 1 0 1e39\nv 0 1 0\nf 1 2 3\n", 2, "'1e39' is not finite"),
        (SQUARE + "f 1 2\n", 5, "a face needs at least 3 vertices, this one has 2"),
        (SQUARE + "f 1 2 3\nf 1 2 5\n", 6, "face refers to vertex 5 but the file has 4 vertices"),
        (SQUARE + "f 0 1 2\n", 5, "OBJ indices start at 1, not 0"),
        (SQUARE + "f -5 1 2\n", 5, "before the first vertex"),
        (SQUARE + "f 1 a 2\n", 5, "does not start with an integer index"),
        (SQUARE + "f /1 2 3\n", 5, "does not start with an integer index"),
        (SQUARE + "f 1.5 2 3\n", 5, "does not start with an integer index"),
        (SQUARE + "f 1_0 2 3\n", 5, "does not start with an integer index"),
        ("v 0 0 0\nv 1_0 0 0\nv 0 1 0\nf 1 2 3\n", 2, "'1_0' is not a number"),
    ],
)
def test_bad_input_names_file_and_line(text: str, line: int, words: str) -> None:
    with pytest.raises(FaceretError) as err:
        parse_obj(text, "bad.obj")
    assert str(err.value).startswith(f"bad.obj:{line}: ")
    assert words in str(err.value)


def test_truncated_file(tmp_path: Path) -> None:
    path = tmp_path / "cut.obj"
    path.write_text(SQUARE + "f 1 2 3\nf 1 2")  # cut off mid-face
    with pytest.raises(FaceretError, match=r"cut\.obj:6: a face needs at least 3 vertices"):
        load_obj(path)


@pytest.mark.parametrize("text", ["", "# nothing\n", SQUARE])
def test_empty_mesh_names_the_file(text: str, tmp_path: Path) -> None:
    path = tmp_path / "empty.obj"
    path.write_text(text)
    with pytest.raises(FaceretError, match="empty.obj"):
        load_obj(path)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FaceretError, match="nothere.obj"):
        load_obj(tmp_path / "nothere.obj")


def test_write_obj_roundtrip_and_atomic(tmp_path: Path) -> None:
    text = SQUARE + "o a\nusemtl M1\nf 1 2 3 4\no b\ng g1\nusemtl M2\nf 1 3 4\n"
    mesh = parse_obj(text, "in.obj")
    mesh.positions = mesh.positions + np.float32(0.1234567)
    out = tmp_path / "out.obj"
    write_obj(out, mesh)
    back = load_obj(out)
    np.testing.assert_array_equal(back.positions, mesh.positions)  # float32-exact
    np.testing.assert_array_equal(back.triangles, mesh.triangles)
    assert back.parts == mesh.parts
    assert [p.name for p in tmp_path.iterdir()] == ["out.obj"]  # no temp file left

    write_obj(out, mesh.positions * 2, np.array([[0, 1, 2]]))  # replaces the old file
    again = load_obj(out)
    np.testing.assert_allclose(again.positions, mesh.positions * 2)
    assert again.triangle_count == 1


def test_write_obj_refuses_input_and_bad_arrays(tmp_path: Path) -> None:
    src = tmp_path / "in.obj"
    src.write_text(SQUARE + "f 1 2 3\n")
    mesh = load_obj(src)
    with pytest.raises(FaceretError, match="overwrite an input"):
        write_obj(src, mesh, inputs=[tmp_path / "." / "in.obj"])
    assert load_obj(src).triangle_count == 1
    with pytest.raises(FaceretError, match="past the last vertex"):
        write_obj(tmp_path / "o.obj", mesh.positions, np.array([[0, 1, 9]]))
    with pytest.raises(FaceretError, match="needs triangles"):
        write_obj(tmp_path / "o.obj", mesh.positions)
    assert not (tmp_path / "o.obj").exists()
    assert isinstance(mesh, Mesh)


def test_ict_head_loads_fast_with_its_parts() -> None:
    need_shared()
    start = time.perf_counter()
    mesh = load_obj(ICT_OBJ / "generic_neutral_mesh.obj")
    elapsed = time.perf_counter() - start
    assert elapsed < 1.0
    assert mesh.vertex_count == 26719
    assert mesh.triangle_count == 2 * 25836 + 548
    face = mesh.parts[0]
    assert (face.name, face.material) == ("", "M_Face")
    assert (face.first_triangle, face.triangle_count) == (0, 18460)
    assert [p.material for p in mesh.parts][-1] == "M_EyeLashes"
    assert len(mesh.parts) == 12
    npz = SHARED / "data" / "ict-facekit" / "ict_face.npz"
    with np.load(npz) as z:
        np.testing.assert_array_equal(mesh.positions[:9409], z["neutral"])
        q = z["quads"]
    # the OBJ loader keeps each quad's two triangles together: (0,1,2), (0,2,3)
    tris = mesh.triangles[:18460].reshape(-1, 2, 3)
    np.testing.assert_array_equal(tris[:, 0], q[:, [0, 1, 2]])
    np.testing.assert_array_equal(tris[:, 1], q[:, [0, 2, 3]])


def test_ict_polygons() -> None:
    need_shared()
    poly = load_obj_polygons(ICT_OBJ / "jawOpen.obj")
    assert poly.positions.dtype == np.float64
    assert poly.sizes.size == 26384
    assert set(np.unique(poly.sizes).tolist()) == {3, 4}
    assert poly.part_materials[0] == "M_Face"
