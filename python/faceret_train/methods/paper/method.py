"""`--config paper` behind the method interface (methods/base.py): its configuration from the
user's options, its fit (trainer.py), its exported graph and checkpoint check (state.py)."""

from __future__ import annotations

import os
from dataclasses import replace

import torch.distributed as dist

from ...core.errors import FaceretError
from ..base import FitJob, FitOptions, FitResult, Method, data_overrides
from .config import TrainConfig, get_config
from .state import NAME, NORMALISATION, check_state, graph
from .trainer import fit


def configure(options: FitOptions) -> TrainConfig:
    config = get_config(NAME)
    overrides: dict[str, object] = {}
    if options.iterations is not None:
        if options.iterations < 0:
            raise FaceretError("--iterations must be ≥ 0")
        overrides["iterations"] = options.iterations
    return replace(config, **overrides, **data_overrides(options))


def fit_job(job: FitJob, config: TrainConfig) -> FitResult:
    """Train (one process of a torchrun group, or the only one); the checkpoint and the
    summary from rank 0 (the manifest's `training` takes the summary: the checkpoint holds
    none)."""
    o = job.options
    result = fit(
        **job.inputs(),
        config=config,
        device=o.device,
        threads=o.threads,
        resume=o.resume,
        checkpoint_every=o.checkpoint_every,
    )
    lines = []
    if int(os.environ.get("RANK", "0")) == 0:
        s = result.summary
        lines.append(
            f"{result.out_dir}: {result.iterations} iterations, {s['ms_per_iteration']:.1f} ms "
            f"per iteration, plateau near iteration {s['plateau_iteration']}"
        )
    if dist.is_initialized():
        dist.destroy_process_group()
    return FitResult(result.state, lines, result.summary)


METHOD = Method(
    name=NAME,
    configure=configure,
    fit=fit_job,
    graph=graph,
    normalisation=NORMALISATION,
    check_state=check_state,
    resumable=True,
)
