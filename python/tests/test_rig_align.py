"""Retargeting through the two characters' rigs (issue 16), on faceret's own procedural
characters (no ../shared needed):

- shape names across conventions (ARKit camelCase, ICT `_L`/`_R`, `blendShape1.` prefixes)
  and a shape one rig splits into halves;
- motion matching pairs the shapes with no names at all (B's names replaced and shuffled);
- `--match auto` trusts a name only where the motion does not contradict it;
- `--align rig` retargets each shape alone and a performance onto B's *own* shapes (a target
  whose shapes are re-authored, not a warp of the source's) far closer than the similarity
  or the moment alignment, and `auto` picks it — falling back to `moments` without a rig;
- the soft pairing pairs a rig whose left and right halves are one shape."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from test_cross_rust import faceret_bin
from test_style import _write_take, data_of, random_take

from faceret_train.characters.demo import BLENDSHAPES
from faceret_train.core.gltf import load_gltf
from faceret_train.core.gltf_write import glb_bytes
from faceret_train.core.livelink import load_livelink_csv
from faceret_train.core.names import canonical_name
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import Character, load_character
from faceret_train.methods.align import AlignConfig, fit_alignment, similarity_matrix
from faceret_train.methods.anchored import (
    AnchoredConfig,
    alignment_lines,
    fit_anchored,
    fit_decoder,
    frame_between,
    landmark_motion,
)
from faceret_train.methods.rig_match import (
    MatchConfig,
    match_rigs,
    name_pairs,
)

DEMO = REPO_ROOT / "models" / "demo"


@pytest.fixture(scope="module")
def demo_pair() -> tuple[Character, Character]:
    a = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    b = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    return a, b


def with_rig(ch: Character, names: list[str], deltas: np.ndarray, label: str) -> Character:
    mesh = replace(ch.mesh, morph_names=list(names), morph_deltas=deltas.astype(np.float32))
    return Character.from_mesh(label, mesh, ch.landmarks)


def reauthored(b: Character) -> Character:
    """B's shapes re-authored by its own artist: a jaw that also funnels the lips, a smile
    that lifts with the cheek puff, a blink that squeezes the brow — B moves in its own way,
    not as a warp of A, and the same weights still make a true pair."""
    names = list(b.mesh.morph_names)
    d = b.mesh.morph_deltas.astype(np.float64).copy()
    mix = {
        "jawOpen": {"jawOpen": 1.4, "mouthFunnel": 0.5},
        "mouthSmile_L": {"mouthSmile_L": 0.7, "cheekPuff_L": 0.4},
        "mouthSmile_R": {"mouthSmile_R": 0.7, "cheekPuff_R": 0.4},
        "eyeBlink_L": {"eyeBlink_L": 1.0, "browDown_L": 0.5},
        "eyeBlink_R": {"eyeBlink_R": 1.0, "browDown_R": 0.5},
    }
    out = d.copy()
    for name, parts in mix.items():
        out[names.index(name)] = sum(w * d[names.index(k)] for k, w in parts.items())
    return with_rig(b, names, out, "reauthored")


def opaque(b: Character, seed: int = 3) -> tuple[Character, list[int]]:
    """B with every target renamed `shape_NN`, in shuffled order; and where each of B's
    original targets went."""
    order = np.random.default_rng(seed).permutation(len(b.mesh.morph_names))
    deltas = b.mesh.morph_deltas[order]
    where = [int(np.flatnonzero(order == i)[0]) for i in range(order.size)]
    names = [f"shape_{k:02d}" for k in range(order.size)]
    return with_rig(b, names, deltas, "opaque"), where


def turn_of(a: Character, b: Character) -> tuple[np.ndarray, np.ndarray]:
    s, r = frame_between(a, b)
    return similarity_matrix(s, r, 88), similarity_matrix(1 / s, r.T, 88)


def test_names_are_one_across_conventions() -> None:
    for spelling in ("blendShape1.jawOpen", "shapes.JawOpen", "jaw_open", "JawOpen", "jawOpen"):
        assert canonical_name(spelling) == "jawopen", spelling
    assert (
        canonical_name("eyeBlink_L")
        == canonical_name("EyeBlinkLeft")
        == canonical_name("mesh.eyeBlinkLeft")
    )
    assert canonical_name("eyeBlink_L") != canonical_name("eyeBlink_R")
    ict = ["browInnerUp_L", "browInnerUp_R", "jawOpen", "eyeBlink_L", "tongueUp"]
    arkit = ["BrowInnerUp", "JawOpen", "EyeBlinkLeft", "EyeBlinkRight"]
    pairs = {label: (wa.tolist(), wb.tolist()) for wa, wb, label in name_pairs(ict, arkit)}
    assert pairs["BrowInnerUp"] == ([1, 1, 0, 0, 0], [1, 0, 0, 0])  # the two halves: one shape
    assert pairs["jawOpen"] == ([0, 0, 1, 0, 0], [0, 1, 0, 0])
    assert pairs["eyeBlink_L"] == ([0, 0, 0, 1, 0], [0, 0, 1, 0])
    assert len(pairs) == 3  # eyeBlinkRight and tongueUp have no partner


def test_motion_pairs_the_shapes_without_names(demo_pair: tuple[Character, Character]) -> None:
    a, b = demo_pair
    hidden, where = opaque(reauthored(b))
    turn_ab, _ = turn_of(a, hidden)
    match = match_rigs(a, hidden, turn_ab, MatchConfig(mode="auto"))
    assert match.report["by_names"] == 0  # nothing to go by but the motion
    paired = {int(np.argmax(p.a)): int(np.argmax(p.b)) for p in match.pairs}
    right = [i for i, j in paired.items() if where[i] == j]
    print(match.report["pair_list"])
    assert len(right) >= len(BLENDSHAPES) - 2, match.report["pair_list"]
    assert all(p.cosine >= 0.5 for p in match.pairs)
    # with the names kept, the report says how far motion alone agrees with them
    named = match_rigs(a, reauthored(b), turn_ab, MatchConfig(mode="auto"))
    agreement = named.report["names_agreement"]
    assert agreement["named"] == len(BLENDSHAPES)
    assert agreement["agree"] == len(right)


def test_auto_trusts_a_name_only_where_the_motion_agrees(
    demo_pair: tuple[Character, Character],
) -> None:
    """B's jawOpen and browInnerUp_L swap names (a mislabelled rig): `names` pairs them
    wrongly, `auto` sees their motions point elsewhere and pairs them by motion."""
    a, b = demo_pair
    names = list(b.mesh.morph_names)
    i, j = names.index("jawOpen"), names.index("browInnerUp_L")
    names[i], names[j] = names[j], names[i]
    swapped = with_rig(b, names, b.mesh.morph_deltas, "swapped")
    turn_ab, _ = turn_of(a, swapped)
    auto = match_rigs(a, swapped, turn_ab, MatchConfig(mode="auto"))
    assert len(auto.report["names_distrusted"]) == 2, auto.report["names_distrusted"]
    by_motion = {
        int(np.argmax(p.a)): int(np.argmax(p.b)) for p in auto.pairs if p.source == "motion"
    }
    a_names = list(a.mesh.morph_names)
    assert by_motion[a_names.index("jawOpen")] == i  # A's jaw is B's jaw, whatever its name
    assert by_motion[a_names.index("browInnerUp_L")] == j
    wrong = match_rigs(a, swapped, turn_ab, MatchConfig(mode="names"))
    assert wrong.report["by_motion"] == 0 and wrong.report["names_distrusted"] == []


@pytest.mark.parametrize("match", ["names", "motion"])
def test_rig_alignment_retargets_onto_the_targets_own_shapes(
    demo_pair: tuple[Character, Character], match: str
) -> None:
    a, plain_b = demo_pair
    b = reauthored(plain_b)
    if match == "motion":
        b, _ = opaque(b)  # truth stays the same weights: the shapes only moved in the list
    data_a, data_b = data_of(a, random_take(1, 900)), data_of(b, random_take(2, 900))
    dec_b = fit_decoder(data_b, AnchoredConfig())
    turn_ab, turn_ba = turn_of(a, b)
    codes_a, codes_b = landmark_motion(data_a.train, a), landmark_motion(data_b.train, b)
    rig = match_rigs(a, b, turn_ab, MatchConfig(mode=match))
    shapes = np.eye(len(a.mesh.morph_names), dtype=np.float32)
    take = random_take(3, 300)
    if match == "motion":  # the same weights on B's shuffled targets
        _, where = opaque(reauthored(plain_b))
        reorder = np.zeros((len(where), len(where)), np.float32)
        reorder[np.arange(len(where)), where] = 1.0
    else:
        reorder = np.eye(len(BLENDSHAPES), dtype=np.float32)
    per_shape, performance = {}, {}
    for method in ("similarity", "moments", "rig"):
        al = fit_alignment(
            codes_a, codes_b, turn_ab, turn_ba, AlignConfig(method=method), match=rig
        )
        per_shape[method] = _b_error(a, b, al.a_to_b, dec_b, shapes, reorder)
        performance[method] = _b_error(a, b, al.a_to_b, dec_b, take, reorder)
    print(per_shape, performance)
    assert per_shape["rig"] < 0.5 * min(per_shape["similarity"], per_shape["moments"])
    assert performance["rig"] < 0.5 * min(performance["similarity"], performance["moments"])


def _b_error(
    a: Character, b: Character, t_ab: np.ndarray, dec_b, weights: np.ndarray, reorder: np.ndarray
) -> float:  # noqa: ANN001
    """`_errors` with B's truth the same weights on B's targets in B's order."""
    truth = b.mesh.blend(weights @ reorder).astype(np.float64) - b.mesh.positions[None]
    codes = landmark_motion(a.mesh.blend(weights), a) @ t_ab.T
    pred = dec_b.displacement(codes).reshape(truth.shape)
    return float(np.linalg.norm(pred - truth, axis=2).mean())


