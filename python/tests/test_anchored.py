"""The `anchored` configuration on the demo pair: the fit, its bundle in onnxruntime against
the PyTorch graph, the exact cycle, and retargeting against ground truth beside the
baselines (the same weights on both procedural characters are a true pair)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from faceret_train.bundle.export import export_bundle
from faceret_train.bundle.format import INPUT_NAMES, OUTPUT_NAMES
from faceret_train.bundle.read import graph_inputs, load_bundle
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import animation_frames, load_character, prepare_character
from faceret_train.methods.anchored import AnchoredConfig, AnchoredGraph, fit_anchored, fit_decoder
from faceret_train.methods.baselines import LandmarkRBF, ZeroMotion
from faceret_train.methods.registry import load_checkpoint

DEMO = REPO_ROOT / "models" / "demo"


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    a = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    b = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    out = tmp_path_factory.mktemp("anchored")
    state = fit_anchored(
        source=a,
        source_anims=[DEMO / "source_anim.glb"],
        target=b,
        target_anims=[DEMO / "target_anim.glb"],
        out_dir=out,
        # the demo's two training takes are 6 s and 4.5 s of different expressions: too little
        # in common for a distribution match (moments is tested in test_style.py)
        config=AnchoredConfig(align="similarity"),
        progress=False,
    )
    export_bundle(state, out)  # as the fit command does with what the fit returns
    return out, state["summary"]


def _mean_error(pred: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(pred - truth, axis=2).mean())


def test_bundle_runs_in_onnxruntime_as_in_pytorch(fitted: tuple[Path, dict[str, object]]) -> None:
    out, _ = fitted
    bundle = load_bundle(out)
    assert bundle.manifest["training"]["config"] == "anchored"
    a, b = bundle.a, bundle.b
    fa = animation_frames(DEMO / "source_test_anim.glb", a.mesh)[:7]
    fb = animation_frames(DEMO / "target_anim.glb", b.mesh)[:5]
    feeds = graph_inputs(a, b, fa, fb)
    sess = ort.InferenceSession(str(out / "model.onnx"), providers=["CPUExecutionProvider"])
    got = sess.run(OUTPUT_NAMES, feeds)
    graph = AnchoredGraph(load_checkpoint(out / "checkpoint.pt")).eval()
    with torch.no_grad():
        want = graph(*[torch.from_numpy(feeds[n]) for n in INPUT_NAMES])
    for g, w in zip(got, want, strict=True):
        w = w.numpy()
        assert g.shape == w.shape
        assert np.abs(g - w).max() <= 1e-5 * max(float(np.abs(w).max()), 1.0)
    # no frames in one direction is a valid call
    empty = graph_inputs(a, b, fa[:2], fb[:0])
    b_from_a, a_from_b = sess.run(OUTPUT_NAMES, empty)
    assert b_from_a.shape == (2, b.vertex_count, 3) and a_from_b.shape == (0, a.vertex_count, 3)


def test_rest_maps_to_rest_and_the_cycle_is_exact(fitted: tuple[Path, dict[str, object]]) -> None:
    out, summary = fitted
    bundle = load_bundle(out)
    a, b = bundle.a, bundle.b
    sess = ort.InferenceSession(str(out / "model.onnx"), providers=["CPUExecutionProvider"])
    feeds = graph_inputs(a, b, a.mesh.positions[None], b.mesh.positions[None])
    b_from_a, a_from_b = sess.run(OUTPUT_NAMES, feeds)
    assert np.abs(b_from_a[0] - b.mesh.positions).max() < 1e-4
    assert np.abs(a_from_b[0] - a.mesh.positions).max() < 1e-4
    # E_B(D_B(z)) = z: measured on A's test frames, in cm
    assert float(summary["cycle_error_a"]) < 1e-5  # type: ignore[arg-type]
    assert float(summary["cycle_error_b"]) < 1e-5  # type: ignore[arg-type]
    for key in ("a", "b"):
        report = summary[key]
        assert isinstance(report, dict)
        assert report["test_rec_relative"] < report["prior_only_test_relative"]


def test_retargeting_beats_the_baselines_on_held_out_frames(
    fitted: tuple[Path, dict[str, object]],
) -> None:
    out, _ = fitted
    bundle = load_bundle(out)
    a, b = bundle.a, bundle.b
    src = animation_frames(DEMO / "source_test_anim.glb", a.mesh)
    truth = animation_frames(DEMO / "target_test_gt.glb", b.mesh)
    sess = ort.InferenceSession(str(out / "model.onnx"), providers=["CPUExecutionProvider"])
    pred = sess.run(OUTPUT_NAMES, graph_inputs(a, b, src, truth[:0]))[0]
    model = _mean_error(pred, truth)
    zero = _mean_error(ZeroMotion(a, b).predict(src), truth)
    rbf = _mean_error(LandmarkRBF(a, b).predict(src), truth)
    print(f"anchored {model:.4f} cm, landmark RBF {rbf:.4f}, zero motion {zero:.4f}")
    assert model < 0.6 * rbf < zero


@pytest.mark.parametrize(
    ("extra", "world", "message"),
    [(["--iterations", "10"], "1", "no --iterations"), ([], "2", "without torchrun")],
)
def test_cli_refuses_what_a_closed_form_fit_cannot_do(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    extra: list[str],
    world: str,
    message: str,
) -> None:
    from faceret_train.cli import main

    monkeypatch.setenv("WORLD_SIZE", world)
    with pytest.raises(SystemExit):
        main(
            [
                "fit",
                "--config",
                "anchored",
                *extra,
                "--source",
                str(DEMO / "source_rig.glb"),
                "--source-landmarks",
                str(DEMO / "source_landmarks.json"),
                "--source-anim",
                str(DEMO / "source_anim.glb"),
                "--target",
                str(DEMO / "target_rig.glb"),
                "--target-landmarks",
                str(DEMO / "target_landmarks.json"),
                "--target-anim",
                str(DEMO / "target_anim.glb"),
                "--out",
                str(tmp_path / "x"),
            ]
        )
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_a_handful_of_frames_leans_on_the_prior() -> None:
    """Too few frames to hold any out: the strongest ridge, a decoder that still beats zero
    motion on the character's own unseen frames."""
    b = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    data = prepare_character(
        b,
        [DEMO / "target_anim.glb"],
        frame_count=None,
        test_fraction=0.2,
        std_floor_rel=0.01,
        seed=0,
    )
    data.train_idx = np.array([10, 40, 70, 100])
    config = AnchoredConfig()
    dec = fit_decoder(data, config)
    assert dec.report["ridge"] == max(config.ridge) and dec.report["validation_error"] == {}
    assert 0.0 < dec.report["test_rec_relative"] < 1.0
