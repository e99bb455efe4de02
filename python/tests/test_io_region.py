"""Face regions: by part name and by connected component, and writing back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from faceret_train.core.errors import FaceretError
from faceret_train.core.mesh import Mesh, Part
from faceret_train.core.obj import load_obj, parse_obj
from faceret_train.core.region import (
    Region,
    select_component,
    select_parts,
    vertex_components,
)

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
ICT = SHARED / "data" / "ict-facekit"

TINY = """\
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 5 5 5
v 6 5 5
v 5 6 5
v 9 9 9
o body
g skin
usemtl M_Skin
f 1 2 3 4
o eye
usemtl M_Eye
f 5 6 7
"""


def tiny() -> Mesh:
    mesh = parse_obj(TINY, "tiny.obj")
    mesh.morph_names = ["a"]
    mesh.morph_deltas = np.arange(24, dtype=np.float32).reshape(1, 8, 3)
    return mesh


@pytest.mark.parametrize("name", ["body/skin", "body", "M_Skin"])
def test_select_parts_by_any_label(name: str) -> None:
    region = select_parts(tiny(), [name])
    np.testing.assert_array_equal(region.to_full, [0, 1, 2, 3])
    assert region.to_full.dtype == np.int64
    np.testing.assert_array_equal(region.mesh.triangles, [[0, 1, 2], [0, 2, 3]])
    assert region.mesh.parts == [Part("body/skin", "M_Skin", 0, 2)]
    np.testing.assert_array_equal(region.mesh.morph_deltas[0], tiny().morph_deltas[0, :4])
    region.mesh.validate("region")


def test_select_several_parts_keeps_order() -> None:
    region = select_parts(tiny(), ["M_Eye", "skin"])
    np.testing.assert_array_equal(region.to_full, [0, 1, 2, 3, 4, 5, 6])
    assert [p.name for p in region.mesh.parts] == ["body/skin", "eye/skin"]
    assert region.mesh.parts[1].first_triangle == 2
    eye = select_parts(tiny(), "eye")
    np.testing.assert_array_equal(eye.mesh.triangles, [[0, 1, 2]])
    np.testing.assert_array_equal(eye.to_full, [4, 5, 6])


def test_unknown_part_lists_available() -> None:
    with pytest.raises(FaceretError) as err:
        select_parts(tiny(), ["M_Face", "m_eye"])  # exact, case-sensitive
    msg = str(err.value)
    assert '"M_Face"' in msg
    for label in ("'body/skin'", "'M_Skin'", "'eye/skin'", "'M_Eye'"):
        assert label in msg
    with pytest.raises(FaceretError, match="no mesh, node, part or material"):
        select_parts(tiny(), [])
    # names that match nothing are fine as long as one matches
    assert select_parts(tiny(), ["M_Face", "M_Eye"]).mesh.vertex_count == 3


def test_unnamed_parts_and_glb_names() -> None:
    mesh = tiny()
    mesh.parts = [Part("", None, 0, 2), Part("head#1", "Eye", 2, 1)]
    assert select_parts(mesh, [""]).mesh.vertex_count == 4  # the name "" itself
    assert select_parts(mesh, "head#1").mesh.vertex_count == 3
    with pytest.raises(FaceretError):
        select_parts(mesh, "head")


def test_components() -> None:
    mesh = tiny()
    labels = vertex_components(mesh)
    np.testing.assert_array_equal(labels, [0, 0, 0, 0, 4, 4, 4, 7])
    largest = select_component(mesh)
    np.testing.assert_array_equal(largest.to_full, [0, 1, 2, 3])
    eye = select_component(mesh, vertex=6)
    np.testing.assert_array_equal(eye.to_full, [4, 5, 6])
    assert eye.mesh.parts == [Part("eye/skin", "M_Eye", 0, 1)]
    with pytest.raises(FaceretError, match="belongs to no triangle"):
        select_component(mesh, vertex=7)
    with pytest.raises(FaceretError, match="past the last vertex"):
        select_component(mesh, vertex=8)
    assert eye.full_to_region(5) == 1 and eye.full_to_region(3) is None
    assert eye.full_to_region(99) is None


def test_component_of_a_long_chain() -> None:
    n = 2000  # a strip of triangles whose labels must travel far
    top = np.arange(n)
    tris = np.concatenate(
        [np.stack([top, top + 1, top + n + 1], 1), np.stack([top + 1, top + n + 2, top + n + 1], 1)]
    )
    pos = np.zeros((2 * n + 2, 3), np.float32)
    mesh = Mesh(pos, tris[::-1].copy())
    assert (vertex_components(mesh) == 0).all()


def test_write_back() -> None:
    mesh = tiny()
    region = select_parts(mesh, "eye")
    moved = region.mesh.positions + 1
    full = region.write_back(mesh.positions, moved)
    np.testing.assert_array_equal(full[4:7], moved)
    np.testing.assert_array_equal(full[:4], mesh.positions[:4])
    assert full is not mesh.positions and (mesh.positions[4] == [5, 5, 5]).all()
    frames = np.stack([mesh.positions] * 3)
    out = region.write_back(frames, np.stack([moved] * 3))
    assert out.shape == (3, 8, 3)
    np.testing.assert_array_equal(out[2, 4:7], moved)
    np.testing.assert_array_equal(region.to_region(out), np.stack([moved] * 3))
    with pytest.raises(FaceretError, match="region positions"):
        region.write_back(mesh.positions, moved[:2])
    small = Region(region.mesh, np.array([10, 11, 12]))
    with pytest.raises(FaceretError, match="full mesh has 8"):
        small.write_back(mesh.positions, moved)


def test_ict_face_region() -> None:
    if not ICT.is_dir():
        pytest.skip("shared data (../shared) is absent")
    head = load_obj(ICT / "obj" / "generic_neutral_mesh.obj")
    face = select_parts(head, "M_Face")
    # the face material covers exactly the face area: vertices 0..9408
    np.testing.assert_array_equal(face.to_full, np.arange(9409))
    with np.load(ICT / "ict_face.npz") as z:
        np.testing.assert_array_equal(face.mesh.positions, z["neutral"])
        q = z["quads"]
    tris = face.mesh.triangles.reshape(-1, 2, 3)
    np.testing.assert_array_equal(tris[:, 0], q[:, [0, 1, 2]])
    np.testing.assert_array_equal(tris[:, 1], q[:, [0, 2, 3]])
    # face + back of the head share the rim vertices 6548..9408
    skin = select_parts(head, ["M_Face", "M_BackHead"])
    assert skin.to_full[0] == 0 and skin.to_full[-1] == 14061
    assert skin.mesh.vertex_count == 14062
    largest = select_component(head)  # the skin: face + back of the head
    np.testing.assert_array_equal(largest.to_full, skin.to_full)
    assert select_component(head, vertex=0).mesh.vertex_count == largest.mesh.vertex_count
    back = face.write_back(head.positions, face.mesh.positions * 2)
    np.testing.assert_array_equal(back[9409:], head.positions[9409:])
