"""Test vectors for the native backend's operators, computed by onnxruntime.

    python tests/native_ops_vectors.py [--out tests/vectors/native_ops.json]

For every operator the native backend runs (crates/faceret-native/src/operators.rs,
`OPERATORS`) it builds small one-operator ONNX graphs (attribute variants, broadcasting,
negative axes, older opsets' attribute forms) plus the fused forms the backend rewrites (a
graph convolution over a neighbour table, a product with a sparse constant matrix), runs each
in onnxruntime on seeded random inputs and writes the model, the inputs and onnxruntime's
outputs. `crates/faceret-native/tests/ops.rs` runs the same models in the native backend,
both folded at compile time and on the per-frame path, and compares. Operators it does not
run are written as models it must refuse, naming the operator.

Deterministic: the same onnx/onnxruntime give the same file.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import onnxruntime as ort
from numpy.typing import NDArray
from onnx import TensorProto, helper, numpy_helper

ROOT = Path(__file__).resolve().parent.parent
DTYPES = {
    np.dtype(np.float32): ("f32", TensorProto.FLOAT),
    np.dtype(np.int64): ("i64", TensorProto.INT64),
    np.dtype(np.bool_): ("bool", TensorProto.BOOL),
    np.dtype(np.int32): ("i64", TensorProto.INT32),
}

rng = np.random.default_rng(20240611)


def f32(*shape: int, lo: float = -2.0, hi: float = 2.0) -> NDArray[np.float32]:
    return rng.uniform(lo, hi, shape).astype(np.float32)


def i64(*values: int) -> NDArray[np.int64]:
    return np.array(values, dtype=np.int64)


def scalar(value: float, dtype: type = np.int64) -> NDArray[Any]:
    return np.array(value, dtype=dtype)


@dataclass
class Case:
    """One graph: `nodes` over named inputs; `dynamic` inputs take the per-frame path."""

    name: str
    op: str
    nodes: list[onnx.NodeProto]
    inputs: dict[str, NDArray[Any]]
    outputs: list[str]
    dynamic: set[str] = field(default_factory=set)
    opset: int = 18
    initializers: dict[str, NDArray[Any]] = field(default_factory=dict)


def one(
    name: str,
    op: str,
    inputs: dict[str, NDArray[Any]],
    dynamic: set[str] | None = None,
    opset: int = 18,
    node_inputs: list[str] | None = None,
    **attrs: Any,
) -> Case:
    """A one-node case: `op` on `inputs` (in order; `node_inputs` to leave some out)."""
    names = node_inputs if node_inputs is not None else list(inputs)
    node = helper.make_node(op, names, ["out"], name=f"{op.lower()}_node", **attrs)
    f32_inputs = {n for n, v in inputs.items() if v.dtype == np.float32}
    return Case(
        name, op, [node], inputs, ["out"], f32_inputs if dynamic is None else dynamic, opset
    )


def binary_cases() -> list[Case]:
    cases = []
    shapes = [
        ("same", (2, 3, 4), (2, 3, 4)),
        ("suffix", (2, 3, 4), (4,)),
        ("prefix", (2, 3, 4), (2, 3, 1)),
        ("general", (2, 1, 4), (3, 1)),
        ("scalar_left", (), (3, 4)),
    ]
    for op in ["Add", "Sub", "Mul", "Div", "Pow", "Max", "Min"]:
        for label, sa, sb in shapes:
            lo = 0.5 if op in ("Pow", "Div") else -2.0
            a, b = f32(*sa, lo=lo), f32(*sb, lo=lo)
            cases.append(one(f"{op}_{label}", op, {"a": a, "b": b}))
        if op != "Pow":
            a = np.array([[7, -7, 9, -9], [3, 0, -5, 12]], dtype=np.int64)
            b = np.array([2, 2, -4, 5], dtype=np.int64)
            cases.append(one(f"{op}_i64", op, {"a": a, "b": b}))
    return cases


def compare_cases() -> list[Case]:
    cases = []
    for op in ["Equal", "Greater"]:
        a = np.round(f32(2, 3, 4))
        b = np.round(f32(3, 1))
        cases.append(one(f"{op}_f32", op, {"a": a, "b": b}))
        cases.append(one(f"{op}_i64", op, {"a": i64(1, 2, 3, 4), "b": i64(3)}))
    bools = rng.uniform(size=(2, 3)) > 0.5
    cases.append(one("Equal_bool", "Equal", {"a": bools, "b": np.array([True, False, True])}))
    return cases


def where_cases() -> list[Case]:
    cond = rng.uniform(size=(2, 1, 4)) > 0.5
    return [
        one("Where_f32", "Where", {"c": cond, "x": f32(3, 4), "y": f32()}),
        one("Where_i64", "Where", {"c": cond, "x": i64(1, 2, 3, 4), "y": i64(-1)}, dynamic=set()),
    ]


def unary_cases() -> list[Case]:
    x = f32(2, 3, 5, lo=-10.0, hi=10.0)
    positive = f32(2, 3, 5, lo=0.1, hi=9.0)
    cases = [
        one("Neg", "Neg", {"x": x}),
        one("Neg_i64", "Neg", {"x": i64(3, -4, 0)}),
        one("Abs", "Abs", {"x": x}),
        one("Abs_i64", "Abs", {"x": i64(3, -4, 0)}),
        one("Sqrt", "Sqrt", {"x": positive}),
        one("Reciprocal", "Reciprocal", {"x": positive}),
        one("Relu", "Relu", {"x": x}),
        one("Sigmoid", "Sigmoid", {"x": x}),
        one("LeakyRelu", "LeakyRelu", {"x": x}),
        one("LeakyRelu_alpha", "LeakyRelu", {"x": x}, alpha=0.2),
        one("Elu", "Elu", {"x": x}),
        one("Elu_alpha", "Elu", {"x": x}, alpha=0.5),
        one("Identity", "Identity", {"x": x}),
        one("Identity_i64", "Identity", {"x": i64(1, 2)}),
    ]
    return cases


def clip_cases() -> list[Case]:
    x = f32(3, 4)
    lo, hi = scalar(-0.5, np.float32), scalar(0.7, np.float32)
    return [
        one("Clip_both", "Clip", {"x": x, "lo": lo, "hi": hi}, dynamic={"x"}),
        one("Clip_max_only", "Clip", {"x": x, "hi": hi}, {"x"}, node_inputs=["x", "", "hi"]),
        one("Clip_none", "Clip", {"x": x}),
        one("Clip_opset7_attrs", "Clip", {"x": x}, opset=7, min=-0.3, max=0.4),
    ]


def cast_cases() -> list[Case]:
    x = np.array([[-2.7, -0.5, 0.0], [0.4, 1.5, 3.9]], dtype=np.float32)
    ints = i64(-3, 0, 5)
    bools = np.array([True, False, True])
    return [
        one("Cast_f32_to_i64", "Cast", {"x": x}, to=TensorProto.INT64),
        one("Cast_f32_to_i32", "Cast", {"x": x}, to=TensorProto.INT32),
        one("Cast_f32_to_bool", "Cast", {"x": x}, to=TensorProto.BOOL),
        one("Cast_i64_to_f32", "Cast", {"x": ints}, to=TensorProto.FLOAT),
        one("Cast_i64_to_bool", "Cast", {"x": ints}, to=TensorProto.BOOL),
        one("Cast_bool_to_f32", "Cast", {"x": bools}, to=TensorProto.FLOAT),
        one("Cast_bool_to_i64", "Cast", {"x": bools}, to=TensorProto.INT64),
    ]


def shape_op_cases() -> list[Case]:
    x = f32(2, 3, 4)
    d = {"x"}
    cases = [
        one("Reshape_infer", "Reshape", {"x": x, "s": i64(4, -1)}, d),
        one("Reshape_copy_zero", "Reshape", {"x": x, "s": i64(0, -1)}, d),
        one("Reshape_allowzero", "Reshape", {"x": f32(2, 0, 3), "s": i64(0, 6)}, d, allowzero=1),
        one("Transpose_perm", "Transpose", {"x": x}, perm=[2, 0, 1]),
        one("Transpose_default", "Transpose", {"x": x}),
        one("Transpose_unit_dims", "Transpose", {"x": f32(1, 3, 4)}, perm=[1, 0, 2]),
        one("Transpose_i64", "Transpose", {"x": np.arange(6, dtype=np.int64).reshape(2, 3)}),
        one("Gather_axis0_negative", "Gather", {"x": x, "i": i64(1, -2, 0)}, d, axis=0),
        one(
            "Gather_axis1_2d",
            "Gather",
            {"x": x, "i": np.array([[0, 2], [1, 1]], np.int64)},
            d,
            axis=1,
        ),
        one("Gather_last_axis", "Gather", {"x": x, "i": i64(3, 0)}, d, axis=-1),
        one("Gather_scalar_index", "Gather", {"x": x, "i": scalar(2)}, d, axis=1),
        one("Gather_i64_data", "Gather", {"x": i64(5, 6, 7), "i": i64(2, 0)}, set()),
        one(
            "Concat_axis1",
            "Concat",
            {"a": f32(2, 1, 4), "b": f32(2, 3, 4), "c": f32(2, 2, 4)},
            axis=1,
        ),
        one("Concat_last", "Concat", {"a": f32(2, 3), "b": f32(2, 1)}, axis=-1),
        one("Concat_i64", "Concat", {"a": i64(1, 2), "b": i64(3)}, axis=0),
        one(
            "Slice_steps",
            "Slice",
            {"x": x, "st": i64(-1, 0), "en": i64(-100, 4), "ax": i64(1, 2), "sp": i64(-1, 2)},
            d,
        ),
        one("Slice_no_axes", "Slice", {"x": x, "st": i64(1), "en": i64(1000)}, d),
        one("Slice_empty", "Slice", {"x": x, "st": i64(2), "en": i64(1), "ax": i64(2)}, d),
        one(
            "Slice_opset9_attrs",
            "Slice",
            {"x": x},
            opset=9,
            starts=[0, 1],
            ends=[1, 3],
            axes=[0, 2],
        ),
        one("Unsqueeze", "Unsqueeze", {"x": x, "ax": i64(0, -1)}, d),
        one("Unsqueeze_opset11_attr", "Unsqueeze", {"x": x}, opset=11, axes=[1]),
        one("Squeeze_axes", "Squeeze", {"x": f32(2, 1, 3, 1), "ax": i64(-1)}, {"x"}),
        one("Squeeze_all", "Squeeze", {"x": f32(1, 3, 1)}),
        one("Squeeze_opset11_attr", "Squeeze", {"x": f32(2, 1, 3)}, opset=11, axes=[1]),
        one("Expand", "Expand", {"x": f32(3, 1), "s": i64(2, 3, 4)}, d),
        one("Expand_i64", "Expand", {"x": i64(1, 2), "s": i64(3, 1)}, set()),
        one("Shape", "Shape", {"x": x}),
        one("Shape_start", "Shape", {"x": x}, start=1),
        one("Shape_start_end", "Shape", {"x": x}, start=-2, end=-1),
        one("ConstantOfShape_default", "ConstantOfShape", {"s": i64(2, 3)}),
        one(
            "ConstantOfShape_i64",
            "ConstantOfShape",
            {"s": i64(4)},
            value=numpy_helper.from_array(i64(7)),
        ),
        one(
            "ConstantOfShape_f32",
            "ConstantOfShape",
            {"s": i64(1, 2)},
            value=numpy_helper.from_array(np.array([1.5], np.float32)),
        ),
        one("Range_i64", "Range", {"a": scalar(0), "b": scalar(10), "c": scalar(3)}, set()),
        one(
            "Range_f32",
            "Range",
            {"a": scalar(1, np.float32), "b": scalar(2, np.float32), "c": scalar(0.25, np.float32)},
            set(),
        ),
        one("Range_negative", "Range", {"a": scalar(5), "b": scalar(-4), "c": scalar(-2)}, set()),
    ]
    constant = [
        ("Constant_tensor", {"value": numpy_helper.from_array(f32(2, 2))}),
        ("Constant_value_float", {"value_float": 2.5}),
        ("Constant_value_ints", {"value_ints": [3, 1, 4]}),
    ]
    for name, attrs in constant:
        node = helper.make_node("Constant", [], ["out"], name="constant_node", **attrs)
        cases.append(Case(name, "Constant", [node], {}, ["out"]))
    return cases


def reduce_cases() -> list[Case]:
    x = f32(2, 3, 4)
    d = {"x"}
    return [
        one("ReduceSum_axis", "ReduceSum", {"x": x, "ax": i64(1)}, d, keepdims=0),
        one("ReduceSum_two_axes_kept", "ReduceSum", {"x": x, "ax": i64(0, -1)}, d),
        one("ReduceSum_all", "ReduceSum", {"x": x}, keepdims=0),
        one("ReduceSum_noop", "ReduceSum", {"x": x}, noop_with_empty_axes=1),
        one("ReduceSum_opset11_attr", "ReduceSum", {"x": x}, opset=11, axes=[2], keepdims=1),
        one("ReduceMean_axis", "ReduceMean", {"x": x, "ax": i64(-1)}, d),
        one("ReduceMean_opset13_attr", "ReduceMean", {"x": x}, opset=13, axes=[0, 1], keepdims=0),
        one("ReduceL2_last", "ReduceL2", {"x": x, "ax": i64(-1)}, d),
        one("ReduceL2_all", "ReduceL2", {"x": x}, keepdims=0),
        one("ReduceMax_axis", "ReduceMax", {"x": x, "ax": i64(1)}, d, keepdims=0),
    ]


def linalg_cases() -> list[Case]:
    cases = [
        one("MatMul_2d", "MatMul", {"a": f32(3, 4), "b": f32(4, 5)}),
        one("MatMul_batch_rows", "MatMul", {"a": f32(2, 3, 4), "b": f32(4, 17)}),
        one("MatMul_broadcast_batch", "MatMul", {"a": f32(2, 1, 3, 4), "b": f32(3, 4, 2)}),
        one("MatMul_vector_left", "MatMul", {"a": f32(4), "b": f32(4, 3)}),
        one("MatMul_vector_right", "MatMul", {"a": f32(3, 4), "b": f32(4)}),
        one("MatMul_wide", "MatMul", {"a": f32(2, 8), "b": f32(8, 520)}),
        one("Gemm_plain", "Gemm", {"a": f32(3, 4), "b": f32(4, 5)}),
        one(
            "Gemm_trans_alpha_beta_row",
            "Gemm",
            {"a": f32(4, 3), "b": f32(5, 4), "c": f32(5)},
            transA=1,
            transB=1,
            alpha=0.5,
            beta=2.0,
        ),
        one("Gemm_full_c", "Gemm", {"a": f32(3, 4), "b": f32(4, 5), "c": f32(3, 5)}),
        one("Gemm_column_c", "Gemm", {"a": f32(3, 4), "b": f32(4, 5), "c": f32(3, 1)}),
        one("Gemm_scalar_c", "Gemm", {"a": f32(3, 4), "b": f32(4, 5), "c": f32(1)}, beta=0.5),
        one(
            "Einsum_vertex_channels",
            "Einsum",
            {"a": f32(2, 5, 3), "b": f32(3, 4)},
            equation="fvc,co->fvo",
        ),
        one(
            "Einsum_batched",
            "Einsum",
            {"a": f32(2, 3, 4), "b": f32(2, 4, 5)},
            equation="bij,bjk->bik",
        ),
        one("Einsum_transposed", "Einsum", {"a": f32(3, 4), "b": f32(5, 4)}, equation="ij,kj->ik"),
        one("Einsum_vector", "Einsum", {"a": f32(3, 4), "b": f32(4)}, equation="ij,j->i"),
        one(
            "BatchNormalization",
            "BatchNormalization",
            {
                "x": f32(2, 3, 4),
                "s": f32(3),
                "b": f32(3),
                "m": f32(3),
                "v": f32(3, lo=0.5, hi=2.0),
            },
            {"x"},
            epsilon=1e-3,
        ),
    ]
    return cases


def fused_cases() -> list[Case]:
    """The forms the plan rewrites into sparse products, with constant tables."""
    v, width = 10, 4
    idx = rng.integers(-v, v, (v, width)).astype(np.int64)
    w = f32(v, width, 1)
    x = f32(2, v, 3)
    conv = [
        helper.make_node("Gather", ["x", "idx"], ["g"], axis=1, name="nbr"),
        helper.make_node("Mul", ["g", "w"], ["gw"], name="weigh"),
        helper.make_node("ReduceSum", ["gw", "ax"], ["out"], keepdims=0, name="sum"),
    ]
    flat = [
        helper.make_node("Gather", ["x", "idx_flat"], ["g0"], axis=1, name="nbr"),
        helper.make_node("Reshape", ["g0", "shape"], ["g"], name="split"),
        helper.make_node("Mul", ["w2", "g"], ["gw"], name="weigh"),
        helper.make_node("ReduceSum", ["gw", "ax"], ["out"], keepdims=0, name="sum"),
    ]
    pool = np.zeros((6, v), np.float32)
    pool[np.arange(6), rng.integers(0, v, 6)] = 1.0
    pool[0, 3] = 0.5
    return [
        Case(
            "fused_graph_convolution",
            "ReduceSum",
            conv,
            {"x": x, "idx": idx, "w": w, "ax": i64(2)},
            ["out"],
            {"x"},
        ),
        Case(
            "fused_graph_convolution_flat_index",
            "Gather",
            flat,
            {
                "x": x,
                "idx_flat": idx.reshape(-1),
                "shape": i64(2, v, width, 3),
                "w2": f32(v, width, 1),
                "ax": i64(2),
            },
            ["out"],
            {"x"},
        ),
        Case(
            "fused_sparse_matmul",
            "MatMul",
            [helper.make_node("MatMul", ["p", "x"], ["out"], name="pool")],
            {"p": pool, "x": x},
            ["out"],
            {"x"},
        ),
    ]


def refused_cases() -> list[tuple[str, onnx.ModelProto, str]]:
    """Models the native backend must refuse, with the text its error must contain."""
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [2, 3])
    y = helper.make_tensor_value_info("out", TensorProto.FLOAT, None)

    def model(node: onnx.NodeProto) -> onnx.ModelProto:
        g = helper.make_graph([node], "refused", [x], [y])
        return helper.make_model(g, opset_imports=[helper.make_opsetid("", 18)], ir_version=8)

    return [
        (
            "Tanh",
            model(helper.make_node("Tanh", ["x"], ["out"], name="t")),
            "Tanh node 't': operator Tanh is not supported",
        ),
        (
            "Softplus",
            model(helper.make_node("Softplus", ["x"], ["out"], name="s")),
            "operator Softplus is not supported",
        ),
        (
            "Cast_float16",
            model(helper.make_node("Cast", ["x"], ["out"], name="c", to=TensorProto.FLOAT16)),
            "Cast to element type 10 is not supported",
        ),
        (
            "custom_domain",
            model(helper.make_node("Gelu", ["x"], ["out"], name="g", domain="com.microsoft")),
            "operator com.microsoft:Gelu is not supported",
        ),
    ]


def tensor_json(a: NDArray[Any]) -> dict[str, Any]:
    kind, _ = DTYPES[a.dtype]
    values = a.reshape(-1).tolist()
    return {"dtype": kind, "shape": list(a.shape), "data": values}


def build(case: Case) -> tuple[bytes, list[NDArray[Any]]]:
    inputs = [
        helper.make_tensor_value_info(n, DTYPES[v.dtype][1], list(v.shape))
        for n, v in case.inputs.items()
    ]
    outputs = [onnx.ValueInfoProto(name=n) for n in case.outputs]
    graph = helper.make_graph(case.nodes, case.name, inputs, outputs)
    ir = 8 if case.opset >= 13 else 6
    model = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", case.opset)], ir_version=ir
    )
    data = model.SerializeToString()
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    sess = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
    got = sess.run(case.outputs, dict(case.inputs))
    return data, [np.asarray(g) for g in got]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "tests/vectors/native_ops.json")
    args = ap.parse_args(argv)
    cases = (
        binary_cases()
        + compare_cases()
        + where_cases()
        + unary_cases()
        + clip_cases()
        + cast_cases()
        + shape_op_cases()
        + reduce_cases()
        + linalg_cases()
        + fused_cases()
    )
    written = []
    for case in cases:
        data, outs = build(case)
        written.append(
            {
                "name": case.name,
                "op": case.op,
                "opset": case.opset,
                "model": data.hex(),
                "inputs": [
                    {"name": n, "dynamic": n in case.dynamic, **tensor_json(v)}
                    for n, v in case.inputs.items()
                ],
                "outputs": [
                    {"name": n, **tensor_json(o.astype(np.int64) if o.dtype == np.int32 else o)}
                    for n, o in zip(case.outputs, outs, strict=True)
                ],
            }
        )
    refused = [
        {"name": name, "model": m.SerializeToString().hex(), "error": text}
        for name, m, text in refused_cases()
    ]
    doc = {
        "about": "by tests/native_ops_vectors.py, for crates/faceret-native/tests/ops.rs",
        "onnxruntime": ort.__version__,
        "cases": written,
        "refused": refused,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp")
    tmp.write_text(json.dumps(doc, indent=None, separators=(",", ":")) + "\n")
    tmp.replace(args.out)
    ops = sorted({c["op"] for c in written})
    print(f"wrote {args.out}: {len(written)} cases of {len(ops)} operators, {len(refused)} refused")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