def test_auto_uses_the_rigs_and_says_so(
    tmp_path: Path, demo_pair: tuple[Character, Character]
) -> None:
    a, b = demo_pair
    src = _write_take(tmp_path / "a.glb", a.mesh, random_take(1, 300), "a")
    tgt = _write_take(tmp_path / "b.glb", b.mesh, random_take(2, 300), "b")
    state = fit_anchored(
        source=a,
        source_anims=[src],
        target=b,
        target_anims=[tgt],
        out_dir=tmp_path / "auto",
        config=AnchoredConfig(),
        progress=False,
    )
    summary = state["summary"]
    report = summary["alignment"]
    assert report["method"] == "rig" and "both characters have rigs" in report["why"]
    lines = alignment_lines(report)
    assert lines[0].startswith("alignment: rig (both characters have rigs: 18 shape pairs")
    assert "18 by names" in lines[1] and "agrees with the names on" in lines[1]


def test_auto_falls_back_to_moments_without_a_rig(
    demo_pair: tuple[Character, Character],
) -> None:
    a, b = demo_pair
    codes_a = landmark_motion(a.mesh.blend(random_take(1, 300)), a)
    codes_b = landmark_motion(b.mesh.blend(random_take(2, 300)), b)
    turn_ab, turn_ba = turn_of(a, b)
    al = fit_alignment(codes_a, codes_b, turn_ab, turn_ba, AlignConfig(), match=None)
    assert al.report["method"] == "moments"
    assert "no morph targets" in al.report["why"]
    with pytest.raises(Exception, match="--align rig: a character has no morph targets"):
        fit_alignment(codes_a, codes_b, turn_ab, turn_ba, AlignConfig(method="rig"))


