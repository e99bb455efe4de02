"""The training checkpoint (`checkpoint.pt`): its format, writing it and reading it safely.

A checkpoint is plain data only: dicts with string (or integer) keys, lists, tuples, strings,
numbers, booleans, None and torch tensors, saved with `torch.save` (a zip of a pickle and the tensor
storages). Loading uses `torch.load(weights_only=True)`, whose unpickler builds those types
and nothing else, so a crafted file cannot run code: a pickle that asks for any other object
(`os.system` through `__reduce__`, a numpy array, a class instance) is refused before anything
is built. `save_checkpoint` converts numpy scalars to Python numbers and refuses everything
else that is not plain data, so what it writes always loads.

Every method's checkpoint shares the format and a header: `format`, `version`, `kind` (the
method; none: `paper`, the first), `config`, `iteration` and both characters as
`CharacterState`s. `read_checkpoint` checks those; each method checks the keys and types it
reads itself (`Method.check_state`, with `Checks`), and `methods.registry.load_checkpoint`
does both, so a file that is a checkpoint in name only gives a one-line error.
"""

from __future__ import annotations

import io
import math
import pickle
import re
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .core.atomic import write_bytes_atomic
from .core.errors import file_error
from .core.files import read_regular
from .core.jsonfile import MAX_VALUES, count_values
from .core.landmarks import LANDMARK_COUNT
from .core.mesh import Mesh
from .data import Character, CharacterData

CHECKPOINT_FORMAT = "faceret-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"
DEFAULT_KIND = "paper"  # no "kind" key: the paper configuration's training state

_SCALARS = (str, int, float, bool, type(None))
# what the uncompressed members of the zip may add up to, beyond the file's own size: torch
# stores tensors uncompressed, so more is a compressed bomb, not a checkpoint
_UNPACKED_SLACK = 1 << 20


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


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint and check the header every kind shares (`check_header`); every problem
    is a one-line `FaceretError` naming the file. The kind's own keys are its method's to check
    (`methods.registry.load_checkpoint` does both)."""
    p = Path(path)
    if p.is_dir():
        raise file_error(p, "is a folder, not a checkpoint file")
    if not p.exists():
        raise file_error(p, "no such checkpoint")
    state = _unpickle(p, read_regular(p))  # a FIFO or /dev/zero would block or never end
    check_header(state, p)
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


def kind_of(state: dict[str, Any]) -> str:
    """The method that wrote a checkpoint."""
    return str(state.get("kind", DEFAULT_KIND))


def check_header(state: Any, p: Path) -> None:
    """The keys and types every kind of checkpoint has (its method checks the rest)."""
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise file_error(p, "not a faceret checkpoint")
    version = state.get("version")
    if version != CHECKPOINT_VERSION or type(version) is not int:
        raise file_error(
            p, f"checkpoint version {version!r} is not supported (this faceret reads 1)"
        )
    checks = Checks(p)
    config = checks.of_type(state, "config", dict)
    checks.of_type(config, "name", str, "config.")
    iteration = checks.of_type(state, "iteration", int)
    if not 0 <= iteration < 2**63:
        checks.fail(f"'iteration' is {iteration}, not a count of steps")
    for key in ("a", "b"):
        checks.character(state, key)
    for key in ("config", "summary"):  # written into the bundle's manifest by export
        if key in state and count_values(state[key]) > MAX_VALUES:
            checks.fail(
                f"'{key}' holds more than {MAX_VALUES} values (lists that refer to each other "
                "over and over?)"
            )


def check_method_tensors(state: dict[str, Any], checks: Checks, tensors: dict[str, int]) -> None:
    """A checkpoint of a landmark-anchored latent (anchored, gcn): the alignment maps and each
    character's fitted `tensors` (name: rank) and landmarks are there with the right ranks
    (their graph reads them by name)."""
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
        if not (math.isfinite(bound) and bound > 0):
            checks.fail(f"'{c}_bound' is {bound}, not a positive number")
        _check_latent_shapes(state, checks, c, tensors)
    k3 = 3 * LANDMARK_COUNT
    for key in ("a_to_b", "b_to_a"):
        checks.shape(state[key], key, (k3, k3))


def _check_latent_shapes(
    state: dict[str, Any], checks: Checks, c: str, tensors: dict[str, int]
) -> None:
    """The shapes the graph multiplies together agree: the landmarks and rest mesh with the
    character's, the decoder's basis (3·88 × r), clamps (r), factors (r × q, q × 3V)."""
    v = int(state[c]["positions"].shape[0])
    checks.shape(state[f"{c}_landmarks"], f"{c}_landmarks", (LANDMARK_COUNT,))
    checks.shape(state[f"{c}_rest"], f"{c}_rest", (v, 3))
    got = {name: state[f"{c}_{name}"] for name in tensors}
    if "rbf" in got:
        checks.shape(got["rbf"], f"{c}_rbf", (v, LANDMARK_COUNT))
    if {"basis", "u", "vt"} <= got.keys():
        r = int(got["basis"].shape[1])
        checks.shape(got["basis"], f"{c}_basis", (3 * LANDMARK_COUNT, r))
        q = int(got["vt"].shape[0])
        checks.shape(got["vt"], f"{c}_vt", (q, 3 * v))
        checks.shape(got["u"], f"{c}_u", (r, q))
        for name in ("lo", "hi", "soft"):
            if name in got:
                checks.shape(got[name], f"{c}_{name}", (r,))


class Checks:
    """Checks of a checkpoint's keys; each failure is one line naming the file."""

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

    def shape(self, t: torch.Tensor, key: str, expected: tuple[int, ...]) -> None:
        if tuple(t.shape) != expected:
            self.fail(f"'{key}' has shape {tuple(t.shape)}, expected {expected}")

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


