"""ICT-FaceKit characters (`make-ict`): identity, stylisation, re-meshing that keeps the mouth and
eye slits, landmarks, GLB output, Live Link Face binding. The shared data tests skip without
../shared; the synthetic slit test always runs."""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from faceret_train.characters.ict import (
    PAIRS,
    CharacterSpec,
    IctCharacter,
    build_character,
    identity_coefficients,
    livelink_unbound,
    output_paths,
    write_character,
)
from faceret_train.characters.remesh import boundary_loops, decimate, edge_stretch, unique_edges
from faceret_train.characters.stylise import (
    PRESETS,
    min_jacobian,
    parse_stylise,
    preset_warp,
    stylise,
)
from faceret_train.cli import main
from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf import load_gltf
from faceret_train.core.landmarks import LandmarkFile

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared"
NPZ = SHARED / "data" / "ict-facekit" / "ict_face.npz"
CSV = SHARED / "data" / "livelinkface" / "alexdjulin" / "facial.csv"


@pytest.fixture(scope="module")
def ict() -> dict[str, np.ndarray]:
    if not NPZ.is_file():
        pytest.skip("shared data (../shared) is absent")
    from faceret_train.characters.ict_import import load_packed

    return load_packed(NPZ)


@pytest.fixture(scope="module")
def dense(ict: dict[str, np.ndarray]) -> IctCharacter:
    return build_character(ict, CharacterSpec(identity_seed=1))


@pytest.fixture(scope="module")
def remeshed(ict: dict[str, np.ndarray]) -> IctCharacter:
    """Benchmark character A: identity seed 1, narrow face, decimated to 3264 vertices."""
    return build_character(ict, PAIRS["benchmark"][0][1])


def test_identity_from_a_seed_is_deterministic(ict: dict[str, np.ndarray]) -> None:
    a = identity_coefficients(CharacterSpec(identity_seed=1), 100)
    assert np.array_equal(a, identity_coefficients(CharacterSpec(identity_seed=1), 100))
    assert not np.allclose(a, identity_coefficients(CharacterSpec(identity_seed=2), 100))
    assert 0.7 < a.std() < 1.3  # N(0, 1)
    explicit = identity_coefficients(CharacterSpec(identity_seed=1, identity=(0.5, -1.0)), 100)
    assert explicit[:2].tolist() == [0.5, -1.0] and not explicit[2:].any()
    assert not identity_coefficients(CharacterSpec(), 100).any()  # the generic neutral
    with pytest.raises(FaceretError, match="101 coefficients"):
        identity_coefficients(CharacterSpec(identity=(0.0,) * 101), 100)

    one = build_character(ict, CharacterSpec(identity_seed=1))
    again = build_character(ict, CharacterSpec(identity_seed=1))
    assert np.array_equal(one.mesh.positions, again.mesh.positions)
    neutral = ict["neutral"][:6706].astype(np.float64)
    expected = neutral + np.tensordot(a, ict["identity_modes"][:, :6706].astype(np.float64), 1)
    np.testing.assert_allclose(one.mesh.positions, expected, atol=1e-5)
    # the expression modes do not depend on identity
    assert np.array_equal(one.mesh.morph_deltas, ict["expression_modes"][:, :6706])


def test_face_areas(ict: dict[str, np.ndarray], dense: IctCharacter) -> None:
    full = build_character(ict, CharacterSpec(identity_seed=1, area="full"))
    assert dense.mesh.vertex_count == 6706 and full.mesh.vertex_count == 9409
    assert dense.mesh.triangles.max() < 6706
    assert dense.mesh.triangle_count == 13120 and full.mesh.triangle_count == 18460
    # narrow: outer rim, mouth, two eyes; full: the same slits and a larger outer rim
    assert [len(x) for x in boundary_loops(dense.mesh.triangles, 6706)] == [138, 74, 42, 42]
    np.testing.assert_array_equal(full.mesh.positions[:6706], dense.mesh.positions)
    with pytest.raises(FaceretError, match="--area"):
        build_character(ict, CharacterSpec(identity_seed=1, area="wide"))


