"""The Rust engine against onnxruntime-python and PyTorch on the same input.

`faceret run` retargets an OBJ sequence of a bundle's source character (written with %.9g, so
every float32 arrives exactly) and writes OBJ frames (Rust prints the shortest float32 form, so
they come back exactly); onnxruntime-python runs the bundle's model.onnx on the same frames with
the tables computed by faceret_train.core.tables; PyTorch runs the trainer's BundleGraph. They must
agree to 1e-4 (plus 1e-6 of the value, for outputs far above 1 cm) in both directions.

Bundles: the untrained test fixture tests/fixtures/engine_tiny (make_engine_fixture.py), the
demo bundle models/demo once the trainer has written it, and an untrained model of the
trainer's architecture exported by faceret_train.bundle.export into a temporary folder.
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from faceret_train.bundle.format import INPUT_NAMES, table_inputs
from faceret_train.core.gltf import load_gltf
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.mesh import Mesh
from faceret_train.core.paths import REPO_ROOT
from faceret_train.core.tables import PoolingTables

TOLERANCE = 1e-4  # absolute, in the meshes' units (cm)
RELATIVE = 1e-6  # plus this fraction of |value|: f32 rounding of values far above 1


def max_excess(got: NDArray, want: NDArray) -> tuple[float, float]:
    """(max |got - want|, max of |got - want| - (TOLERANCE + RELATIVE·|want|)): the second is
    ≤ 0 when every element is within tolerance."""
    d = np.abs(got.astype(np.float64) - want.astype(np.float64))
    return float(d.max()), float((d - (TOLERANCE + RELATIVE * np.abs(want))).max())


FIXTURE = REPO_ROOT / "tests" / "fixtures" / "engine_tiny"
DEMO = REPO_ROOT / "models" / "demo"


def faceret_bin() -> Path:
    """The CLI built by scripts/test.sh; CI demands it (FACERET_REQUIRE_BIN=1)."""
    candidates = [os.environ.get("FACERET_BIN", ""), str(REPO_ROOT / "target/debug/faceret")]
    for c in candidates:
        if c and Path(c).is_file():
            return Path(c)
    if os.environ.get("FACERET_REQUIRE_BIN") == "1":
        pytest.fail(f"the faceret CLI was not found (FACERET_BIN={candidates[0]!r})")
    pytest.skip("the faceret CLI is not built (cargo build -p faceret-cli)")


def load_character(bundle: Path, key: str) -> tuple[Mesh, NDArray[np.int64]]:
    manifest = json.loads((bundle / "faceret.json").read_text())
    c = manifest["characters"][key]
    mesh, _ = load_gltf(bundle / c["rest"])
    lm = LandmarkFile.load(bundle / c["landmarks"]).landmarks88(mesh.positions, c["landmarks"])
    return mesh, lm


def table_feeds(bundle: Path) -> dict[str, NDArray]:
    feeds: dict[str, NDArray] = {}
    for key in ("a", "b"):
        mesh, lm = load_character(bundle, key)
        feeds.update(table_inputs(key, PoolingTables.compute(mesh.positions, mesh.edges(), lm)))
    return feeds


def frames_of(mesh: Mesh, count: int, seed: int) -> NDArray[np.float32]:
    """Poses a trained model has seen the like of: three of the character's morph targets at
    random weights per frame; a mesh without morph targets (an untrained fixture) gets waves
    and noise."""
    rng = np.random.default_rng(seed)
    rest = mesh.positions.astype(np.float32)
    k = len(mesh.morph_names)
    if k:
        w = np.zeros((count, k), np.float32)
        for f in range(count):
            w[f, rng.choice(k, size=min(3, k), replace=False)] = rng.uniform(0.2, 1.0, min(3, k))
        return np.asarray(mesh.blend(w), np.float32)
    span = float(np.ptp(rest, axis=0).max())
    out = []
    for f in range(count):
        p = rest.copy()
        p[:, 1] += 0.01 * span * np.sin(f + rest[:, 0] / span * 6.0)
        p += rng.normal(0.0, 0.002 * span, p.shape)
        out.append(p)
    return np.asarray(out, np.float32)


def write_obj_sequence(folder: Path, frames: NDArray[np.float32], triangles: NDArray) -> None:
    folder.mkdir(parents=True)
    faces = "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in triangles.tolist())
    for f, frame in enumerate(frames):
        verts = "".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in frame.tolist())
        (folder / f"frame_{f:03d}.obj").write_text(verts + faces)


def read_obj_sequence(folder: Path) -> NDArray[np.float32]:
    frames = []
    for path in sorted(folder.glob("*.obj")):
        rows = [ln.split()[1:4] for ln in path.read_text().splitlines() if ln.startswith("v ")]
        frames.append(np.asarray(rows, np.float64).astype(np.float32))
    return np.asarray(frames)


BACKENDS = ("ort", "native")


def rust_run(
    bundle: Path,
    frames: NDArray[np.float32],
    mesh: Mesh,
    tmp: Path,
    reverse: bool,
    backend: str = "ort",
) -> NDArray[np.float32]:
    src, out = tmp / "in", tmp / f"out_{backend}"
    if not src.exists():
        write_obj_sequence(src, frames, mesh.triangles)
    cmd = [str(faceret_bin()), "run", str(src), "--model", str(bundle), "--obj-seq", str(out)]
    cmd += ["--threads", "1", "--backend", backend] + (["--reverse"] if reverse else [])
    r = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    return read_obj_sequence(out)


def onnxruntime_run(bundle: Path, frames: NDArray[np.float32], reverse: bool) -> NDArray:
    import onnxruntime as ort

    manifest = json.loads((bundle / "faceret.json").read_text())
    sess = ort.InferenceSession(str(bundle / manifest["model"]), providers=["CPUExecutionProvider"])
    src, dst = ("b", "a") if reverse else ("a", "b")
    other = np.zeros((0, manifest["characters"][dst]["vertices"], 3), np.float32)
    feeds = {f"{src}_vertices": frames, f"{dst}_vertices": other, **table_feeds(bundle)}
    return sess.run([f"{dst}_from_{src}"], feeds)[0]


def torch_run(graph: object, bundle: Path, frames: NDArray[np.float32], reverse: bool) -> NDArray:
    """The trainer's BundleGraph in PyTorch eager. The other direction gets one rest frame:
    frames are independent, and the eager module does not take 0 frames (the exported graph,
    which Rust runs, does)."""
    import torch

    src, dst = ("b", "a") if reverse else ("a", "b")
    other, _ = load_character(bundle, dst)
    inputs = {
        f"{src}_vertices": frames,
        f"{dst}_vertices": other.positions[None].astype(np.float32),
        **table_feeds(bundle),
    }
    with torch.inference_mode():
        outs = graph(*(torch.from_numpy(inputs[n]) for n in INPUT_NAMES))  # type: ignore[operator]
    return (outs[1] if reverse else outs[0]).numpy()


def check_bundle(bundle: Path, tmp: Path, count: int = 4, graph: object | None = None) -> None:
    for reverse in (False, True):
        src = "b" if reverse else "a"
        mesh, _ = load_character(bundle, src)
        frames = frames_of(mesh, count, seed=11 if reverse else 7)
        ref = onnxruntime_run(bundle, frames, reverse)
        for backend in BACKENDS:
            rust = rust_run(bundle, frames, mesh, tmp / f"r{int(reverse)}", reverse, backend)
            assert rust.shape == ref.shape
            d, excess = max_excess(rust, ref)
            print(f"{bundle.name} {backend} reverse={reverse}: max |Rust - onnxruntime| = {d:.3g}")
            assert excess <= 0.0
            if graph is not None:
                d, excess = max_excess(rust, torch_run(graph, bundle, frames, reverse))
                print(f"{bundle.name} {backend} reverse={reverse}: max |Rust - PyTorch| = {d:.3g}")
                assert excess <= 0.0


def test_fixture_bundle_matches_onnxruntime_python(tmp_path: Path) -> None:
    check_bundle(FIXTURE, tmp_path)


def test_demo_bundle_matches_onnxruntime_python(tmp_path: Path) -> None:
    if not (DEMO / "faceret.json").is_file():
        pytest.skip("models/demo holds no trained bundle yet (faceret-train fit --out models/demo)")
    graph = None
    if (DEMO / "checkpoint.pt").is_file():
        export = pytest.importorskip("faceret_train.bundle.export")
        from faceret_train.methods.registry import load_checkpoint

        graph, _, _ = export.bundle_graph(load_checkpoint(DEMO / "checkpoint.pt"))
    check_bundle(DEMO, tmp_path, count=3, graph=graph)


def untrained_trainer_bundle(out: Path) -> object:
    """The trainer's architecture (small widths, random weights, non-trivial batch-norm
    statistics) on the fixture's two characters, exported by faceret_train.bundle.export."""
    torch = pytest.importorskip("torch")
    export = pytest.importorskip("faceret_train.bundle.export")
    from faceret_train.checkpoint import CharacterState
    from faceret_train.methods.paper.config import TrainConfig
    from faceret_train.methods.paper.model import Retargeter

    torch.manual_seed(3)
    config = TrainConfig(
        name="engine-parity-untrained",
        mesh_channels=(8,),
        pooled_channels=(16,),
        latent_channels=8,
    )
    net = Retargeter(config.net_shape)
    with torch.no_grad():
        for name, buf in net.named_buffers():
            if name.endswith("running_mean"):
                buf.normal_(0.0, 0.1)
            elif name.endswith("running_var"):
                buf.uniform_(0.5, 1.5)
    chars = {}
    for key in ("a", "b"):
        mesh, lm = load_character(FIXTURE, key)
        std = np.full((mesh.vertex_count, 3), 0.3, np.float32)
        chars[key] = CharacterState(
            name=f"fixture_{key}",
            mesh=mesh,
            landmarks=lm,
            mean=mesh.positions.astype(np.float32),
            std=std,
            norm_summary={},
            data={"note": "untrained engine parity test"},
        ).to_json()
    state = {
        "config": config.to_json(),
        "net": net.state_dict(),
        "a": chars["a"],
        "b": chars["b"],
        "iteration": 0,
    }
    export.export_bundle(state, out)
    graph, _, _ = export.bundle_graph(state)
    return graph


def test_rust_matches_pytorch_on_the_trainers_architecture(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    bundle = tmp_path / "bundle"
    graph = untrained_trainer_bundle(bundle)
    check_bundle(bundle, tmp_path, count=3, graph=graph)
