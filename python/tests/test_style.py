"""Learning the target's own style from unpaired frames, and decoding that never explodes, on
faceret's own procedural characters (no ../shared needed):

- a target whose expressions are the demo target's with other amplitudes (a wider jaw, a
  smaller smile, a stronger brow raise): trained on a different random take than the source,
  `moments` alignment retargets a third take closer to the truth than the similarity does;
- a target with floating strips in its face mesh: every shape alone at 1.0, mapped from the
  source, stays within 2× the target's largest training motion, and each strip vertex moves no
  more than the surface it sits on;
- `fit` warns when the decoder amplifies."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from faceret_train.characters.demo import BLENDSHAPES, FPS
from faceret_train.characters.floating_pieces import add_floating_pieces
from faceret_train.core.gltf_write import glb_bytes
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.mesh import Animation, Mesh
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import Character, CharacterData, Standardisation, load_character
from faceret_train.methods.align import (
    AlignConfig,
    fit_alignment,
    narrow_take_warnings,
    similarity_matrix,
)
from faceret_train.methods.anchored import (
    AnchoredConfig,
    fit_anchored,
    fit_decoder,
    floating_attachment,
    frame_between,
    landmark_motion,
)

DEMO = REPO_ROOT / "models" / "demo"
STYLE = {"jawOpen": 1.5, "mouthSmile_L": 0.6, "mouthSmile_R": 0.6, "browInnerUp_L": 1.6}


def random_take(seed: int, frames: int) -> np.ndarray:
    """(F, 18) smooth random weights: each shape a few sin² humps, several at once."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / FPS
    w = np.zeros((frames, len(BLENDSHAPES)))
    for k in range(len(BLENDSHAPES)):
        for _ in range(max(1, int(frames / FPS / 3))):
            start, dur = rng.uniform(0, t[-1]), rng.uniform(0.3, 1.5)
            x = np.clip((t - start) / dur, 0.0, 1.0)
            w[:, k] += rng.uniform(0.2, 1.0) * np.sin(np.pi * x) ** 2
    return np.clip(w, 0.0, 1.0).astype(np.float32)


def styled(mesh: Mesh, gains: dict[str, float]) -> Mesh:
    deltas = mesh.morph_deltas.copy()
    for name, gain in gains.items():
        deltas[mesh.morph_names.index(name)] *= gain
    return replace(mesh, morph_deltas=deltas)


def data_of(ch: Character, weights: np.ndarray) -> CharacterData:
    """The character's frames of `weights`, every fifth frame held out as its test split."""
    frames = ch.mesh.blend(weights).astype(np.float32)
    idx = np.arange(frames.shape[0])
    test = idx[idx % 5 == 4]
    train = idx[idx % 5 != 4]
    return CharacterData(
        character=ch,
        anim_paths=[],
        frames=frames,
        train_idx=train,
        test_idx=test,
        norm=Standardisation.fit(frames[train], 0.01),
    )


@pytest.fixture(scope="module")
def demo_pair() -> tuple[Character, Character]:
    a = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    b = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    return a, b


def _retarget_error(a: Character, b: Character, dec, t: np.ndarray, weights: np.ndarray) -> float:
    src = a.mesh.blend(weights)
    truth = b.mesh.blend(weights).astype(np.float64) - b.mesh.positions[None]
    pred = dec.displacement(landmark_motion(src, a) @ t.T).reshape(truth.shape)
    return float(np.linalg.norm(pred - truth, axis=2).mean())


def test_moments_alignment_learns_the_targets_amplitudes(
    demo_pair: tuple[Character, Character],
) -> None:
    a, plain_b = demo_pair
    b = Character.from_mesh("styled", styled(plain_b.mesh, STYLE), plain_b.landmarks)
    data_a, data_b = data_of(a, random_take(1, 1800)), data_of(b, random_take(2, 1800))
    dec_b = fit_decoder(data_b, AnchoredConfig())
    s, r = frame_between(a, b)
    turn_ab, turn_ba = similarity_matrix(s, r, 88), similarity_matrix(1 / s, r.T, 88)
    codes_a = landmark_motion(data_a.train, a)
    codes_b = landmark_motion(data_b.train, b)
    errors = {}
    for method in ("similarity", "moments"):
        al = fit_alignment(codes_a, codes_b, turn_ab, turn_ba, AlignConfig(method=method))
        errors[method] = _retarget_error(a, b, dec_b, al.a_to_b, random_take(3, 600))
    print(errors)
    assert errors["moments"] < 0.8 * errors["similarity"]


def test_moments_alignment_keeps_the_similarity_without_evidence(
    demo_pair: tuple[Character, Character],
) -> None:
    """Too few frames to check a correction: the similarity, unchanged."""
    a, b = demo_pair
    codes_a = landmark_motion(a.mesh.blend(random_take(1, 60)), a)
    codes_b = landmark_motion(b.mesh.blend(random_take(2, 60)), b)
    s, r = frame_between(a, b)
    turn = similarity_matrix(s, r, 88)
    al = fit_alignment(codes_a, codes_b, turn, turn.T, AlignConfig(method="moments"))
    assert np.allclose(al.a_to_b, turn)
    assert "too few frames" in al.report["a_to_b"]["note"]


def floating_target(b: Character) -> Character:
    lm68 = b.landmarks[:68]
    rest, tris, deltas, copies = add_floating_pieces(
        b.mesh.positions, b.mesh.triangles, b.mesh.morph_deltas, lm68
    )
    mesh = Mesh(
        positions=rest.astype(np.float32),
        triangles=tris,
        morph_names=list(b.mesh.morph_names),
        morph_deltas=deltas.astype(np.float32),
    )
    lm = LandmarkFile(indices=[int(i) for i in lm68]).landmarks88(mesh.positions, "floating")
    return Character.from_mesh("floating", mesh, lm)