def _styled(dense: IctCharacter, name: str, amount: float) -> tuple[np.ndarray, np.ndarray]:
    rest = dense.mesh.positions.astype(np.float64)
    deltas = dense.mesh.morph_deltas.astype(np.float64)
    return stylise(rest, deltas, dense.landmarks, [(name, amount)])


def test_wide_mouth_moves_the_mouth_corners_apart(dense: IctCharacter) -> None:
    lm = dense.landmarks
    rest = dense.mesh.positions.astype(np.float64)
    deltas = dense.mesh.morph_deltas.astype(np.float64)
    new_rest, new_deltas = _styled(dense, "wide-mouth", 0.25)
    width = np.linalg.norm(rest[lm[54]] - rest[lm[48]])
    new_width = np.linalg.norm(new_rest[lm[54]] - new_rest[lm[48]])
    assert new_width > 1.15 * width
    # the brows and eyes barely move, the nose a little
    brows_eyes = np.r_[17:27, 36:48]
    assert np.abs(new_rest[lm[brows_eyes]] - rest[lm[brows_eyes]]).max() < 0.02
    corner_move = np.linalg.norm(new_rest[lm[54]] - rest[lm[54]])
    assert np.abs(new_rest[lm[27:36]] - rest[lm[27:36]]).max() < 0.3 * corner_move
    # the expressions follow the warped geometry: rest' + delta' = W(rest + delta)
    warp = preset_warp("wide-mouth", 0.25, rest[lm])
    jaw = dense.mesh.morph_names.index("jawOpen")
    np.testing.assert_allclose(new_rest + new_deltas[jaw], warp(rest + deltas[jaw]), atol=1e-9)
    # far from the mouth a blink is unchanged; vertices a target leaves still stay exactly still
    blink = dense.mesh.morph_names.index("eyeBlink_L")
    centre = 0.5 * (rest[lm[48]] + rest[lm[54]])
    far = np.linalg.norm(rest - centre, axis=1) > 2.0 * width
    np.testing.assert_allclose(new_deltas[blink][far], deltas[blink][far], atol=1e-4)
    still = ~np.any(deltas != 0, axis=2)
    assert still.any() and not new_deltas[still].any()
    # the open mouth is still open: the inner lips 62/66 part by about as much as before
    gap = np.linalg.norm((rest + deltas[jaw])[lm[62]] - (rest + deltas[jaw])[lm[66]])
    new_gap = np.linalg.norm(
        (new_rest + new_deltas[jaw])[lm[62]] - (new_rest + new_deltas[jaw])[lm[66]]
    )
    assert 0.9 * gap < new_gap < 1.1 * gap


def test_big_eyes_and_long_chin(dense: IctCharacter) -> None:
    lm = dense.landmarks
    rest = dense.mesh.positions.astype(np.float64)
    eyes, _ = _styled(dense, "big-eyes", 0.2)
    for a, b in ((36, 39), (42, 45), (37, 41), (44, 46)):
        assert np.linalg.norm(eyes[lm[a]] - eyes[lm[b]]) > 1.1 * np.linalg.norm(
            rest[lm[a]] - rest[lm[b]]
        )
    assert np.abs(eyes[lm[48:68]] - rest[lm[48:68]]).max() < 0.01  # the mouth stays
    chin, _ = _styled(dense, "long-chin", 0.25)
    assert chin[lm[8], 1] < rest[lm[8], 1] - 0.5  # the chin goes down...
    assert np.abs(chin[lm[8], [0, 2]] - rest[lm[8], [0, 2]]).max() < 1e-12  # ...only down
    assert np.abs(chin[lm[17:48]] - rest[lm[17:48]]).max() < 1e-9  # above the lips: still
    assert chin[lm[8], 1] - chin[lm[57], 1] < 1.2 * (rest[lm[8], 1] - rest[lm[57], 1])
    # no preset folds space, even at the largest amount, on the rest and the expressions
    points = np.concatenate([rest, (rest + dense.mesh.morph_deltas[::4]).reshape(-1, 3)])
    for name in PRESETS:
        assert min_jacobian(preset_warp(name, 0.6, rest[lm]), points) > 0.5, name