# --------------------------------------------------------------------------- characters


@dataclass
class CharacterState:
    """What export needs of a character: rest mesh, landmarks, normalisation, data info."""

    name: str
    mesh: Mesh
    landmarks: np.ndarray  # (88,)
    mean: np.ndarray  # (V, 3)
    std: np.ndarray  # (V, 3)
    norm_summary: dict[str, float]
    data: dict[str, Any]

    def to_json(self) -> dict[str, Any]:
        m = self.mesh
        return {
            "name": self.name,
            "positions": torch.from_numpy(np.ascontiguousarray(m.positions)),
            "triangles": torch.from_numpy(np.ascontiguousarray(m.triangles)),
            "morph_names": list(m.morph_names),
            "morph_deltas": torch.from_numpy(np.ascontiguousarray(m.morph_deltas)),
            "landmarks": torch.from_numpy(np.ascontiguousarray(self.landmarks)),
            "mean": torch.from_numpy(self.mean),
            "std": torch.from_numpy(self.std),
            "norm_summary": self.norm_summary,
            "data": self.data,
        }

    @staticmethod
    def from_json(d: dict[str, Any]) -> CharacterState:
        mesh = Mesh(
            positions=d["positions"].numpy(),
            triangles=d["triangles"].numpy(),
            morph_names=list(d["morph_names"]),
            morph_deltas=d["morph_deltas"].numpy(),
        )
        return CharacterState(
            name=d["name"],
            mesh=mesh,
            landmarks=d["landmarks"].numpy(),
            mean=d["mean"].numpy(),
            std=d["std"].numpy(),
            norm_summary=dict(d["norm_summary"]),
            data=dict(d["data"]),
        )

    @property
    def character(self) -> Character:
        return Character.from_mesh(self.name, self.mesh, self.landmarks)

    @staticmethod
    def of(d: CharacterData) -> CharacterState:
        ch = d.character
        return CharacterState(
            name=ch.name,
            mesh=ch.mesh,
            landmarks=ch.landmarks,
            mean=d.norm.mean,
            std=d.norm.std,
            norm_summary=d.norm.summary(ch.mesh.positions),
            data=d.describe(),
        )
