"""The procedural demo pair: meshes, landmarks, blendshape semantics, animations, files."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from faceret_train.characters import demo
from faceret_train.core.names import bind_curves

REPO = Path(__file__).resolve().parents[2]
FILES = [
    "source_rig.glb",
    "source_anim.glb",
    "source_test_anim.glb",
    "source_landmarks.json",
    "target_rig.glb",
    "target_anim.glb",
    "target_test_gt.glb",
    "target_landmarks.json",
]


@pytest.fixture(scope="module")
def pair() -> tuple[demo.DemoCharacter, demo.DemoCharacter]:
    return demo.build_character(demo.SOURCE), demo.build_character(demo.TARGET)


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo")
    demo.generate_demo(out)
    return out


def _glb_json(data: bytes) -> tuple[dict[str, Any], bytes]:
    magic, version, total = struct.unpack_from("<III", data, 0)
    assert (magic, version, total) == (0x46546C67, 2, len(data))
    jlen, jtype = struct.unpack_from("<II", data, 12)
    assert jtype == 0x4E4F534A
    blen, btype = struct.unpack_from("<II", data, 20 + jlen)
    assert btype == 0x004E4942
    return json.loads(data[20 : 20 + jlen]), data[28 + jlen : 28 + jlen + blen]


def _floats(doc: dict[str, Any], blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    bv = doc["bufferViews"][acc["bufferView"]]
    assert acc["componentType"] == 5126
    n = acc["count"] * {"SCALAR": 1, "VEC3": 3}[acc["type"]]
    return np.frombuffer(blob, "<f4", n, bv["byteOffset"] + acc.get("byteOffset", 0))


def _delta(ch: demo.DemoCharacter, name: str, points: list[int]) -> np.ndarray:
    return ch.mesh.morph_deltas[demo.BLENDSHAPES.index(name)][np.asarray(ch.landmarks)[points]]


def test_sizes_and_different_topologies(
    pair: tuple[demo.DemoCharacter, demo.DemoCharacter],
) -> None:
    a, b = pair
    assert 3100 <= a.mesh.vertex_count <= 3500
    assert 3000 <= b.mesh.vertex_count <= 3400
    assert a.mesh.vertex_count != b.mesh.vertex_count
    assert a.mesh.triangle_count != b.mesh.triangle_count
    valence_a = np.bincount(np.bincount(a.mesh.edges().ravel()), minlength=12)[:12]
    valence_b = np.bincount(np.bincount(b.mesh.edges().ravel()), minlength=12)[:12]
    assert not np.array_equal(valence_a / valence_a.sum(), valence_b / valence_b.sum())
    # a different shape: B is wider, longer and has a bigger nose
    ext_a = np.ptp(a.mesh.positions, axis=0)
    ext_b = np.ptp(b.mesh.positions, axis=0)
    assert 13.5 < ext_a[0] < 16.5 and 20.5 < ext_a[1] < 24.0
    assert ext_b[0] > ext_a[0] + 1.0 and ext_b[1] > ext_a[1] + 1.5
    nose_a = a.mesh.positions[a.landmarks[30], 2] - a.mesh.positions[a.landmarks[51], 2]
    nose_b = b.mesh.positions[b.landmarks[30], 2] - b.mesh.positions[b.landmarks[51], 2]
    assert nose_b > nose_a + 0.3


@pytest.mark.parametrize("which", [0, 1])
def test_mesh_is_a_clean_manifold_facing_the_viewer(
    pair: tuple[demo.DemoCharacter, demo.DemoCharacter], which: int
) -> None:
    ch = pair[which]
    mesh = ch.mesh
    mesh.validate("demo")
    tri = mesh.triangles
    directed = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)  # consistently oriented manifold
    p = mesh.positions.astype(np.float64)
    n = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    assert (np.linalg.norm(n, axis=1) > 1e-4).all()
    assert (n[:, 2] > 0).mean() > 0.97  # a mask looking toward +Z
    # the mouth slit: lower-lip copies sit on their upper-lip vertex and part under jawOpen
    up, lo = ch.slit[:, 0], ch.slit[:, 1]
    assert len(up) >= 12 and len(set(up.tolist()) | set(lo.tolist())) == 2 * len(up)
    gap = mesh.positions[up] - mesh.positions[lo]  # lips lightly parted at rest
    assert np.abs(gap[:, [0, 2]]).max() < 0.02 and gap[:, 1].min() > 0.005
    assert 0.05 < gap[:, 1].max() < 0.15
    assert len(np.unique(mesh.positions, axis=0)) == mesh.vertex_count
    jaw = mesh.morph_deltas[demo.BLENDSHAPES.index("jawOpen")]
    gap = np.linalg.norm(jaw[lo] - jaw[up], axis=1)
    assert gap.max() > 1.2 and gap.min() > 0.2


@pytest.mark.parametrize("which", [0, 1])
def test_landmarks(pair: tuple[demo.DemoCharacter, demo.DemoCharacter], which: int) -> None:
    ch = pair[which]
    lm = np.asarray(ch.landmarks)
    assert len(lm) == 68 and len(set(lm.tolist())) == 68
    assert lm.min() >= 0 and lm.max() < ch.mesh.vertex_count
    p = ch.mesh.positions[lm]
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    assert np.argmin(y[:17]) == 8  # the chin is the lowest jaw point
    assert x[0] < -5 and x[16] > 5 and abs(x[8]) < 0.5  # point 0 on the subject's right (-X)
    assert (x[17:22] < 0).all() and (x[22:27] > 0).all()  # right brow, left brow
    assert (x[36:42] < 0).all() and (x[42:48] > 0).all()  # right eye, left eye
    assert x[36] < x[39] and x[42] < x[45]  # eye corners in ibug order
    assert np.all(np.diff(x[17:22]) > 0) and np.all(np.diff(x[22:27]) > 0)
    assert np.all(np.diff(y[27:31]) < 0)  # the nose bridge runs down to the tip
    assert np.argmax(z) == 30  # the nose tip sticks out most
    assert np.all(np.diff(x[31:36]) > 0)
    assert y[17:27].min() > y[36:48].max() > y[27:36].min() > y[48:68].max()
    assert x[48] < x[60] < x[64] < x[54] and y[51] > y[62] and y[57] < y[66]
    assert y[48:68].max() > y[8] + 4


def test_same_weights_same_motion(pair: tuple[demo.DemoCharacter, demo.DemoCharacter]) -> None:
    a, b = pair
    for ch in pair:
        chin = _delta(ch, "jawOpen", [8])[0]
        assert -2.5 < chin[1] < -1.0 and chin[2] < 0  # down (and back) by 1-2.5 cm
        assert np.allclose(_delta(ch, "jawOpen", [62]), 0)  # the upper lip stays
        assert _delta(ch, "jawOpen", [66])[0, 1] < -1.0  # the lower lip goes with the jaw
        corner = _delta(ch, "mouthSmile_L", [54, 48])
        assert corner[0, 0] > 0.2 and corner[0, 1] > 0.3 and corner[0, 2] < 0  # up, out, back
        assert np.allclose(corner[1], 0)  # _L is the subject's left, +X
        right = _delta(ch, "mouthSmile_R", [48])[0]
        assert right[0] < -0.2 and right[1] > 0.3
        assert _delta(ch, "mouthFrown_R", [48])[0, 1] < -0.3
        lids = _delta(ch, "eyeBlink_L", [43, 44, 37])
        assert (lids[:2, 1] < -0.4).all() and np.allclose(lids[2], 0)
        assert (_delta(ch, "eyeBlink_R", [37, 38])[:, 1] < -0.4).all()
        assert _delta(ch, "browInnerUp_L", [22])[0, 1] > 0.4
        assert _delta(ch, "browDown_R", [19])[0, 1] < -0.2
        pucker = _delta(ch, "mouthPucker", [48, 54, 51])
        assert pucker[0, 0] > 0.2 and pucker[1, 0] < -0.2 and pucker[2, 2] > 0.5
        funnel = _delta(ch, "mouthFunnel", [62, 66])
        assert funnel[0, 1] > 0.1 and funnel[1, 1] < -0.1
        assert _delta(ch, "jawLeft", [8])[0, 0] > 0.5
        assert _delta(ch, "jawRight", [8])[0, 0] < -0.5
    # similar amounts on both characters (scaled to their size)
    for name, point in [
        ("jawOpen", 8),
        ("mouthSmile_L", 54),
        ("eyeBlink_R", 38),
        ("browInnerUp_R", 21),
    ]:
        da = np.linalg.norm(_delta(a, name, [point]))
        db = np.linalg.norm(_delta(b, name, [point]))
        assert 0.7 < db / da < 1.45, name


def test_blendshape_names_match_arkit(pair: tuple[demo.DemoCharacter, demo.DemoCharacter]) -> None:
    for ch in pair:
        assert ch.mesh.morph_names == demo.BLENDSHAPES
        assert ch.mesh.morph_deltas.shape == (len(demo.BLENDSHAPES), ch.mesh.vertex_count, 3)
    required = ["jawOpen", "mouthSmile_L", "mouthSmile_R", "eyeBlink_L", "eyeBlink_R"]
    required += ["browInnerUp_L", "browInnerUp_R", "mouthPucker", "mouthFunnel"]
    assert set(required) <= set(demo.BLENDSHAPES)
    arkit = ["jawOpen", "eyeBlinkLeft", "mouthSmileRight", "browInnerUp", "cheekPuff"]
    bound = bind_curves(arkit, demo.BLENDSHAPES)
    names = {(arkit[c], demo.BLENDSHAPES[t]) for c, t in bound}
    assert ("eyeBlinkLeft", "eyeBlink_L") in names
    assert ("mouthSmileRight", "mouthSmile_R") in names
    assert {("browInnerUp", "browInnerUp_L"), ("browInnerUp", "browInnerUp_R")} <= names
    assert {("cheekPuff", "cheekPuff_L"), ("cheekPuff", "cheekPuff_R")} <= names


def test_performances() -> None:
    anims = {k: demo.performance(k) for k in ("source", "target", "test")}
    assert {k: a.frame_count for k, a in anims.items()} == {
        "source": 180,
        "target": 135,
        "test": 90,
    }
    for a in anims.values():
        assert a.fps == 30.0 and a.curve_names == demo.BLENDSHAPES
        w = a.weights
        assert w is not None and w.dtype == np.float32
        assert w.min() >= 0.0 and w.max() <= 1.0
        step = np.abs(np.diff(w, axis=0)).max(axis=0)  # smooth curves; blinks are quick
        blinks = [demo.BLENDSHAPES.index(n) for n in ("eyeBlink_L", "eyeBlink_R")]
        assert step[blinks].max() < 0.5 and np.delete(step, blinks).max() < 0.3
        active = w.max(axis=0) > 0.3
        assert active.sum() >= 8
        assert w[:, demo.BLENDSHAPES.index("eyeBlink_L")].max() > 0.85  # everyone blinks
    source, target = anims["source"].weights, anims["target"].weights
    assert source is not None and target is not None
    assert not np.allclose(source[: len(target)], target)  # unpaired content


def test_generated_files(
    generated: Path, pair: tuple[demo.DemoCharacter, demo.DemoCharacter]
) -> None:
    assert sorted(p.name for p in generated.iterdir()) == sorted(FILES)
    assert sum(p.stat().st_size for p in generated.iterdir()) < 4_000_000
    for stem, ch in (("source", pair[0]), ("target", pair[1])):
        lm = json.loads((generated / f"{stem}_landmarks.json").read_text())
        assert lm == {"scheme": "ibug68", "indices": ch.landmarks}
        doc, blob = _glb_json((generated / f"{stem}_rig.glb").read_bytes())
        assert doc["asset"]["generator"] == "faceret" and "animations" not in doc
        gmesh = doc["meshes"][0]
        assert gmesh["extras"]["targetNames"] == demo.BLENDSHAPES
        prim = gmesh["primitives"][0]
        pos = _floats(doc, blob, prim["attributes"]["POSITION"]).reshape(-1, 3)
        np.testing.assert_array_equal(pos, ch.mesh.positions)
        assert len(prim["targets"]) == len(demo.BLENDSHAPES)
    expected = {
        "source_anim.glb": "source",
        "source_test_anim.glb": "test",
        "target_anim.glb": "target",
        "target_test_gt.glb": "test",
    }
    for fname, kind in expected.items():
        doc, blob = _glb_json((generated / fname).read_bytes())
        (anim,) = doc["animations"]
        weights = demo.performance(kind).weights
        assert weights is not None
        out = _floats(doc, blob, anim["samplers"][0]["output"]).reshape(weights.shape)
        np.testing.assert_array_equal(out, weights)
        times = _floats(doc, blob, anim["samplers"][0]["input"])
        np.testing.assert_allclose(times, np.arange(len(weights)) / 30.0, rtol=1e-6)


def test_deterministic(generated: Path, tmp_path: Path) -> None:
    summary = demo.generate_demo(tmp_path)
    assert summary["frames"] == {"source": 180, "target": 135, "test": 90}
    for name in FILES:
        assert (tmp_path / name).read_bytes() == (generated / name).read_bytes(), name


def test_checked_in_demo_is_current(generated: Path) -> None:
    folder = REPO / "models" / "demo"
    if not folder.is_dir():
        pytest.skip("models/demo is not there")
    for name in FILES:
        assert (folder / name).read_bytes() == (generated / name).read_bytes(), (
            f"models/demo/{name} is stale: run python -m faceret_train.demo --out models/demo"
        )


def test_landmark_file_loads(generated: Path) -> None:
    landmarks = pytest.importorskip("faceret_train.core.landmarks")
    lf = landmarks.LandmarkFile.load(generated / "source_landmarks.json")
    assert len(lf.indices) == 68
