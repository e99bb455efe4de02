"""Export: the bundle of a (tiny) trained run is exactly docs/bundle.md, and onnxruntime
matches PyTorch to 1e-5 relative in both directions."""

from __future__ import annotations

import atexit
import functools
import json
import shutil
import tempfile
from argparse import Namespace
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from faceret_train.bundle.export import bundle_graph, export_bundle
from faceret_train.bundle.format import INPUT_NAMES, OUTPUT_NAMES
from faceret_train.bundle.read import graph_inputs, load_bundle
from faceret_train.checkpoint import CHECKPOINT_NAME
from faceret_train.cli import cmd_export
from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf import load_gltf
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import Character, animation_frames, load_character
from faceret_train.methods.paper.config import CONFIGS
from faceret_train.methods.paper.model import SparseOps, frame_major, node_major
from faceret_train.methods.paper.trainer import fit
from faceret_train.methods.registry import load_checkpoint

DEMO = REPO_ROOT / "models" / "demo"
PARITY = 1e-5


def demo_pair() -> tuple[Character, Character]:
    a = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    b = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    return a, b


@functools.lru_cache(maxsize=1)
def tiny_bundle() -> Path:
    """A few iterations of the paper configuration on the demo pair, exported by `fit` (shared
    with test_evaluate.py; one export per test session)."""
    root = Path(tempfile.mkdtemp(prefix="faceret-tiny-bundle-"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    a, b = demo_pair()
    config = replace(
        CONFIGS["paper"], batch_size=8, frames=32, iterations=6, log_every=3, test_every=6
    )
    result = fit(
        source=a,
        source_anims=[DEMO / "source_anim.glb"],
        target=b,
        target_anims=[DEMO / "target_anim.glb"],
        out_dir=root / "bundle",
        config=config,
        device="cpu",
        threads=1,
        progress=False,
    )
    assert result.state is not None
    export_bundle(result.state, root / "bundle", result.summary)  # as the fit command does
    return root / "bundle"


@pytest.fixture(scope="module")
def bundle() -> Path:
    return tiny_bundle()


def _relative(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.abs(x - ref).max() / max(np.abs(ref).max(), 1e-30))


def test_onnxruntime_matches_pytorch(bundle: Path) -> None:
    state = load_checkpoint(bundle / CHECKPOINT_NAME)
    graph, a_state, b_state = bundle_graph(state)
    b = load_bundle(bundle)
    fa = animation_frames(DEMO / "source_test_anim.glb", b.a.mesh)[::9]
    fb = animation_frames(DEMO / "target_anim.glb", b.b.mesh)[::13]
    feeds = graph_inputs(b.a, b.b, fa, fb)
    sess = ort.InferenceSession(str(bundle / "model.onnx"), providers=["CPUExecutionProvider"])
    ort_ab, ort_ba = sess.run(OUTPUT_NAMES, feeds)
    with torch.no_grad():
        t_ab, t_ba = graph(*(torch.from_numpy(feeds[n]) for n in INPUT_NAMES))
    assert ort_ab.shape == (len(fa), b.b.vertex_count, 3)
    assert ort_ba.shape == (len(fb), b.a.vertex_count, 3)
    assert _relative(ort_ab, t_ab.numpy()) <= PARITY
    assert _relative(ort_ba, t_ba.numpy()) <= PARITY
    # ... and the exported graph is the trained network (training operators, eval mode)
    net = graph
    with torch.no_grad():
        xa = node_major((torch.from_numpy(fa) - net.mean_a) / net.std_a)
        ops_a, ops_b = SparseOps(b.a.tables), SparseOps(b.b.tables)
        y = frame_major(net.dec_b(net.enc_a(xa, ops_a), ops_b)) * net.std_b + net.mean_b
    assert _relative(y.numpy(), ort_ab) <= PARITY
    # dynamic frame counts, one direction only with 0 frames on the other side
    for n in (1, 3):
        out, back = sess.run(OUTPUT_NAMES, graph_inputs(b.a, b.b, fa[:n], fb[:0]))
        assert out.shape[0] == n and back.shape == (0, b.a.vertex_count, 3)
        assert _relative(out, ort_ab[:n]) <= PARITY  # frames do not depend on each other
    del a_state, b_state


def test_model_file_is_one_opset_18_graph_with_table_inputs(bundle: Path) -> None:
    path = bundle / "model.onnx"
    model = onnx.load(str(path), load_external_data=False)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 18
    assert all(i.data_location != onnx.TensorProto.EXTERNAL for i in model.graph.initializer)
    assert sorted(p.name for p in bundle.iterdir() if p.suffix in (".data", ".bin")) == []
    assert [i.name for i in model.graph.input] == INPUT_NAMES
    assert [o.name for o in model.graph.output] == OUTPUT_NAMES
    dims = {
        i.name: [d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim]
        for i in model.graph.input
    }
    m = json.loads((bundle / "faceret.json").read_text())
    va, vb = m["characters"]["a"]["vertices"], m["characters"]["b"]["vertices"]
    assert isinstance(dims["a_vertices"][0], str) and dims["a_vertices"][1:] == [va, 3]
    assert isinstance(dims["b_vertices"][0], str) and dims["b_vertices"][1:] == [vb, 3]
    assert isinstance(dims["a_mesh_nbr_idx"][1], str)  # the table width is dynamic
    assert model.graph.input[2].type.tensor_type.elem_type == onnx.TensorProto.INT64
    onnx.checker.check_model(model)


def test_bundle_files_follow_the_contract(bundle: Path) -> None:
    m = json.loads((bundle / "faceret.json").read_text())
    assert m["format"] == "faceret-bundle" and m["version"] == 1
    assert m["model"] == "model.onnx" and m["landmark_count"] == 88
    assert m["normalisation"]["kind"] == "per-vertex standardisation"
    assert m["training"]["config"] == "paper"
    hp = m["training"]["hyperparameters"]
    assert (hp["lr_generator"], hp["lr_discriminator"], hp["discriminator_every"]) == (
        1e-3,
        1e-4,
        5,
    )
    assert (hp["w_rec"], hp["w_cyc"], hp["w_adv"]) == (1.0, 1.0, 0.25)
    assert m["training"]["data"]["a"]["animations"][0]["file"].endswith("source_anim.glb")
    rigs = {"a": DEMO / "source_rig.glb", "b": DEMO / "target_rig.glb"}
    lms = {"a": DEMO / "source_landmarks.json", "b": DEMO / "target_landmarks.json"}
    for key in ("a", "b"):
        c = m["characters"][key]
        rest, _ = load_gltf(bundle / c["rest"])
        rig, _ = load_gltf(rigs[key])
        assert c["vertices"] == rest.vertex_count == rig.vertex_count
        np.testing.assert_array_equal(rest.positions, rig.positions)
        assert rest.morph_names == rig.morph_names
        np.testing.assert_allclose(rest.morph_deltas, rig.morph_deltas, atol=1e-6)
        lf = LandmarkFile.load(bundle / c["landmarks"])
        assert len(lf.indices) == 68 and lf.extra is not None and len(lf.extra) == 20
        want = LandmarkFile.load(lms[key]).landmarks88(rig.positions, "demo")
        np.testing.assert_array_equal(lf.landmarks88(rest.positions, "bundle"), want)


def test_bundle_reader_refuses_broken_bundles(bundle: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(bundle, copy)
    m = json.loads((copy / "faceret.json").read_text())
    (copy / "faceret.json").write_text(json.dumps({**m, "version": 2}))
    with pytest.raises(FaceretError, match="version"):
        load_bundle(copy)
    m["characters"]["b"]["vertices"] += 1
    (copy / "faceret.json").write_text(json.dumps(m))
    with pytest.raises(FaceretError, match="vertices"):
        load_bundle(copy)
    m["characters"]["b"]["vertices"] -= 1
    (copy / "faceret.json").write_text(json.dumps(m))
    (copy / "a_rest.glb").unlink()
    with pytest.raises(FaceretError, match="missing"):
        load_bundle(copy)
    with pytest.raises(FaceretError, match="no such checkpoint"):
        cmd_export(Namespace(checkpoint=tmp_path / "nothing.pt", out=tmp_path / "out"))