def merged_halves(b: Character) -> Character:
    """B's left and right halves summed into one shape each (`mouthSmile`), opaque names."""
    names = list(b.mesh.morph_names)
    d = b.mesh.morph_deltas.astype(np.float64)
    groups: list[list[int]] = []
    for i, n in enumerate(names):
        if n.endswith("_R"):
            continue
        mate = n[:-2] + "_R" if n.endswith("_L") else None
        groups.append([i, names.index(mate)] if mate in names else [i])
    deltas = np.stack([d[g].sum(axis=0) for g in groups])
    merged = with_rig(b, [f"s{k}" for k in range(len(groups))], deltas, "merged")
    merged.merged_groups = groups  # type: ignore[attr-defined]
    return merged


def test_soft_pairing_joins_halves_the_other_rig_merged(
    demo_pair: tuple[Character, Character],
) -> None:
    """B has one `mouthSmile` where A has left and right: one to one can give it to one
    half only; soft pairs it with both, and a symmetric performance retargets closer."""
    a, plain_b = demo_pair
    b = merged_halves(plain_b)
    groups = b.merged_groups  # type: ignore[attr-defined]
    turn_ab, turn_ba = turn_of(a, b)
    soft = match_rigs(a, b, turn_ab, MatchConfig(mode="motion", pairing="soft"))
    strict = match_rigs(a, b, turn_ab, MatchConfig(mode="motion", pairing="one-to-one"))
    smile = next(
        k for k, g in enumerate(groups) if plain_b.mesh.morph_names[g[0]] == "mouthSmile_L"
    )
    names_a = list(a.mesh.morph_names)
    halves = {names_a.index("mouthSmile_L"), names_a.index("mouthSmile_R")}
    joined = [p for p in soft.pairs if p.b[smile] > 0 and set(np.flatnonzero(p.a)) == halves]
    assert joined, soft.report["pair_list"]
    # truth: the symmetric take's weights on B's merged targets
    take = random_take(3, 300)
    for g in groups:
        take[:, g] = take[:, g[:1]]  # both halves together, as B can only move them
    reorder = np.zeros((len(BLENDSHAPES), len(groups)), np.float32)
    for k, g in enumerate(groups):
        reorder[g[0], k] = 1.0
    data_a, data_b = (
        data_of(a, random_take(1, 600)),
        data_of(b, random_take(2, 600)[:, : len(groups)]),
    )
    dec_b = fit_decoder(data_b, AnchoredConfig())
    codes_a, codes_b = landmark_motion(data_a.train, a), landmark_motion(data_b.train, b)
    err = {}
    for name, match in (("soft", soft), ("one-to-one", strict)):
        al = fit_alignment(
            codes_a, codes_b, turn_ab, turn_ba, AlignConfig(method="rig"), match=match
        )
        err[name] = _b_error(a, b, al.a_to_b, dec_b, take, reorder)
    print(err)
    assert err["soft"] < err["one-to-one"]


