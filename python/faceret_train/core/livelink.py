"""Live Link Face CSV (ARKit blendshape curves) reading (mirrors crates/faceret/src/io/livelink.rs).

Columns: `Timecode` (HH:MM:SS:FF.fff, FF on a 60-frame base), `BlendShapeCount`, the ARKit
blendshapes in PascalCase, then head and eye rotations. Rows with `BlendShapeCount` 0 are tracking
losses and are skipped; values are clamped to [0, 1]; the frame rate is `round(1 / median(dt))`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .errors import file_error
from .files import read_regular
from .mesh import Animation

TIMECODE_FRAME_BASE = 60.0
DEFAULT_FPS = 30.0
# head and eye rotations are not blendshapes (prefixes, as in the Rust reader)
ROTATION_PREFIXES = ("HeadYaw", "HeadPitch", "HeadRoll", "LeftEye", "RightEye")


def is_rotation(column: str) -> bool:
    return column.startswith(ROTATION_PREFIXES)


def _whole(text: str) -> int:
    if not (text.isascii() and text.isdigit()):
        raise ValueError(text)
    return int(text)


def parse_timecode(text: str) -> float:
    """`HH:MM:SS:FF.fff` (frames on a 60-frame base; `;` accepted as a drop-frame separator)
    → seconds; ValueError when malformed."""
    fields = text.replace(";", ":").split(":")
    if len(fields) != 4 or "_" in fields[3]:
        raise ValueError(text)
    h, m, s = (_whole(x) for x in fields[:3])
    frames = float(fields[3])
    if not math.isfinite(frames) or frames < 0:
        raise ValueError(text)
    return (h * 60.0 + m) * 60.0 + s + frames / TIMECODE_FRAME_BASE


def estimate_fps(times: np.ndarray) -> float:
    """`round(1 / median dt)` over the increasing row intervals (dt > 1 µs; the upper median
    for an even count; halves round up), clamped to [1, 1000]; 30 when there are none (a
    single frame, or timecodes that never advance). Same rule as the Rust reader."""
    dt = np.diff(np.asarray(times, np.float64))
    dt = np.sort(dt[dt > 1e-6])
    if dt.size == 0:
        return DEFAULT_FPS
    median = float(dt[dt.size // 2])
    return float(min(max(math.floor(1.0 / median + 0.5), 1), 1000))


MAX_COLUMNS = 10_000  # io/livelink.rs's: each column costs memory per row and in reports


def parse_livelink_csv(text: str, path: str | Path, name: str | None = None) -> Animation:
    """Parse Live Link Face CSV text; `path` names the source in error messages."""
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise file_error(path, "empty file (expected a Live Link Face CSV header)", 1)
    width = lines[0].count(",") + 1
    if width > MAX_COLUMNS:
        raise file_error(
            path,
            f"the header has {width} columns, more than the {MAX_COLUMNS} faceret reads (a Live "
            "Link Face take has 61)",
            1,
        )
    header = [h.strip() for h in lines[0].lstrip("\ufeff").split(",")]
    width = len(header)
    if "Timecode" not in header or "BlendShapeCount" not in header:
        raise file_error(path, "not a Live Link Face CSV (no Timecode/BlendShapeCount column)", 1)
    time_col = header.index("Timecode")
    count_col = header.index("BlendShapeCount")
    curve_cols = [
        i for i in range(count_col + 1, width) if i != time_col and not is_rotation(header[i])
    ]
    if not curve_cols:
        raise file_error(path, "no blendshape columns after BlendShapeCount", 1)
    curve_names = [header[i] for i in curve_cols]
    times: list[float] = []
    rows: list[list[str]] = []
    row_lines: list[int] = []
    for n, raw in enumerate(lines[1:], start=2):
        if not raw.strip():
            continue
        fields = [f.strip() for f in raw.split(",")]
        if len(fields) <= count_col:
            raise file_error(path, f"row has {len(fields)} fields, no BlendShapeCount", n)
        try:
            if "_" in fields[count_col]:
                raise ValueError(fields[count_col])
            count = float(fields[count_col])
        except ValueError:
            raise file_error(path, f"bad BlendShapeCount '{fields[count_col]}'", n) from None
        if count == 0.0:
            continue  # tracking lost
        if len(fields) != width:
            raise file_error(path, f"row has {len(fields)} fields, the header {width}", n)
        try:
            times.append(parse_timecode(fields[time_col]))
        except ValueError:
            raise file_error(path, f"bad Timecode '{fields[time_col]}'", n) from None
        rows.append([fields[i] for i in curve_cols])
        row_lines.append(n)
    if not rows:
        raise file_error(path, "no tracked frames (every row has BlendShapeCount 0)")
    try:
        if any("_" in f for r in rows for f in r):
            raise ValueError("_")
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        for fields, n in zip(rows, row_lines, strict=True):
            for name, f in zip(curve_names, fields, strict=True):
                try:
                    if "_" in f:
                        raise ValueError(f)
                    float(f)
                except ValueError:
                    raise file_error(path, f"bad {name} value '{f}'", n) from None
        raise  # pragma: no cover
    # as 32-bit floats (the Rust reader's f32): beyond ±3.4e38 is infinite too
    finite = np.isfinite(values) & (np.abs(values) <= np.finfo(np.float32).max)
    bad = np.flatnonzero(~finite.all(axis=1))
    if bad.size:
        r = int(bad[0])
        c = int(np.flatnonzero(~finite[r])[0])
        raise file_error(path, f"{curve_names[c]} value is NaN or infinite", row_lines[r])
    weights = np.clip(values, 0.0, 1.0).astype(np.float32)
    fps = estimate_fps(np.array(times, np.float64))
    return Animation(
        name=name if name is not None else Path(path).stem,
        fps=fps,
        curve_names=curve_names,
        weights=weights,
    )


def load_livelink_csv(path: str | Path) -> Animation:
    """Load a Live Link Face CSV as a weights animation named after the file."""
    text = read_regular(path).decode("utf-8", errors="replace")
    return parse_livelink_csv(text, path)


__all__ = [
    "ROTATION_PREFIXES",
    "estimate_fps",
    "is_rotation",
    "load_livelink_csv",
    "parse_livelink_csv",
    "parse_timecode",
]
