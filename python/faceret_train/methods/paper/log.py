"""The paper configuration's training log: its columns and the CSV written beside the
checkpoint (`train_log.csv`)."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from ...core.atomic import write_text_atomic

LOG_FIELDS = [
    "iteration",
    "elapsed_s",
    "ms_per_iteration",
    "loss_g",
    "rec",
    "cyc",
    "adv_g",
    "loss_d",
    "test_rec_a",
    "test_rec_b",
    "test_cyc_a",
    "test_cyc_b",
]


def write_log_csv(path: Path, log: list[dict[str, float]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=LOG_FIELDS, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for row in log:
        w.writerow({k: _fmt(row.get(k)) for k in LOG_FIELDS})
    write_text_atomic(path, buf.getvalue())


def _fmt(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if float(v).is_integer() and abs(v) < 1e15:
        return str(int(v))
    return f"{v:.6g}"