def test_rig_output_follows_the_match(
    tmp_path: Path, demo_pair: tuple[Character, Character]
) -> None:
    """Through both CLIs: fitted with the default alignment onto a B whose shapes its artist
    re-authored, `faceret run --rig --curves-out` gives B's curves that follow A's shape for
    shape (A's jawOpen becomes B's jawOpen, though B's jaw moves its own way)."""
    binary = faceret_bin()
    a, plain_b = demo_pair
    b_rig = tmp_path / "b.glb"
    b_rig.write_bytes(glb_bytes(reauthored(plain_b).mesh, name="target"))
    b_take = _write_take(tmp_path / "b_take.glb", plain_b.mesh, random_take(2, 300), "b")
    bundle = tmp_path / "model"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT / "python")}
    fit = subprocess.run(
        [sys.executable, "-m", "faceret_train", "fit", "--quiet"]
        + ["--source", str(DEMO / "source_rig.glb")]
        + ["--source-landmarks", str(DEMO / "source_landmarks.json")]
        + ["--source-anim", str(DEMO / "source_anim.glb")]
        + ["--target", str(b_rig), "--target-landmarks", str(DEMO / "target_landmarks.json")]
        + ["--target-anim", str(b_take), "--out", str(bundle)],
        capture_output=True,
        text=True,
        env=env,
    )
    assert fit.returncode == 0, fit.stderr
    assert "alignment: rig (both characters have rigs: 18 shape pairs)" in fit.stdout, fit.stdout
    curves = tmp_path / "b_curves.csv"
    run = subprocess.run(
        [str(binary), "run", str(DEMO / "source_test_anim.glb"), "--model", str(bundle)]
        + ["--rig", "--curves-out", str(curves), "-o", str(tmp_path / "out.glb")],
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr
    _, anims = load_gltf(DEMO / "source_test_anim.glb")
    take = anims[0]
    got = load_livelink_csv(curves)
    assert take.weights is not None and got.weights is not None and got.curve_names
    keys = [canonical_name(n) for n in got.curve_names]
    checked = 0
    for k, name in enumerate(take.curve_names or []):
        a_w = take.weights[:, k].astype(np.float64)
        if np.ptp(a_w) < 0.2:  # a shape the take hardly moves says little
            continue
        b_w = got.weights[:, keys.index(canonical_name(name))].astype(np.float64)
        assert np.corrcoef(a_w, b_w)[0, 1] > 0.95, name
        assert np.abs(a_w - b_w).mean() < 0.1 * np.ptp(a_w), name
        checked += 1
    assert checked >= 8