def test_parse_stylise() -> None:
    assert parse_stylise("wide-mouth, long-chin=0.1") == [
        ("wide-mouth", PRESETS["wide-mouth"]),
        ("long-chin", 0.1),
    ]
    with pytest.raises(FaceretError, match="unknown preset 'huge-nose'"):
        parse_stylise("huge-nose")
    with pytest.raises(FaceretError, match="between 0 and"):
        parse_stylise("big-eyes=3")
    with pytest.raises(FaceretError, match="not a number"):
        parse_stylise("big-eyes=lots")


def test_remesh_hits_the_vertex_count_and_keeps_the_slits(
    dense: IctCharacter, remeshed: IctCharacter
) -> None:
    m = remeshed.mesh
    assert abs(m.vertex_count - 3264) <= 0.03 * 3264
    assert m.morph_names == dense.mesh.morph_names
    # a vertex subset: every shape carries over exactly
    src = remeshed.source_vertices
    np.testing.assert_array_equal(m.positions, dense.mesh.positions[src])
    np.testing.assert_array_equal(m.morph_deltas, dense.mesh.morph_deltas[:, src])
    # the same four boundary loops, each new boundary vertex on the same original loop
    old_loops = boundary_loops(dense.mesh.triangles, dense.mesh.vertex_count)
    old_loop_of = {v: i for i, loop in enumerate(old_loops) for v in loop}
    new_loops = boundary_loops(m.triangles, m.vertex_count)
    assert len(new_loops) == 4
    for loop in new_loops:
        owners = {old_loop_of.get(int(src[v]), -1) for v in loop}
        assert len(owners) == 1 and -1 not in owners
        assert len(loop) >= 20
    # mouth open, eyes closed: no edge stretches more than the dense mesh's worst edge (an
    # edge bridging the slit would stretch by far more; its rims touch at rest)
    for pose in ("jawOpen", "eyeBlink"):
        ratio, _ = remeshed.stretch[pose]
        assert ratio <= 1.05 * dense.stretch[pose][0], pose
    # and so across a whole Live Link Face performance
    if CSV.is_file():
        from faceret_train.core.livelink import load_livelink_csv
        from faceret_train.core.names import rig_weights

        anim = load_livelink_csv(CSV)
        assert anim.curve_names is not None and anim.weights is not None
        w = rig_weights(anim.curve_names, anim.weights[::10], m.morph_names)
        worst = []
        for mesh in (dense.mesh, m):
            e = unique_edges(mesh.triangles, mesh.vertex_count)
            frames = mesh.blend(w).astype(np.float64)
            rest = mesh.positions.astype(np.float64)
            length0 = np.linalg.norm(rest[e[:, 0]] - rest[e[:, 1]], axis=1)
            length = np.linalg.norm(frames[:, e[:, 0]] - frames[:, e[:, 1]], axis=2)
            worst.append(float((length / length0).max()))
        assert worst[1] <= 1.05 * worst[0]


def test_remeshed_landmarks_are_distinct_and_in_place(
    dense: IctCharacter, remeshed: IctCharacter
) -> None:
    lm = remeshed.landmarks
    assert lm.shape == (68,) and len(set(lm.tolist())) == 68
    p = remeshed.mesh.positions
    # the landmark vertices are kept: each lands exactly where it was
    np.testing.assert_array_equal(p[lm], dense.mesh.positions[dense.landmarks])
    jaw = p[lm[:17]]
    assert int(np.argmin(jaw[:, 1])) == 8  # the chin is the jaw line's lowest point
    assert p[lm[30], 2] == p[lm].max(axis=0)[2]  # the nose tip is the most forward
    assert np.all(p[lm[0:8], 0] < 0) and np.all(p[lm[9:17], 0] > 0)  # right, left sides
    assert p[lm[48], 0] < p[lm[51], 0] < p[lm[54], 0]  # mouth corners either side
    assert p[lm[19], 1] > p[lm[37], 1] > p[lm[30], 1] > p[lm[51], 1] > p[lm[8], 1]
    everything = LandmarkFile(indices=lm.tolist()).landmarks88(p, "remeshed")
    assert len(set(everything.tolist())) == 88


