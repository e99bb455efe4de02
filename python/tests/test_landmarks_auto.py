"""Landmarks placed for you (`faceret-train landmarks`, `characters/landmarks_auto/`): accuracy
against the true landmarks on faces the template was not made from, invariance to unit,
orientation and position, the command's files, `fit` without landmark files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from faceret_train.characters.landmarks_auto import (
    DEFAULT_TEMPLATE,
    Placement,
    Template,
    axis_rotation,
    place_landmarks,
    select_part,
)
from faceret_train.characters.landmarks_eval import capped, scaled, turned_z_up
from faceret_train.core.errors import FaceretError
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.load import load_mesh
from faceret_train.core.mesh import Mesh, Part

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "models" / "demo"
NPZ = ROOT.parent / "shared" / "data" / "ict-facekit" / "ict_face.npz"

# The demo pair is another face design than ICT's: its jaw line (0..16) is the mask's outline,
# its eyes are closed bumps. Measured (landmarks-eval): A 6.7 / 17.7 mm mean / max over all 68,
# inner 51 (17..67) 4.5 mean, 12.1 max; B 7.1 / 27.0 mm, inner 5.6 mean, 17.9 max.
DEMO_MEAN_MM = 9.0
DEMO_INNER_MEAN_MM = 7.0
DEMO_INNER_MAX_MM = 20.0


def errors_mm(mesh: Mesh, placed: np.ndarray, truth: np.ndarray, mm_per_unit: float) -> np.ndarray:
    p = mesh.positions.astype(np.float64)
    return np.linalg.norm(p[placed] - p[truth], axis=1) * mm_per_unit


def demo(key: str) -> tuple[Mesh, np.ndarray]:
    mesh = load_mesh(DEMO / f"{key}_rig.glb")
    truth = np.asarray(LandmarkFile.load(DEMO / f"{key}_landmarks.json").indices)
    return mesh, truth


@pytest.fixture(scope="module")
def demo_a() -> tuple[Mesh, np.ndarray, Placement]:
    mesh, truth = demo("source")
    return mesh, truth, place_landmarks(mesh)


@pytest.fixture(scope="module")
def demo_b() -> tuple[Mesh, np.ndarray, Placement]:
    mesh, truth = demo("target")
    return mesh, truth, place_landmarks(mesh)


@pytest.mark.parametrize("which", ["demo_a", "demo_b"])
def test_demo_characters_within_tolerance(which: str, request: pytest.FixtureRequest) -> None:
    mesh, truth, placement = request.getfixturevalue(which)
    err = errors_mm(mesh, placement.indices, truth, 10.0)
    assert err.mean() < DEMO_MEAN_MM, err.round(1)
    assert err[17:].mean() < DEMO_INNER_MEAN_MM, err[17:].round(1)
    assert err[17:].max() < DEMO_INNER_MAX_MM, err[17:].round(1)
    assert len(set(placement.indices.tolist())) == 68
    assert not placement.poor
    assert placement.orientation_note == ""
    # the file is valid for the trainer: 88 landmarks, all distinct
    lm = LandmarkFile(indices=placement.indices.tolist()).landmarks88(mesh.positions, "auto")
    assert len(set(lm.tolist())) == 88


def test_inner_lips_stay_on_their_lip(demo_a: tuple[Mesh, np.ndarray, Placement]) -> None:
    """Demo A's lips are parted by 0.8 mm: an upper inner-lip landmark must not land on the
    lower lip, which jawOpen moves (and the other way round)."""
    mesh, _, placement = demo_a
    jaw = mesh.morph_deltas[mesh.morph_names.index("jawOpen")]
    moves = np.linalg.norm(jaw[placement.indices], axis=1)
    upper, lower = [61, 62, 63], [65, 66, 67]
    assert moves[upper].max() < moves[lower].min(), moves[upper + lower].round(2)


def test_scale_invariance(demo_b: tuple[Mesh, np.ndarray, Placement]) -> None:
    mesh, truth, placement = demo_b
    metres = place_landmarks(scaled(mesh, 0.01))
    same = np.mean(metres.indices == placement.indices)
    assert same > 0.9, same
    e_cm = errors_mm(mesh, placement.indices, truth, 10.0).mean()
    e_m = errors_mm(scaled(mesh, 0.01), metres.indices, truth, 1000.0).mean()
    assert abs(e_cm - e_m) < 0.5
    assert abs(metres.face_size - 0.01 * placement.face_size) < 1e-3 * placement.face_size * 10


def test_turned_and_moved_copy(demo_a: tuple[Mesh, np.ndarray, Placement]) -> None:
    """A Z-up, −Y-forward export, far from the origin: the orientation is found and said."""
    mesh, truth, placement = demo_a
    turned = turned_z_up(mesh, (30.0, -5.0, 120.0))
    found = place_landmarks(turned)
    assert "--up=+z --forward=-y" in found.orientation_note
    assert np.mean(found.indices == placement.indices) > 0.9
    # given explicitly: the same result, no note
    given = place_landmarks(turned, up="+z", forward="-y", check_orientation=False)
    assert given.orientation_note == ""
    assert np.mean(given.indices == found.indices) > 0.9
    err = errors_mm(turned, given.indices, truth, 10.0)
    assert err[17:].mean() < DEMO_INNER_MEAN_MM
    # wrong axes given: kept, but said (and the fit reported poor)
    wrong = place_landmarks(mesh, up="+z", forward="-y")
    assert "warning: the face fits better with --up=+y --forward=+z" in wrong.orientation_note
    assert wrong.poor


def test_axis_rotation() -> None:
    assert np.allclose(axis_rotation("+y", "+z"), np.eye(3))
    r = axis_rotation("+z", "-y")  # Blender: Z up, −Y forward
    assert np.allclose(r @ [0, 0, 1], [0, 1, 0]) and np.allclose(r @ [0, -1, 0], [0, 0, 1])
    assert np.isclose(np.linalg.det(r), 1.0)
    with pytest.raises(FaceretError, match="same axis"):
        axis_rotation("+y", "-y")
    with pytest.raises(FaceretError, match="not one of"):
        axis_rotation("up", "+z")


def test_closed_mouth_and_floating_pieces(demo_a: tuple[Mesh, np.ndarray, Placement]) -> None:
    """The mouth slit capped (one connected surface) and two floating strips in front of the
    brows (an anime face's brow pieces): the landmarks stay where they were."""
    from faceret_train.characters.remesh import boundary_loops

    mesh, truth, placement = demo_a
    loops = boundary_loops(mesh.triangles, mesh.vertex_count)
    closed = capped(mesh, loops[1])
    p = closed.positions
    strips = []
    tris = []
    for k in (19, 24):
        c = mesh.positions[truth[k]] + np.array([0.0, 0.4, 0.3], np.float32)
        base = len(p) + 4 * len(strips)
        quad = c + np.array([[-1.5, -0.2, 0], [1.5, -0.2, 0], [1.5, 0.2, 0], [-1.5, 0.2, 0]])
        strips.append(quad.astype(np.float32))
        tris += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    piece = Mesh(
        positions=np.concatenate([p, *strips]).astype(np.float32),
        triangles=np.concatenate([closed.triangles, np.asarray(tris)]).astype(np.int64),
    )
    found = place_landmarks(piece)
    assert found.dropped_components == 2
    assert found.indices.max() < closed.vertex_count  # nothing on the strips
    err = errors_mm(closed, found.indices, truth, 10.0)
    assert err[17:].mean() < DEMO_INNER_MEAN_MM


def uv_sphere(rings: int = 30, radius: float = 10.0) -> Mesh:
    theta = np.linspace(0.05, np.pi - 0.05, rings)
    phi = np.linspace(0.0, 2.0 * np.pi, 2 * rings, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    xyz = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1) * radius
    idx = np.arange(rings * 2 * rings).reshape(rings, 2 * rings)
    a, b = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    c, d = np.roll(idx[1:], -1, axis=1), idx[1:]
    tris = np.concatenate([np.stack([a, c, b], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
    return Mesh(positions=xyz.reshape(-1, 3).astype(np.float32), triangles=tris.astype(np.int64))


def test_not_a_face_is_reported_poor(demo_b: tuple[Mesh, np.ndarray, Placement]) -> None:
    """A sphere takes the template's shape only by bending it far from any similarity."""
    placement = place_landmarks(uv_sphere())
    assert placement.poor and placement.bend > 3 * demo_b[2].bend
    assert "POOR" in placement.summary()
    assert "good" in demo_b[2].summary()


def test_part_selection() -> None:
    mesh, _ = demo("source")
    t = mesh.triangle_count
    mesh.parts = [Part("Face#0", "skin", 0, t - 10), Part("Other#0", None, t - 10, 10)]
    assert select_part(mesh, "Face#0").mesh.triangle_count == t - 10
    assert select_part(mesh, "skin").mesh.triangle_count == t - 10
    with pytest.raises(
        FaceretError, match=r'no mesh, node, part or material named \["Head"\].*\'Face#0\''
    ):
        select_part(mesh, "Head")


def test_template_is_the_shipped_one() -> None:
    template = Template.load(DEFAULT_TEMPLATE)
    assert template.positions.shape == (1500, 3)
    assert len(set(template.landmarks.tolist())) == 68
    assert (DEFAULT_TEMPLATE.parent / "LICENSE").read_text().startswith("MIT License")


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "faceret_train", *args], capture_output=True, text=True, cwd=ROOT
    )


def test_cli_writes_file_and_picture(tmp_path: Path) -> None:
    out = tmp_path / "auto.json"
    picture = tmp_path / "auto.png"
    r = run_cli(
        "landmarks", str(DEMO / "target_rig.glb"), "-o", str(out), "--picture", str(picture)
    )
    assert r.returncode == 0, r.stderr
    assert "registration residual" in r.stdout and "good" in r.stdout
    data = json.loads(out.read_text())
    assert data["scheme"] == "ibug68" and len(data["indices"]) == 68
    mesh, _ = demo("target")
    LandmarkFile.load(out).landmarks88(mesh.positions, str(out))
    assert picture.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*.tmp"))


def test_cli_refuses_to_overwrite_its_input(tmp_path: Path) -> None:
    mesh = tmp_path / "face.glb"
    mesh.write_bytes((DEMO / "target_rig.glb").read_bytes())
    r = run_cli("landmarks", str(mesh), "-o", str(mesh))
    assert r.returncode == 1 and "would overwrite the input" in r.stderr
    assert mesh.read_bytes() == (DEMO / "target_rig.glb").read_bytes()
    r = run_cli("landmarks", str(mesh), "-o", str(tmp_path / "l.json"), "--picture", str(mesh))
    assert r.returncode == 1 and "would overwrite the input" in r.stderr
    r = run_cli("landmarks", str(mesh), "-o", str(tmp_path / "l.json"), "--part", "Nope")
    assert r.returncode == 1 and 'part or material named ["Nope"]' in r.stderr
    assert "Traceback" not in r.stderr


def test_fit_arguments_make_landmarks_optional() -> None:
    from faceret_train.cli import build_parser

    args = build_parser().parse_args(
        ["fit", "--source", "a.glb", "--source-anim", "a.csv", "--target", "b.glb"]
        + ["--target-anim", "b.csv", "--out", "m"]
    )
    assert args.source_landmarks is None and args.target_landmarks is None


def test_fit_places_missing_landmarks(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`fit` without --target-landmarks places them, writes them (and a picture) beside the
    bundle for checking, and trains on them (the characters `fit` builds)."""
    from argparse import Namespace

    from faceret_train.cli import _characters_of

    out = tmp_path / "model"
    args = Namespace(
        source=DEMO / "source_rig.glb",
        source_landmarks=DEMO / "source_landmarks.json",
        source_anim=[DEMO / "source_anim.glb"],
        target=DEMO / "target_rig.glb",
        target_landmarks=None,
        target_anim=[DEMO / "target_anim.glb"],
        out=out,
    )
    source, target = _characters_of(args)
    said = capsys.readouterr().out
    assert "target: no --target-landmarks given: placed the 68 landmarks" in said
    assert "--edit-landmarks target --target-landmarks" in said
    auto = out / "auto_target_landmarks.json"
    assert auto.is_file() and (out / "auto_target_landmarks.png").is_file()
    assert not (out / "auto_source_landmarks.json").exists()
    placed = LandmarkFile.load(auto).indices
    assert target.landmarks[:68].tolist() == placed
    assert target.landmarks_path == str(auto)
    assert source.landmarks_path == str(DEMO / "source_landmarks.json")


needs_shared = pytest.mark.skipif(not NPZ.is_file(), reason="needs ../shared (ICT-FaceKit)")


@needs_shared
def test_ict_other_identity_stylised() -> None:
    """An ICT character of another identity, stylised (native topology: quick to build).
    Measured: 3.5 mm mean, 11.9 mm max (the jaw line), 5.4 mm max without it."""
    from faceret_train.characters.ict import CharacterSpec, build_character
    from faceret_train.characters.ict_import import load_packed

    style = (("wide-mouth", 0.3), ("big-eyes", 0.3), ("long-chin", 0.3))
    ch = build_character(load_packed(NPZ), CharacterSpec(identity_seed=9, stylise=style))
    placement = place_landmarks(ch.mesh)
    err = errors_mm(ch.mesh, placement.indices, ch.landmarks, 10.0)
    assert err.mean() < 4.5, err.round(1)
    assert err[17:].max() < 9.0, err.round(1)
    assert not placement.poor
