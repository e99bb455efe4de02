"""JSON files read as strictly as the Rust side reads them (serde_json), with one-line errors
naming the file: UTF-8 only, no `NaN`/`Infinity` and no number that overflows to infinity,
nesting at most `MAX_DEPTH` levels deep (serde_json's recursion limit; Python's own parser
would raise RecursionError on deep input instead of an error a user can read)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from .errors import file_error
from .files import MAX_JSON_BYTES, read_regular

MAX_DEPTH = 127  # serde_json refuses the 128th nested list or object
_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


def read_json(path: str | Path, what: str) -> Any:
    """The JSON value in `path`; `what` names the expected content in errors ("a landmark
    file")."""
    p = Path(path)
    if p.is_dir():
        raise file_error(p, f"is a folder, not {what}")
    return parse_json(read_regular(p, MAX_JSON_BYTES), p, what)


def parse_json(data: bytes, path: str | Path, what: str) -> Any:
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise file_error(path, f"not {what}: not UTF-8 text (byte {e.start})") from None
    depth = nesting_depth(data)
    if depth > MAX_DEPTH:
        raise file_error(path, f"not {what}: nested {depth} levels deep (at most {MAX_DEPTH})")
    try:
        return json.loads(text, parse_constant=_refuse_constant, parse_float=_finite_float)
    except json.JSONDecodeError as e:
        raise file_error(
            path, f"not {what}: not valid JSON ({e.msg} at line {e.lineno} column {e.colno})"
        ) from None
    except ValueError as e:  # a constant or an infinite number
        raise file_error(path, f"not {what}: {e}") from None


MAX_VALUES = 1_000_000  # values a document faceret-train writes may hold (manifests: hundreds)


def count_values(value: Any, limit: int = MAX_VALUES) -> int:
    """The values (lists, objects and leaves) of a JSON-like value as `json.dumps` would write
    them, or `limit + 1` as soon as there are more: a list that refers to itself many times
    over (20 lists of 20, eight deep: 1.4 MB as a pickle) writes out 20⁸ leaves."""
    count, stack = 0, [value]
    while stack:
        v = stack.pop()
        count += 1
        if count > limit:
            return limit + 1
        if isinstance(v, dict):
            stack.extend(v.values())
        elif isinstance(v, (list, tuple)):
            stack.extend(v)
    return count


def nesting_depth(data: bytes) -> int:
    """The deepest nesting of lists and objects in JSON text (brackets inside strings do not
    count; the text need not be valid)."""
    bare = np.frombuffer(_STRING.sub(b'""', data), np.uint8)
    step = np.isin(bare, (91, 123)).astype(np.int64) - np.isin(bare, (93, 125))
    return int(np.cumsum(step).max(initial=0))


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _finite_float(text: str) -> float:
    value = float(text)
    if not np.isfinite(value):
        raise ValueError(f"the number {text[:40]} is out of range")
    return value
