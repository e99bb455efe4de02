"""What every retargeting method shares: the interface the command line, the exporter and the
checkpoint reader see (`Method`: configure, fit, graph, normalisation, checkpoint check), the
fit's inputs (`FitOptions`, `FitJob`) and what it returns (`FitResult`), and the few helpers
the methods have in common.

A method is one entry of `registry.METHODS`; nothing outside its own module knows more of it
than this interface, so a new method is a module and a line in the registry.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..bundle.format import FILES, MANIFEST, MODEL
from ..checkpoint import CHECKPOINT_NAME, Checks
from ..core.errors import FaceretError
from ..data import Character

LOG_NAME = "train_log.csv"
CURVE_NAME = "loss_curve.png"
# every file a fit may write into its folder: the checkpoint, the training log and its curve,
# the bundle's files
FIT_OUTPUTS = (
    CHECKPOINT_NAME,
    LOG_NAME,
    CURVE_NAME,
    MODEL,
    MANIFEST,
    FILES["a"]["rest"],
    FILES["b"]["rest"],
    FILES["a"]["landmarks"],
    FILES["b"]["landmarks"],
)


@dataclass(frozen=True)
class FitOptions:
    """What the user asked of a fit (None: not given); each method takes what it has."""

    iterations: int | None = None
    frames: int | None = None
    seed: int | None = None
    align: str | None = None
    match: str | None = None
    pairing: str | None = None
    resume: bool = False
    checkpoint_every: int | None = None
    device: str = "auto"
    threads: int | None = None
    world_size: int = 1  # processes of this run (torchrun's WORLD_SIZE)


@dataclass
class FitJob:
    """One fit: both characters and their animations, the bundle folder, how to run."""

    source: Character
    source_anims: list[Path]
    target: Character
    target_anims: list[Path]
    out_dir: Path
    options: FitOptions = field(default_factory=FitOptions)
    progress: bool = True
    warn: Callable[[str], None] | None = None

    def inputs(self) -> dict[str, Any]:
        """The keyword arguments every method's fit function takes from the job."""
        return {
            "source": self.source,
            "source_anims": list(self.source_anims),
            "target": self.target,
            "target_anims": list(self.target_anims),
            "out_dir": self.out_dir,
            "progress": self.progress,
        }


@dataclass(frozen=True)
class FitResult:
    """What a fit made, for the `fit` command to export and print (data flows one way: the
    methods never see the exporter, which reads them)."""

    # the checkpoint state the fit wrote, the exporter's input; None in a torchrun process
    # other than the first, which writes no checkpoint and exports nothing
    state: dict[str, Any] | None
    # the lines that sum the run up for the user
    lines: list[str]
    # facts of the run for the bundle manifest's `training` that the checkpoint does not hold
    training: dict[str, Any] | None = None


@dataclass(frozen=True)
class Method:
    """A retargeting method as the rest of faceret sees it."""

    name: str
    # the run's configuration from the user's options, refusing those the method does not take
    configure: Callable[[FitOptions], Any]
    # fits into the job's folder: writes the checkpoint, returns it with the lines that sum
    # the run up (the command exports the bundle)
    fit: Callable[[FitJob, Any], FitResult]
    # the exported graph (docs/bundle.md) of one of its checkpoints
    graph: Callable[[dict[str, Any]], Any]
    # the bundle manifest's `normalisation.kind`
    normalisation: str
    # refuses a checkpoint of this kind that lacks what `graph` (or a resumed fit) reads
    check_state: Callable[[dict[str, Any], Checks], None]
    # a stopped fit continues with --resume
    resumable: bool = False


def data_overrides(options: FitOptions) -> dict[str, Any]:
    """`frames` and `seed`, which every configuration has."""
    out: dict[str, Any] = {}
    if options.frames is not None:
        out["frames"] = options.frames
    if options.seed is not None:
        out["seed"] = options.seed
    return out


def check_outputs_spare_inputs(out: Path, inputs: list[Path]) -> None:
    """No input may be one of the files the run writes."""
    outputs = {(out / name).resolve() for name in FIT_OUTPUTS}
    for p in inputs:
        if Path(p).resolve() in outputs:
            raise FaceretError(f"{p}: an input cannot be one of the run's outputs in {out}")


def plateau_iteration(log: list[dict[str, float]], key: str = "loss_g", tol: float = 0.02) -> int:
    """The first logged iteration after which the loss (smoothed over ~10% of the run) never
    falls more than `tol` (relative) below its value there; the end when it never settles."""
    rows = [r for r in log if not math.isnan(r.get(key, math.nan))]
    if len(rows) < 3:
        return int(rows[-1]["iteration"]) if rows else 0
    v = np.array([r[key] for r in rows], np.float64)
    win = max(1, len(v) // 10)
    kernel = np.ones(win) / win
    smooth = np.convolve(np.pad(v, (win - 1, 0), mode="edge"), kernel, mode="valid")
    future_min = np.minimum.accumulate(smooth[::-1])[::-1]
    for i in range(len(smooth)):
        if future_min[i] >= smooth[i] * (1 - tol):
            return int(rows[i]["iteration"])
    return int(rows[-1]["iteration"])