def test_glb_round_trip_and_determinism(remeshed: IctCharacter, tmp_path: Path) -> None:
    glb, lm_file = write_character(remeshed, tmp_path / "a")
    assert (glb, lm_file) == output_paths(tmp_path / "a.glb")
    mesh, animations = load_gltf(glb)
    assert animations == []
    np.testing.assert_array_equal(mesh.positions, remeshed.mesh.positions)
    np.testing.assert_array_equal(mesh.triangles, remeshed.mesh.triangles)
    assert mesh.morph_names == remeshed.mesh.morph_names and len(mesh.morph_names) == 53
    np.testing.assert_array_equal(mesh.morph_deltas, remeshed.mesh.morph_deltas)
    data = json.loads(lm_file.read_text())
    assert data == {"scheme": "ibug68", "indices": remeshed.landmarks.tolist()}
    again, _ = write_character(remeshed, tmp_path / "again" / "a")
    assert again.read_bytes() == glb.read_bytes()  # the same character gives the same bytes


def test_livelink_curves_drive_the_rig(dense: IctCharacter) -> None:
    if not CSV.is_file():
        pytest.skip("no Live Link Face recordings")
    header = CSV.read_text().splitlines()[0].split(",")
    from faceret_train.core.livelink import is_rotation

    curves = [h for h in header[2:] if not is_rotation(h)]
    assert len(curves) == 52
    assert livelink_unbound(dense.mesh.morph_names, curves) == ["TongueOut"]


def test_make_ict_command(ict: dict[str, np.ndarray], tmp_path: Path, capsys) -> None:  # noqa: ANN001
    out = tmp_path / "chars" / "seed3"
    main(["make-ict", "--npz", str(NPZ), "--identity-seed", "3", "--quiet", "--out", str(out)])
    text = capsys.readouterr().out
    assert "seed3: 6706 vertices" in text and "jawOpen = 1" in text
    first = (tmp_path / "chars" / "seed3.glb").read_bytes()
    main(["make-ict", "--npz", str(NPZ), "--identity-seed", "3", "--quiet", "--out", str(out)])
    assert (tmp_path / "chars" / "seed3.glb").read_bytes() == first  # deterministic
    assert sorted(p.name for p in (tmp_path / "chars").iterdir()) == [
        "seed3.glb",
        "seed3_landmarks.json",
    ]
    for argv, message in [
        (["--out", str(out)], "--identity-seed"),
        (["--identity-seed", "1", "--vertices", "7000", "--out", str(out)], "only decimates"),
        (["--identity", "1,x", "--out", str(out)], "--identity"),
        (["--identity-seed", "1", "--stylise", "tiny-ears", "--out", str(out)], "tiny-ears"),
    ]:
        with pytest.raises(SystemExit):
            main(["make-ict", "--npz", str(NPZ), "--quiet", *argv])
        assert message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(
            [
                "make-ict",
                "--npz",
                str(tmp_path / "gone.npz"),
                "--identity-seed",
                "1",
                "--out",
                str(out),
            ]
        )
    assert "gone.npz" in capsys.readouterr().err


def test_pairs_are_as_documented() -> None:
    (a_name, a), (b_name, b) = PAIRS["benchmark"]
    assert (a_name, a.identity_seed, a.area, a.vertices, a.stylise) == (
        "benchmark_a",
        1,
        "narrow",
        3264,
        (),
    )
    assert (b_name, b.identity_seed, b.area, b.vertices) == ("benchmark_b", 2, "narrow", 3165)
    assert {name for name, _ in b.stylise} == {"wide-mouth", "big-eyes", "long-chin"}
    (_, ea), (_, eb) = PAIRS["easy"]
    assert (ea.identity_seed, eb.identity_seed, ea.vertices, eb.vertices) == (1, 2, None, None)
    assert replace(ea, identity_seed=2) == eb


def _faceret_bin() -> Path | None:
    for c in (
        os.environ.get("FACERET_BIN", ""),
        str(REPO / "target" / "debug" / "faceret"),
        os.path.join(os.environ.get("CARGO_TARGET_DIR", "/nonexistent"), "debug", "faceret"),
    ):
        if c and Path(c).is_file():
            return Path(c)
    return None


