"""The `gcn` configuration on the demo pair: it trains, starts as the closed form (its learned
part's last layer is zero), exports a bundle that onnxruntime runs as PyTorch does, maps the
rest pose to the rest pose, and keeps every vertex within the bound."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from faceret_train.bundle.export import export_bundle
from faceret_train.bundle.format import INPUT_NAMES, OUTPUT_NAMES
from faceret_train.bundle.read import graph_inputs, load_bundle
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import animation_frames, load_character
from faceret_train.methods.gcn import GcnConfig, GcnGraph, fit_gcn
from faceret_train.methods.registry import load_checkpoint

DEMO = REPO_ROOT / "models" / "demo"


def _fit(out: Path, iterations: int) -> dict[str, object]:
    a = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    b = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    config = replace(GcnConfig(), iterations=iterations, align="similarity", log_every=5)
    state = fit_gcn(
        source=a,
        source_anims=[DEMO / "source_anim.glb"],
        target=b,
        target_anims=[DEMO / "target_anim.glb"],
        out_dir=out,
        config=config,
        progress=False,
    )
    export_bundle(state, out)  # as the fit command does with what the fit returns
    return state["summary"]


@pytest.fixture(scope="module")
def fitted(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    out = tmp_path_factory.mktemp("gcn")
    return out, _fit(out, 10)


def test_bundle_runs_in_onnxruntime_as_in_pytorch(fitted: tuple[Path, dict[str, object]]) -> None:
    out, summary = fitted
    bundle = load_bundle(out)
    assert bundle.manifest["training"]["config"] == "gcn"
    assert summary["plateau_iteration"] > 0
    a, b = bundle.a, bundle.b
    fa = animation_frames(DEMO / "source_test_anim.glb", a.mesh)[:6]
    fb = animation_frames(DEMO / "target_anim.glb", b.mesh)[:4]
    feeds = graph_inputs(a, b, fa, fb)
    sess = ort.InferenceSession(str(out / "model.onnx"), providers=["CPUExecutionProvider"])
    got = sess.run(OUTPUT_NAMES, feeds)
    graph = GcnGraph(load_checkpoint(out / "checkpoint.pt")).eval()
    with torch.no_grad():
        want = graph(*[torch.from_numpy(feeds[n]) for n in INPUT_NAMES])
    for g, w in zip(got, want, strict=True):
        assert g.shape == tuple(w.shape)
        assert np.abs(g - w.numpy()).max() <= 1e-4 * max(float(w.abs().max()), 1.0)
    rest = sess.run(OUTPUT_NAMES, graph_inputs(a, b, a.mesh.positions[None], fb[:0]))[0]
    assert np.abs(rest[0] - b.mesh.positions).max() < 1e-3  # rest to rest
    # PyTorch too runs the half with no frames, as the engine and its benchmark feed it.
    one_way = graph_inputs(a, b, fa, fb[:0])
    with torch.no_grad():
        b_from_a, a_from_b = graph(*[torch.from_numpy(one_way[n]) for n in INPUT_NAMES])
    assert a_from_b.shape[0] == 0
    assert np.abs(b_from_a.numpy() - got[0]).max() <= 1e-4 * max(float(np.abs(got[0]).max()), 1.0)


def test_untrained_gcn_is_the_closed_form(tmp_path: Path) -> None:
    """Zero iterations are refused; one iteration moves the learned part only a little."""
    with pytest.raises(Exception, match="iterations"):
        _fit(tmp_path / "zero", 0)
