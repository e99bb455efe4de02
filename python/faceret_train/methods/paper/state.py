"""The paper configuration's checkpoint: what it must hold (`check_state`), reading one
(`load_state`) and the exported graph it gives (`graph`, docs/bundle.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from ...checkpoint import CharacterState, Checks, kind_of, read_checkpoint
from ...core.errors import FaceretError, file_error
from .config import TrainConfig
from .model import PaperGraph, Retargeter

NAME = "paper"
NORMALISATION = "per-vertex standardisation"
# a network configuration is a handful of layers of at most a few thousand channels
_MAX_LAYERS, _MAX_CHANNELS = 64, 1 << 16


def check_state(state: dict[str, Any], checks: Checks) -> None:
    """The paper configuration's training state: the networks' tensors must be those of the
    configuration's shapes, so export and --resume can load them."""
    checks.of_type(state, "elapsed_s", float | int)
    checks.of_type(state, "world_size", int)
    for name in ("net", "opt_g", "opt_d"):
        checks.of_type(state, name, dict)
    checks.of_type(state, "samplers", list)
    checks.tensor(state, "torch_rng", ndim=1)
    for i, s in enumerate(state["samplers"]):
        if not (isinstance(s, torch.Tensor) and s.dtype == torch.uint8):
            checks.fail(f"'samplers'[{i}] is not a random-generator state")
    checks.of_type(state, "log", list)
    acc = state.get("acc")
    if not (isinstance(acc, tuple | list) and len(acc) == 3 and isinstance(acc[0], dict)):
        checks.fail("'acc' is not (sums, count, discriminator count)")
    try:
        config = TrainConfig.from_json(state["config"])
        shape = config.net_shape
        layers = (*shape.mesh_channels, *shape.pooled_channels, shape.latent_channels)
        if len(layers) > _MAX_LAYERS or not all(
            type(c) is int and 0 < c <= _MAX_CHANNELS for c in layers
        ):
            checks.fail(f"its configuration's channels {list(layers)[:8]} are not a network")
        with torch.device("meta"):  # shapes only, nothing allocated
            want = Retargeter(shape).state_dict()
    except FaceretError as e:
        checks.fail(str(e))
    except (TypeError, ValueError, RuntimeError) as e:
        checks.fail(f"its configuration does not build a network ({e})")
    have = state["net"]
    for key, t in want.items():
        got = have.get(key)
        if not isinstance(got, torch.Tensor) or got.shape != t.shape:
            shape = tuple(got.shape) if isinstance(got, torch.Tensor) else type(got).__name__
            checks.fail(f"'net.{key}' is {shape}, the configuration needs {tuple(t.shape)}")
    extra = sorted(set(have) - set(want))
    if extra:
        checks.fail(f"'net' has tensors the configuration does not: {extra[:3]}")


def load_state(path: Path) -> dict[str, Any]:
    """A paper checkpoint, checked (one-line errors naming the file)."""
    state = read_checkpoint(path)
    kind = kind_of(state)
    if kind != NAME:
        raise file_error(path, f"a --config {kind} checkpoint, not one of --config {NAME}")
    check_state(state, Checks(path))
    return state


def graph(state: dict[str, Any]) -> PaperGraph:
    """The exported graph of a paper checkpoint: its generators with the per-vertex
    standardisation of both characters inside."""
    config = TrainConfig.from_json(state["config"])
    net = Retargeter(config.net_shape)
    net.load_state_dict(state["net"])
    net.eval()
    a, b = CharacterState.from_json(state["a"]), CharacterState.from_json(state["b"])

    def t(x: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.ascontiguousarray(x, np.float32))

    return PaperGraph(net, t(a.mean), t(a.std), t(b.mean), t(b.std))