def test_decoder_is_bounded_and_floating_pieces_follow_their_surface(
    demo_pair: tuple[Character, Character],
) -> None:
    a, plain_b = demo_pair
    b = floating_target(plain_b)
    floating, where = floating_attachment(b)
    assert floating.size > 100 and where is not None
    data_b = data_of(b, random_take(2, 900))
    dec = fit_decoder(data_b, AnchoredConfig())
    assert dec.report["floating_vertices"] == floating.size
    bound = dec.bound
    assert bound == pytest.approx(2 * dec.report["max_training_motion"])
    s, r = frame_between(a, b)
    t = similarity_matrix(s, r, 88)
    # every shape of A alone at 1.0, and ten times that (far outside anything B showed)
    shapes = np.eye(len(a.mesh.morph_names), dtype=np.float32)
    for gain in (1.0, 10.0):
        src = a.mesh.blend(gain * shapes)
        d = dec.displacement(landmark_motion(src, a) @ t.T).reshape(src.shape[0], -1, 3)
        lengths = np.linalg.norm(d, axis=2)
        assert lengths.max() < bound
        surface = lengths[:, where.vertices].max(axis=2)  # (shapes, floating)
        assert (lengths[:, floating] <= surface + 1e-6).all()


def _write_take(path: Path, mesh: Mesh, weights: np.ndarray, name: str) -> Path:
    anim = Animation(name=name, fps=FPS, curve_names=list(mesh.morph_names), weights=weights)
    path.write_bytes(glb_bytes(mesh, [anim], name=name, sparse_targets=True))
    return path


def test_fit_warns_when_the_decoder_amplifies(
    tmp_path: Path, demo_pair: tuple[Character, Character]
) -> None:
    """B trained on barely-moving frames (and not on its rig's own poses): A's motion would
    take it far past its own range."""
    a, b = demo_pair
    src = _write_take(tmp_path / "a.glb", a.mesh, random_take(1, 300), "a")
    tgt = _write_take(tmp_path / "b.glb", b.mesh, 0.05 * random_take(2, 300), "b")
    warnings: list[str] = []
    state = fit_anchored(
        source=a,
        source_anims=[src],
        target=b,
        target_anims=[tgt],
        out_dir=tmp_path / "bundle",
        config=replace(AnchoredConfig(), align="similarity", rig_poses=0),
        progress=False,
        warn=warnings.append,
    )
    summary = state["summary"]
    assert summary["amplification"]["a_to_b"]["ratio"] > 2.0
    assert any("A → B: the decoder amplifies" in w for w in warnings)


def test_fit_warns_when_the_targets_takes_are_narrower(
    tmp_path: Path, demo_pair: tuple[Character, Character]
) -> None:
    """B trained on a take a third as wide as A's: `moments` cannot tell that from style,
    so `fit` says so (and names the way out); equally wide takes give no warning."""
    a, b = demo_pair
    src = _write_take(tmp_path / "a.glb", a.mesh, random_take(1, 300), "a")
    runs = {}
    for name, amplitude in (("narrow", 0.3), ("wide", 1.0)):
        tgt = _write_take(tmp_path / f"{name}.glb", b.mesh, amplitude * random_take(2, 300), "b")
        warnings: list[str] = []
        fit_anchored(
            source=a,
            source_anims=[src],
            target=b,
            target_anims=[tgt],
            out_dir=tmp_path / name,
            config=replace(AnchoredConfig(), align="moments"),
            progress=False,
            warn=warnings.append,
        )
        runs[name] = [w for w in warnings if "training takes move" in w]
    assert any(w.startswith("A → B: B's training takes") for w in runs["narrow"]), runs
    assert "--align similarity" in runs["narrow"][0]
    assert runs["wide"] == []


def test_narrow_take_warnings_read_the_clipped_ratios() -> None:
    clipped = {"a_to_b": {"amplitude_ratio_range": [0.5, 1.2]}}
    assert len(narrow_take_warnings(clipped, 2.0)) == 1
    assert narrow_take_warnings({"a_to_b": {"amplitude_ratio_range": [0.6, 2.0]}}, 2.0) == []
    assert narrow_take_warnings({"method": "similarity"}, 2.0) == []
    both = {
        "a_to_b": {"amplitude_ratio_range": [0.5, 1]},
        "b_to_a": {"amplitude_ratio_range": [0.5, 1]},
    }
    assert [w[:6] for w in narrow_take_warnings(both, 2.0)] == ["A → B:", "B → A:"]


def test_rig_poses_teach_the_decoder_each_shape_alone(
    demo_pair: tuple[Character, Character],
) -> None:
    """Trained on a performance alone, B's decoder mixes up shapes that move together; with
    its rig's own poses it decodes each shape alone far better (A's shapes mapped to B)."""
    a, b = demo_pair
    take = random_take(2, 600)
    names = list(BLENDSHAPES)
    for left, right in (("eyeBlink_L", "eyeBlink_R"), ("mouthSmile_L", "mouthSmile_R")):
        take[:, names.index(right)] = take[:, names.index(left)]  # always together
    take[:, names.index("mouthFunnel")] = 0.8 * take[:, names.index("jawOpen")]
    data_b = data_of(b, take)
    s, r = frame_between(a, b)
    t = similarity_matrix(s, r, 88)
    shapes = np.eye(len(a.mesh.morph_names), dtype=np.float32)
    errors = {}
    for poses in (0, 4):
        dec = fit_decoder(data_b, replace(AnchoredConfig(), rig_poses=poses))
        errors[poses] = _retarget_error(a, b, dec, t, shapes)
    print(errors)
    assert errors[4] < 0.8 * errors[0]
