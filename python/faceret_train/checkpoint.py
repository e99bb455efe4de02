"""The training checkpoint (`checkpoint.pt`): its format, writing it and reading it safely.

A checkpoint is plain data only: dicts with string (or integer) keys, lists, tuples, strings,
numbers, booleans, None and torch tensors, saved with `torch.save` (a zip of a pickle and the tensor
storages). Loading uses `torch.load(weights_only=True)`, whose unpickler builds those types
and nothing else, so a crafted file cannot run code: a pickle that asks for any other object
(`os.system` through `__reduce__`, a numpy array, a class instance) is refused before anything
is built. `save_checkpoint` converts numpy scalars to Python numbers and refuses everything
else that is not plain data, so what it writes always loads.

Three kinds share the format: the paper configuration's training state (train.py: networks,
optimisers, sampler and torch random states as uint8 tensors, the log), the anchored fit
(anchored.py, `"kind": "anchored"`: the fitted matrices) and the gcn configuration (gcn.py,
`"kind": "gcn"`: its decoders' weights and the alignment). `load_checkpoint` checks the keys
and types each needs, so a file that is a checkpoint in name only gives a one-line error.
"""

from __future__ import annotations

import io
import pickle
import re
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .atomic import write_bytes_atomic
from .errors import FaceretError, file_error
from .landmarks import LANDMARK_COUNT

CHECKPOINT_FORMAT = "faceret-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"
KIND_PAPER = "paper"  # no "kind" key: the paper configuration's training state
KIND_ANCHORED = "anchored"
KIND_GCN = "gcn"
# the fitted tensors (and their ranks) each closed-form or gcn kind needs, per character
_METHOD_TENSORS = {
    KIND_ANCHORED: {"rbf": 2, "basis": 2, "lo": 1, "hi": 1, "soft": 1, "u": 2, "vt": 2},
    KIND_GCN: {"rbf": 2, "basis": 2, "lo": 1, "hi": 1, "soft": 1, "u": 2, "vt": 2},
}

_SCALARS = (str, int, float, bool, type(None))
# what the uncompressed members of the zip may add up to, beyond the file's own size: torch
# stores tensors uncompressed, so more is a compressed bomb, not a checkpoint
_UNPACKED_SLACK = 1 << 20
# a network configuration is a handful of layers of at most a few thousand channels
_MAX_LAYERS, _MAX_CHANNELS = 64, 1 << 16