def test_rust_cli_reads_the_remeshed_rig(remeshed: IctCharacter, tmp_path: Path) -> None:
    binary = _faceret_bin()
    if binary is None:
        pytest.skip("the faceret CLI is not built (cargo build -p faceret-cli)")
    glb, lm_file = write_character(remeshed, tmp_path / "a")
    inspect = subprocess.run(
        [str(binary), "inspect", str(glb), "--json"], capture_output=True, text=True, check=False
    )
    assert inspect.returncode == 0, inspect.stderr
    info = json.loads(inspect.stdout)
    assert info["vertices"] == remeshed.mesh.vertex_count
    tables = subprocess.run(
        [str(binary), "tables", str(glb), "--landmarks", str(lm_file), "--json"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert tables.returncode == 0, tables.stderr
    assert len(json.loads(tables.stdout)["landmarks"]) == 88


def slit_sheet(columns: int = 31, rows: int = 21, slit: tuple[int, int] = (6, 24)):  # noqa: ANN201
    """A flat sheet with a horizontal slit across its middle row: the rims are distinct
    vertices 0.01 apart (touching, like closed lips), joined only at the two corners.
    Returns (rest, open pose, triangles, upper rim, lower rim)."""
    xs, ys = np.meshgrid(np.linspace(-2, 2, columns), np.linspace(-1.5, 1.5, rows))
    rest = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    index = np.arange(xs.size).reshape(rows, columns)
    mid = rows // 2
    lower = index.copy()
    extra = {}
    for c in range(slit[0] + 1, slit[1]):
        extra[c] = rest.shape[0] + len(extra)
        lower[mid, c] = extra[c]
    rim = rest[[index[mid, c] for c in extra]]
    rest = np.concatenate([rest, rim - [0.0, 0.01, 0.0]])  # the lower rim, 0.01 below
    tris = []
    for r in range(rows - 1):
        grid = lower if r < mid else index  # rows below the slit use the lower rim
        for c in range(columns - 1):
            a, b = grid[r, c], grid[r, c + 1]
            d, e = grid[r + 1, c], grid[r + 1, c + 1]
            tris += [[a, b, e], [a, e, d]]
    open_pose = rest.copy()
    below = np.zeros(rest.shape[0], bool)
    below[lower[:mid].ravel()] = True
    below[list(extra.values())] = True
    bump = np.exp(-0.5 * (rest[:, 0] / 0.9) ** 2) * np.exp(-0.5 * (rest[:, 1] / 1.0) ** 2)
    open_pose[below, 1] -= 0.6 * bump[below]
    upper_rim = [index[mid, c] for c in extra]
    return rest, open_pose, np.array(tris), set(upper_rim), set(extra.values())


def test_decimation_never_bridges_a_touching_slit() -> None:
    rest, open_pose, tris, upper, lower = slit_sheet()
    v = rest.shape[0]
    assert len(boundary_loops(tris, v)) == 2  # the outer rim and the slit
    target = v // 3
    dec = decimate(np.stack([rest, open_pose]), tris, target)
    assert dec.vertex_count == target
    kept = dec.kept
    for a, b in unique_edges(dec.triangles, dec.vertex_count).tolist():
        ends = {int(kept[a]), int(kept[b])}
        assert not (ends & upper and ends & lower), "an edge bridges the slit"
    ratio, _ = edge_stretch(rest[kept], open_pose[kept], dec.triangles)
    dense_ratio, _ = edge_stretch(rest, open_pose, tris)
    assert ratio <= dense_ratio * 1.05
    # what the check guards against: triangles bridging the slit (lips joined at rest) tear
    # when it opens
    up, low = sorted(upper), sorted(lower)
    bridges = [[up[i + 1], up[i], low[i]] for i in range(len(up) - 1)]
    bad_ratio, _ = edge_stretch(rest, open_pose, np.concatenate([tris, bridges]))
    assert bad_ratio > 10 * dense_ratio
    assert len(boundary_loops(dec.triangles, dec.vertex_count)) == 2
    # deterministic, and a seed gives another topology of the same size
    again = decimate(np.stack([rest, open_pose]), tris, target)
    assert np.array_equal(again.kept, dec.kept) and np.array_equal(again.triangles, dec.triangles)
    other = decimate(np.stack([rest, open_pose]), tris, target, seed=5)
    assert other.vertex_count == target and not np.array_equal(other.kept, dec.kept)
    # protected vertices stay
    keep = np.array([0, 5, v - 1])
    assert set(decimate(rest, tris, target, protected=keep).kept.tolist()) >= set(keep.tolist())


def test_decimation_errors() -> None:
    rest, _, tris, _, _ = slit_sheet(9, 7, (2, 6))
    with pytest.raises(FaceretError, match="not between"):
        decimate(rest, tris, rest.shape[0] + 1)
    with pytest.raises(FaceretError, match="protected"):
        decimate(rest, tris, 10, protected=np.arange(20))
    with pytest.raises(FaceretError, match="belong to no triangle"):
        decimate(np.concatenate([rest, [[9.0, 9.0, 9.0]]]), tris, 20)
    with pytest.raises(FaceretError, match="no valid collapse"):
        decimate(rest, tris, 3)


def test_expression_style_mixes_the_rigs_own_shapes() -> None:
    from faceret_train.characters.expression_style import (
        PRESETS,
        parse_expression_style,
        style_matrix,
    )

    names = ["jawOpen", "mouthFunnel", "mouthLowerDown_L", "mouthLowerDown_R", "eyeBlink_L"]
    m = style_matrix(names, [("wide-jaw", 1.0)])
    assert m[0].tolist() == [1.3, 0.35, 0.25, 0.25, 0.0]  # jawOpen ← the preset's mix
    assert np.array_equal(m[1:], np.eye(5)[1:])  # every other shape unchanged
    half = style_matrix(names, [("wide-jaw", 0.5)])
    assert np.allclose(half, 0.5 * (np.eye(5) + m))
    assert parse_expression_style("wide-jaw,high-smile=0.5") == [
        ("wide-jaw", 1.0),
        ("high-smile", 0.5),
    ]
    assert set(PRESETS) == {"wide-jaw", "high-smile", "strong-blink", "big-brows"}
    with pytest.raises(FaceretError, match="unknown preset"):
        parse_expression_style("wide-nose")
    with pytest.raises(FaceretError, match="no shape mouthSmile_L"):
        style_matrix(names, [("high-smile", 1.0)])


def test_hard_pairs_are_as_documented() -> None:
    (_, sa), (_, sb) = PAIRS["style"]
    assert sa.identity_seed != sb.identity_seed and sa.vertices != sb.vertices
    assert sb.area == "full" and len(sb.expression_style) == 4 and sb.stylise
    (_, fa), (_, fb) = PAIRS["floating"]
    assert fb.floating_pieces and not fa.floating_pieces
    (_, ha), (_, hb) = PAIRS["heldout"]
    assert hb.floating_pieces and hb.expression_style and ha.area == "full"


def test_floating_pieces_are_separate_and_move_with_their_skin(
    ict: dict[str, np.ndarray],
) -> None:
    from faceret_train.core.region import vertex_components

    spec = CharacterSpec(identity_seed=4, vertices=2500, seed=1, floating_pieces=True)
    ch = build_character(ict, spec)
    plain = build_character(ict, replace(spec, floating_pieces=False))
    v = plain.mesh.vertex_count
    assert ch.mesh.vertex_count > v + 100
    labels = vertex_components(ch.mesh)
    skin = set(labels[:v].tolist())
    assert not skin & set(labels[v:].tolist())  # no strip shares a vertex with the skin
    copied = ch.source_vertices[v:]
    where = {int(s): i for i, s in enumerate(plain.source_vertices)}
    rows = np.array([where[int(s)] for s in copied])
    assert np.array_equal(ch.mesh.morph_deltas[:, v:], plain.mesh.morph_deltas[:, rows])


def test_expression_style_changes_the_shapes_not_the_rest(ict: dict[str, np.ndarray]) -> None:
    base = CharacterSpec(identity_seed=4)
    plain = build_character(ict, base)
    styled = build_character(ict, replace(base, expression_style=(("wide-jaw", 1.0),)))
    assert np.array_equal(plain.mesh.positions, styled.mesh.positions)
    jaw = plain.mesh.morph_names.index("jawOpen")
    blink = plain.mesh.morph_names.index("eyeBlink_L")
    assert not np.allclose(plain.mesh.morph_deltas[jaw], styled.mesh.morph_deltas[jaw])
    assert np.array_equal(plain.mesh.morph_deltas[blink], styled.mesh.morph_deltas[blink])
