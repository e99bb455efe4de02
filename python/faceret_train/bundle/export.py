"""Export a checkpoint as a model bundle (docs/bundle.md): one ONNX graph with both
retargeting directions, the mesh tables as inputs, and the bundle's other files. The graph and
the manifest's normalisation come from the checkpoint's method (methods/registry.py)."""

from __future__ import annotations

import io
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnx
import torch
from torch.export import Dim

from ..checkpoint import CharacterState
from ..core.errors import FaceretError
from ..core.units import infer_units
from ..methods.registry import method_of
from .format import INPUT_NAMES, OUTPUT_NAMES, TABLE_INPUTS, TABLE_WIDTHS
from .read import graph_inputs
from .write import write_bundle

OPSET = 18


def bundle_graph(
    state: dict[str, Any],
) -> tuple[torch.nn.Module, CharacterState, CharacterState]:
    """The exportable module (inference mode, CPU) of a checkpoint, from its method."""
    graph = method_of(state).graph(state).eval()
    return graph, CharacterState.from_json(state["a"]), CharacterState.from_json(state["b"])


def example_inputs(a: CharacterState, b: CharacterState, frames: int = 2) -> tuple[Any, ...]:
    rng = np.random.default_rng(0)
    fa = a.mesh.positions[None] + rng.normal(0, 0.01, (frames, a.mesh.vertex_count, 3))
    fb = b.mesh.positions[None] + rng.normal(0, 0.01, (frames + 1, b.mesh.vertex_count, 3))
    feeds = graph_inputs(a.character, b.character, fa.astype(np.float32), fb.astype(np.float32))
    return tuple(torch.from_numpy(feeds[n]) for n in INPUT_NAMES)


def export_onnx(graph: torch.nn.Module, a: CharacterState, b: CharacterState) -> bytes:
    """The graph as ONNX bytes: opset 18, one file (no external data); frame counts and
    table widths are dynamic, vertex counts fixed (the per-vertex normalisation is inside)."""
    args = example_inputs(a, b)
    frames_a, frames_b = Dim("frames_a"), Dim("frames_b")
    dyn: dict[str, Any] = {"a_vertices": {0: frames_a}, "b_vertices": {0: frames_b}}
    for c in ("a", "b"):
        for table in TABLE_INPUTS:
            width = TABLE_WIDTHS.get(table)
            dyn[f"{c}_{table}"] = {1: Dim(f"{c}_{width}")} if width else None
    # the exporter logs a warning per torchvision operator it cannot register
    logging.getLogger("torch.onnx._internal.exporter._registration").setLevel(logging.ERROR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            graph,
            args,
            f=None,
            input_names=INPUT_NAMES,
            output_names=OUTPUT_NAMES,
            dynamic_shapes=dyn,
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
    if program is None:
        raise FaceretError("ONNX export produced no program")
    proto = program.model_proto
    for init in proto.graph.initializer:
        if init.data_location == onnx.TensorProto.EXTERNAL:
            raise FaceretError("ONNX export: an initializer went to external data")
    buf = io.BytesIO()
    onnx.save_model(proto, buf)
    return buf.getvalue()


def export_bundle(
    state: dict[str, Any],
    out_dir: str | Path,
    training_extra: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
) -> Path:
    """Write the bundle of a checkpoint (a loaded `state` dict) into `out_dir`."""
    graph, a, b = bundle_graph(state)
    normalisation = method_of(state).normalisation
    extra = {**state.get("summary", {}), **(training_extra or {})}
    return write_exported(
        out_dir, export_onnx(graph, a, b), state, a, b, normalisation, extra, metrics
    )


def character_units(c: CharacterState) -> str:
    """The unit of a character's mesh, read off its face (core/units.py)."""
    return infer_units(c.mesh.positions, c.landmarks)


def write_exported(
    out_dir: str | Path,
    onnx_bytes: bytes,
    state: dict[str, Any],
    a: CharacterState,
    b: CharacterState,
    normalisation_kind: str,
    training_extra: dict[str, Any] | None = None,
    metrics: dict[str, Any] | None = None,
) -> Path:
    """The bundle files of an exported graph, the manifest from the checkpoint's state."""
    config = state["config"]
    training: dict[str, Any] = {
        "config": config["name"],
        "hyperparameters": config,
        "iterations": int(state["iteration"]),
        "seed": config["seed"],
        "data": {"a": a.data, "b": b.data},
    }
    if training_extra:
        training.update(training_extra)
    normalisation = {"kind": normalisation_kind, "a": a.norm_summary, "b": b.norm_summary}
    return write_bundle(
        out_dir,
        onnx_bytes,
        {"a": (a.name, a.mesh, a.landmarks), "b": (b.name, b.mesh, b.landmarks)},
        normalisation,
        training,
        metrics,
        units={"a": character_units(a), "b": character_units(b)},
    )
