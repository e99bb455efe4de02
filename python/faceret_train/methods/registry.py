"""Every method by name — the one place that lists them — and reading a checkpoint checked for
its kind (the method that wrote it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..checkpoint import Checks, kind_of, read_checkpoint
from ..core.errors import FaceretError
from . import anchored, gcn
from .base import Method
from .paper import method as paper

METHODS: dict[str, Method] = {m.name: m for m in (paper.METHOD, anchored.METHOD, gcn.METHOD)}


def _known() -> str:
    names = list(METHODS)
    return f"{', '.join(names[:-1])} or {names[-1]}"


def method_of(state: dict[str, Any]) -> Method:
    """The method of a checkpoint state."""
    kind = kind_of(state)
    if kind not in METHODS:
        raise FaceretError(f"checkpoint: unknown kind {kind!r} ({_known()})")
    return METHODS[kind]


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint and check it: the header every kind has, then what its method reads;
    every problem is a one-line `FaceretError` naming the file."""
    p = Path(path)
    state = read_checkpoint(p)
    checks = Checks(p)
    kind = kind_of(state)
    if kind not in METHODS:
        checks.fail(f"unknown kind {kind!r} ({_known()})")
    METHODS[kind].check_state(state, checks)
    return state
