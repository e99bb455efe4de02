"""The Python side of `faceret bench`: the same bundle in onnxruntime-python and PyTorch eager,
the FLOP count per frame, and the machine's measured FLOP rate.

    python tests/engine_bench.py time BUNDLE [--threads 1,2] [--frames 300] [--batch 64] [--json]
        onnxruntime-python and PyTorch eager timings (batch 1 latency, batch throughput),
        FLOPs per frame of A→B (counted from onnxruntime's actual tensor shapes), and the
        single-precision matrix-multiply rate of this machine (onnxruntime MatMul 1024³).
        PyTorch eager needs BUNDLE/checkpoint.pt (faceret-train writes it beside the bundle;
        `make` below too) and runs the trainer's module
        (faceret_train.bundle.export.bundle_graph).
    python tests/engine_bench.py make --a A.glb --a-landmarks A.json --b B.glb \\
        --b-landmarks B.json --out DIR [--config paper]
        an UNTRAINED bundle of the trainer's architecture (random weights), exported by the
        trainer's own exporter (faceret_train.bundle.export), with checkpoint.pt: for timing
        bundles of a given size before a trained one exists. Its output is meaningless.

`faceret bench BUNDLE` runs `time ... --json` itself and prints everything in one table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from faceret_train.bundle.format import TABLE_INPUTS, table_inputs
from faceret_train.core.gltf import load_gltf
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.mesh import Mesh
from faceret_train.core.tables import PoolingTables
from numpy.typing import NDArray

ELEMENTWISE = {
    "Add",
    "Sub",
    "Mul",
    "Div",
    "Pow",
    "Sqrt",
    "Reciprocal",
    "Neg",
    "Exp",
    "Log",
    "Elu",
    "Relu",
    "LeakyRelu",
    "Sigmoid",
    "Tanh",
    "Max",
    "Min",
    "Clip",
    "Softplus",
    "Selu",
    "Gelu",
}
REDUCTIONS = {"ReduceSum", "ReduceMean", "ReduceMax", "ReduceMin"}


# --------------------------------------------------------------------------- bundle


def load_bundle(
    bundle: Path,
) -> tuple[dict[str, Any], dict[str, Mesh], dict[str, NDArray]]:
    manifest = json.loads((bundle / "faceret.json").read_text())
    meshes: dict[str, Mesh] = {}
    feeds: dict[str, NDArray] = {}
    for key in ("a", "b"):
        c = manifest["characters"][key]
        mesh, _ = load_gltf(bundle / c["rest"])
        lm = LandmarkFile.load(bundle / c["landmarks"]).landmarks88(mesh.positions, c["landmarks"])
        meshes[key] = mesh
        feeds.update(table_inputs(key, PoolingTables.compute(mesh.positions, mesh.edges(), lm)))
    return manifest, meshes, feeds


def sample_frames(mesh: Mesh, count: int) -> NDArray[np.float32]:
    """The rest shape driven by its morph targets (as `faceret bench` does)."""
    if not len(mesh.morph_names):
        f = np.arange(count, dtype=np.float32)[:, None]
        j = np.arange(mesh.vertex_count, dtype=np.float32)[None]
        out = np.repeat(mesh.positions[None], count, 0).copy()
        out[:, :, 1] += 0.05 * np.sin(f * 0.05 + j * 0.01)
        return out.astype(np.float32)
    i = np.arange(len(mesh.morph_names), dtype=np.float32)[None]
    f = np.arange(count, dtype=np.float32)[:, None]
    w = (0.5 + 0.5 * np.sin(f * 0.07 + i * 1.3)) * 0.8
    return mesh.blend(w.astype(np.float32)).astype(np.float32)


def timed(fn: Any, frames: NDArray, runs: int, batch: int, seconds: float) -> dict[str, float]:
    """Batch-1 latency over `runs` calls, then batch throughput for about `seconds`."""
    n = len(frames)
    for i in range(10):
        fn(frames[i % n : i % n + 1])
    lat = []
    for i in range(runs):
        x = frames[i % n : i % n + 1]
        t = time.perf_counter()
        fn(x)
        lat.append(time.perf_counter() - t)
    lat_ms = np.sort(np.asarray(lat)) * 1e3
    fn(frames[:batch])
    done, start = 0, time.perf_counter()
    while done < 3 * batch or time.perf_counter() - start < seconds:
        s = (done // batch * 7) % (n - batch + 1)
        fn(frames[s : s + batch])
        done += batch
    per_frame = (time.perf_counter() - start) * 1e3 / done
    return {
        "batch1_median_ms": float(np.median(lat_ms)),
        "batch1_p99_ms": float(lat_ms[int(round((len(lat_ms) - 1) * 0.99))]),
        "batch_ms_per_frame": per_frame,
        "batch_frames_per_s": 1e3 / per_frame,
        "batch": batch,
    }


# --------------------------------------------------------------------------- engines


def onnxruntime_timings(
    model: Path,
    feeds: dict[str, NDArray],
    frames: NDArray,
    vb: int,
    args: argparse.Namespace,
) -> list[dict[str, Any]]:
    import onnxruntime as ort

    empty = np.zeros((0, vb, 3), np.float32)
    out = []
    for t in args.threads:
        so = ort.SessionOptions()
        so.intra_op_num_threads = t
        so.inter_op_num_threads = 1
        sess = ort.InferenceSession(str(model), so, providers=["CPUExecutionProvider"])

        def run(x: NDArray, sess: Any = sess) -> Any:
            return sess.run(["b_from_a"], {"a_vertices": x, "b_vertices": empty, **feeds})

        out.append({"threads": t, **timed(run, frames, args.frames, args.batch, args.seconds)})
    return out


def torch_timings(
    bundle: Path, feeds: dict[str, NDArray], frames: NDArray, args: argparse.Namespace
) -> list[dict[str, Any]] | str:
    ckpt = bundle / "checkpoint.pt"
    if not ckpt.is_file():
        return f"not measured: {ckpt} is absent (the trainer's checkpoint of this bundle)"
    try:
        import torch
        from faceret_train.bundle.export import bundle_graph
        from faceret_train.bundle.graph import Tables
        from faceret_train.methods.registry import load_checkpoint
    except ImportError as e:
        return f"not measured: {e}"
    graph, _, _ = bundle_graph(load_checkpoint(ckpt))
    graph.eval()
    tt = {k: torch.from_numpy(v) for k, v in feeds.items()}
    a_tables, b_tables = (Tables(*(tt[f"{c}_{t}"] for t in TABLE_INPUTS)) for c in "ab")

    def run(x: NDArray) -> Any:
        # A→B only (every kind's graph is a BundleGraph: its B→A half is not needed here)
        return graph.b_from_a(torch.from_numpy(x), a_tables, b_tables)

    out = []
    before = torch.get_num_threads()
    for t in args.threads:
        torch.set_num_threads(t)
        with torch.inference_mode():
            out.append(
                {
                    "threads": t,
                    **timed(run, frames, args.frames, args.batch, args.seconds),
                }
            )
    torch.set_num_threads(before)
    return out


# --------------------------------------------------------------------------- FLOPs


def _einsum_flops(equation: str, shapes: list[list[int]]) -> float:
    lhs = equation.replace(" ", "").split("->")[0].split(",")
    sizes: dict[str, int] = {}
    for term, shape in zip(lhs, shapes, strict=False):
        for letter, d in zip(term, shape, strict=False):
            sizes[letter] = d
    return 2.0 * float(np.prod(list(sizes.values()))) * max(1, len(lhs) - 1)


def count_flops(model_path: Path, feeds: dict[str, NDArray], frames: NDArray, vb: int) -> dict:
    """FLOPs of A→B for 1 and 2 frames from the shapes onnxruntime actually produces (every
    node output exposed as a graph output); per frame = difference, per run = the rest."""
    import onnx
    import onnxruntime as ort

    model = onnx.load(str(model_path))
    known = {o.name for o in model.graph.output}
    for node in model.graph.node:
        for name in node.output:
            if name and name not in known:
                model.graph.output.append(onnx.ValueInfoProto(name=name))
                known.add(name)
    sess = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    inits = {i.name: list(i.dims) for i in model.graph.initializer}
    consts = {
        n.output[0]: list(onnx.numpy_helper.to_array(a.t).shape)
        for n in model.graph.node
        if n.op_type == "Constant"
        for a in n.attribute
        if a.name == "value"
    }

    def total(f: int) -> tuple[float, dict[str, float]]:
        inputs = {
            "a_vertices": frames[:f],
            "b_vertices": np.zeros((0, vb, 3), np.float32),
            **feeds,
        }
        values = dict(zip(names, sess.run(names, inputs), strict=True))
        shape = {k: list(np.shape(v)) for k, v in values.items()}
        shape.update({k: list(v.shape) for k, v in inputs.items()})
        shape.update(inits)
        shape.update(consts)
        by_op: dict[str, float] = {}
        nonzero = 0.0
        for node in model.graph.node:
            out = shape.get(node.output[0], [])
            ins = [shape.get(i, []) for i in node.input if i]
            op = node.op_type
            density = 1.0
            if op in ("MatMul", "Gemm") and node.input[0] in values:
                a = np.asarray(values[node.input[0]])
                density = float(np.count_nonzero(a)) / max(a.size, 1)
            if op == "MatMul" and len(ins) == 2 and ins[0]:
                fl = 2.0 * float(np.prod(out)) * ins[0][-1]
            elif op == "Gemm" and len(ins) >= 2 and ins[0]:
                fl = 2.0 * float(np.prod(out)) * ins[0][-1 if not _attr(node, "transA") else 0]
            elif op == "Einsum":
                fl = _einsum_flops(_attr(node, "equation") or "", ins)
            elif op in ELEMENTWISE:
                fl = float(np.prod(out))
            elif op in REDUCTIONS and ins:
                fl = float(np.prod(ins[0]))
            elif op == "BatchNormalization":
                fl = 2.0 * float(np.prod(out))
            else:
                fl = 0.0
            by_op[op] = by_op.get(op, 0.0) + fl
            nonzero += fl * density
        return sum(by_op.values()), by_op, nonzero

    f1, by1, nz1 = total(1)
    f2, by2, nz2 = total(2)
    per_frame = f2 - f1
    return {
        "per_frame": per_frame,
        "per_frame_nonzero": nz2 - nz1,
        "per_run": f1 - per_frame,
        "per_frame_by_op": {k: by2[k] - by1.get(k, 0.0) for k in by2 if by2[k] - by1.get(k, 0.0)},
        "method": "MatMul/Gemm/Einsum 2·M·N·K, element-wise ops 1 per output, reductions 1 per "
        "input, gathers 0, unoptimised graph, A→B; per_frame_nonzero counts matrix products by "
        "the non-zeros of their left operand (the one-hot pooling matrix is mostly zeros)",
    }


def _attr(node: Any, name: str) -> Any:
    import onnx

    for a in node.attribute:
        if a.name == name:
            v = onnx.helper.get_attribute_value(a)
            return v.decode() if isinstance(v, bytes) else v
    return None


def machine_rate(threads: list[int], n: int = 1024) -> dict[str, Any]:
    """GFLOP/s of a single-precision n³ matrix product in onnxruntime (MLAS), best of runs."""
    import onnx
    import onnxruntime as ort
    from onnx import TensorProto, helper

    g = helper.make_graph(
        [helper.make_node("MatMul", ["x", "w"], ["y"])],
        "sgemm",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [n, n])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [n, n])],
        [onnx.numpy_helper.from_array(np.random.default_rng(0).random((n, n), np.float32), "w")],
    )
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)])
    m.ir_version = 9
    x = np.random.default_rng(1).random((n, n), np.float32)
    rates = {}
    for t in threads:
        so = ort.SessionOptions()
        so.intra_op_num_threads = t
        sess = ort.InferenceSession(m.SerializeToString(), so, providers=["CPUExecutionProvider"])
        sess.run(None, {"x": x})
        best = min(_once(sess, x) for _ in range(15))
        rates[str(t)] = 2.0 * n**3 / best / 1e9
    return {
        "sgemm_gflops": rates,
        "method": f"onnxruntime MatMul {n}×{n}×{n} f32, best of 15",
    }


def _once(sess: Any, x: NDArray) -> float:
    t = time.perf_counter()
    sess.run(None, {"x": x})
    return time.perf_counter() - t


def time_command(args: argparse.Namespace) -> int:
    bundle = Path(args.bundle)
    manifest, meshes, feeds = load_bundle(bundle)
    a, b = meshes["a"], meshes["b"]
    frames = sample_frames(a, max(256, args.batch))
    import onnxruntime as ort

    result: dict[str, Any] = {
        "bundle": str(bundle),
        "a_vertices": a.vertex_count,
        "b_vertices": b.vertex_count,
        "onnxruntime_version": ort.__version__,
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
    }
    model = bundle / manifest["model"]
    result["flops"] = count_flops(model, feeds, frames, b.vertex_count)
    result["machine"] = machine_rate(args.threads)
    result["onnxruntime"] = onnxruntime_timings(model, feeds, frames, b.vertex_count, args)
    result["torch"] = torch_timings(bundle, feeds, frames, args)
    try:
        import torch

        result["torch_version"] = torch.__version__
    except ImportError:
        pass
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{bundle}: A {a.vertex_count} → B {b.vertex_count} vertices")
    fl = result["flops"]
    print(f"FLOPs per frame {fl['per_frame'] / 1e6:.2f} M (+ {fl['per_run'] / 1e6:.2f} M per run)")
    for t, g in result["machine"]["sgemm_gflops"].items():
        print(f"sgemm {t} thread(s): {g:.1f} GFLOP/s")
    for key in ("onnxruntime", "torch"):
        rows = result[key]
        if isinstance(rows, str):
            print(f"{key}: {rows}")
            continue
        for r in rows:
            print(
                f"{key:12} threads {r['threads']}: batch 1 median {r['batch1_median_ms']:.3f} ms"
                f" p99 {r['batch1_p99_ms']:.3f} ms; batch {r['batch']}: "
                f"{r['batch_ms_per_frame']:.3f} ms/frame"
            )
    return 0


# --------------------------------------------------------------------------- make


def make_command(args: argparse.Namespace) -> int:
    import io

    import torch
    from faceret_train.bundle.export import export_bundle
    from faceret_train.checkpoint import (
        CHECKPOINT_FORMAT,
        CHECKPOINT_VERSION,
        CharacterState,
    )
    from faceret_train.core.atomic import write_bytes_atomic
    from faceret_train.methods.paper.config import get_config
    from faceret_train.methods.paper.model import Retargeter

    torch.manual_seed(args.seed)
    config = get_config(args.config)
    net = Retargeter(config.net_shape)
    chars = {}
    for key, rig, lmf in (
        ("a", args.a, args.a_landmarks),
        ("b", args.b, args.b_landmarks),
    ):
        mesh, _ = load_gltf(rig)
        lm = LandmarkFile.load(lmf).landmarks88(mesh.positions, str(lmf))
        chars[key] = CharacterState(
            name=Path(rig).stem,
            mesh=mesh,
            landmarks=lm,
            mean=mesh.positions.astype(np.float32),
            std=np.full((mesh.vertex_count, 3), 0.1, np.float32),
            norm_summary={},
            data={"rig": str(rig), "landmarks": str(lmf)},
        ).to_json()
    state = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "config": config.to_json(),
        "net": net.state_dict(),
        "a": chars["a"],
        "b": chars["b"],
        "iteration": 0,
    }
    note = (
        "UNTRAINED: random initial weights of the trainer's architecture, exported by "
        "faceret_train.bundle.export from tests/engine_bench.py make, for timing only"
    )
    out = export_bundle(state, args.out, training_extra={"note": note})
    buf = io.BytesIO()
    torch.save(state, buf)
    write_bytes_atomic(Path(out) / "checkpoint.pt", buf.getvalue())
    print(f"wrote {out} ({note})")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    t = sub.add_parser("time", help="time a bundle in onnxruntime-python and PyTorch eager")
    t.add_argument("bundle")
    t.add_argument("--threads", default="1,2", type=lambda s: [int(x) for x in s.split(",")])
    t.add_argument("--frames", type=int, default=300, help="batch-1 calls timed")
    t.add_argument("--batch", type=int, default=64)
    t.add_argument("--seconds", type=float, default=2.0)
    t.add_argument("--json", action="store_true")
    m = sub.add_parser("make", help="an untrained bundle of the trainer's architecture")
    for flag in ("--a", "--a-landmarks", "--b", "--b-landmarks", "--out"):
        m.add_argument(flag, type=Path, required=True)
    m.add_argument("--config", default="paper")
    m.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    return time_command(args) if args.command == "time" else make_command(args)


if __name__ == "__main__":
    sys.exit(main())