def plain(value: Any, where: str = "checkpoint") -> Any:
    """`value` as plain data: numpy scalars become Python numbers, `Path`s strings, tuples
    stay tuples; anything else that is not a tensor is refused (a programming error: every
    checkpoint must load with `weights_only=True`)."""
    if isinstance(value, torch.Tensor):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if type(value) in _SCALARS:
        return value
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        out: dict[Any, Any] = {}
        for k, v in value.items():
            if type(k) not in (str, int):  # optimiser states key their parameters by number
                raise TypeError(f"{where}: key {k!r} is neither a string nor an integer")
            out[k] = plain(v, f"{where}.{k}")
        return out
    if isinstance(value, list | tuple):
        items = [plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(items) if isinstance(value, tuple) else items
    raise TypeError(f"{where}: {type(value).__name__} is not plain data (tensors, numbers, ...)")


def checkpoint_bytes(state: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    torch.save(plain(state), buf)
    return buf.getvalue()


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write `state` (plain data, see `plain`) to `path` atomically."""
    write_bytes_atomic(Path(path), checkpoint_bytes(state))  # its errors name the file


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read and check a checkpoint; every problem is a one-line `FaceretError` naming it."""
    p = Path(path)
    if p.is_dir():
        raise file_error(p, "is a folder, not a checkpoint file")
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise file_error(p, "no such checkpoint") from None
    except OSError as e:
        raise file_error(p, f"cannot read the checkpoint ({e.strerror or e})") from None
    state = _unpickle(p, data)
    check_checkpoint(state, p)
    return state


def _unpickle(p: Path, data: bytes) -> Any:
    if not data:
        raise file_error(p, "not a faceret checkpoint (the file is empty)")
    # only torch's zip format (torch.save's since 1.6): the legacy stream format allocates the
    # storage sizes it declares before reading them
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            unpacked = sum(i.file_size for i in z.infolist())
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        raise file_error(p, "not a faceret checkpoint (not a torch.save zip file)") from None
    if unpacked > len(data) + _UNPACKED_SLACK:
        raise file_error(
            p, f"not a faceret checkpoint (its members unpack to {unpacked} bytes from {len(data)})"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        found = re.search(r"GLOBAL ([\w.]+)", str(e))
        what = f" ({found.group(1)})" if found else ""
        raise file_error(
            p,
            f"refused: it asks to build objects other than plain data{what}, which could run "
            "code; a faceret checkpoint holds only tensors, numbers, strings, lists and dicts",
        ) from None
    except (RuntimeError, ValueError, EOFError, OSError, zipfile.BadZipFile, KeyError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise file_error(p, f"not a faceret checkpoint ({first})") from None
    except RecursionError:
        raise file_error(p, "not a faceret checkpoint (nested too deeply)") from None


# --------------------------------------------------------------------------- checks


def check_checkpoint(state: Any, p: Path) -> None:
    """The keys and types every consumer of a checkpoint reads (export, --resume)."""
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise file_error(p, "not a faceret checkpoint")
    version = state.get("version")
    if version != CHECKPOINT_VERSION or type(version) is not int:
        raise file_error(
            p, f"checkpoint version {version!r} is not supported (this faceret reads 1)"
        )
    kind = state.get("kind", KIND_PAPER)
    checks = _Checks(p)
    checks.of_type(state, "config", dict)
    checks.of_type(state, "iteration", int)
    for key in ("a", "b"):
        checks.character(state, key)
    if kind == KIND_PAPER:
        _check_paper(state, checks)
    elif kind in _METHOD_TENSORS:
        _check_method(state, checks, _METHOD_TENSORS[kind])
    else:
        checks.fail(f"unknown kind {kind!r} (paper, anchored or gcn)")


def _check_method(state: dict[str, Any], checks: _Checks, tensors: dict[str, int]) -> None:
    """An anchored or gcn checkpoint: the alignment maps and each character's fitted tensors
    and landmarks are there with the right ranks (their graph reads them by name)."""
    for key in ("a_to_b", "b_to_a"):
        checks.tensor(state, key, 2)
    for c in ("a", "b"):
        checks.tensor(state, f"{c}_landmarks", 1)
        checks.tensor(state, f"{c}_rest", 2)
        for name, ndim in tensors.items():
            checks.tensor(state, f"{c}_{name}", ndim)
        bound = state.get(f"{c}_bound")
        if type(bound) not in (int, float):
            checks.fail(f"'{c}_bound' is {type(bound).__name__}, not a number")


def _check_paper(state: dict[str, Any], checks: _Checks) -> None:
    """The paper configuration's training state: the networks' tensors must be those of the
    configuration's shapes, so export and --resume can load them."""
    from .model import Retargeter
    from .train import TrainConfig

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


class _Checks:
    def __init__(self, p: Path) -> None:
        self.p = p

    def fail(self, message: str) -> None:
        raise file_error(self.p, f"not a usable faceret checkpoint: {message}")

    def of_type(self, d: dict[str, Any], key: str, t: Any, where: str = "") -> Any:
        if key not in d:
            self.fail(f"no '{where}{key}'")
        v = d[key]
        if not isinstance(v, t) or (isinstance(v, bool) and t is int):
            self.fail(f"'{where}{key}' is a {type(v).__name__}")
        return v

    def tensor(self, d: dict[str, Any], key: str, ndim: int, where: str = "") -> torch.Tensor:
        t = self.of_type(d, key, torch.Tensor, where)
        if t.ndim != ndim:
            self.fail(f"'{where}{key}' has {t.ndim} dimensions, expected {ndim}")
        return t

    def character(self, state: dict[str, Any], key: str) -> None:
        c = self.of_type(state, key, dict)
        w = f"{key}."
        pos = self.tensor(c, "positions", 2, w)
        v = int(pos.shape[0])
        if pos.shape[1] != 3 or v == 0:
            self.fail(f"'{w}positions' has shape {tuple(pos.shape)}, expected (V, 3)")
        tris = self.tensor(c, "triangles", 2, w)
        if tris.shape[1] != 3 or tris.dtype.is_floating_point:
            self.fail(f"'{w}triangles' has shape {tuple(tris.shape)}, expected (T, 3) integers")
        if tris.numel() and (int(tris.min()) < 0 or int(tris.max()) >= v):
            self.fail(f"'{w}triangles' refer past the {v} vertices")
        names = self.of_type(c, "morph_names", list, w)
        if not all(isinstance(n, str) for n in names):
            self.fail(f"'{w}morph_names' are not all strings")
        deltas = self.tensor(c, "morph_deltas", 3, w)
        if names and tuple(deltas.shape) != (len(names), v, 3):
            self.fail(f"'{w}morph_deltas' has shape {tuple(deltas.shape)}")
        lm = self.tensor(c, "landmarks", 1, w)
        if (
            lm.dtype.is_floating_point
            or lm.numel() != LANDMARK_COUNT
            or not (0 <= int(lm.min()) and int(lm.max()) < v)
        ):
            self.fail(f"'{w}landmarks' are not {LANDMARK_COUNT} vertex indices")
        for name in ("mean", "std"):
            t = self.tensor(c, name, 2, w)
            if tuple(t.shape) != (v, 3):
                self.fail(f"'{w}{name}' has shape {tuple(t.shape)}, expected ({v}, 3)")
        self.of_type(c, "name", str, w)
        self.of_type(c, "norm_summary", dict, w)
        data = self.of_type(c, "data", dict, w)
        self.of_type(data, "fingerprint", str, f"{w}data.")
