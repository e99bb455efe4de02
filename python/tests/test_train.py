"""Training on the demo pair: the losses fall, a resumed run equals an uninterrupted one, a
fixed seed repeats, torchrun with two CPU processes works."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_paper import DEMO_FIT_ARGS, TINY, demo_pair, fit_tiny

from faceret_train.checkpoint import CHECKPOINT_NAME
from faceret_train.core.errors import FaceretError
from faceret_train.data import Character
from faceret_train.methods.base import LOG_NAME, plateau_iteration
from faceret_train.methods.registry import load_checkpoint


@pytest.fixture(scope="module")
def pair() -> tuple[Character, Character]:
    return demo_pair()


def test_losses_fall(pair: tuple[Character, Character], tmp_path: Path) -> None:
    r = fit_tiny(
        pair, tmp_path / "run", replace(TINY, iterations=40, test_every=40, checkpoint_every=40)
    )
    first, last = r.log[0], r.log[-1]
    assert last["rec"] < 0.7 * first["rec"], (first, last)
    assert last["loss_g"] < 0.8 * first["loss_g"], (first, last)
    assert np.isfinite(last["loss_d"])
    assert last["test_rec_a"] < 1.0 and last["test_rec_b"] < 1.0  # better than the mean
    # the CSV log, loss curve and checkpoint are there
    assert (tmp_path / "run" / LOG_NAME).read_text().count("\n") == len(r.log) + 1
    assert (tmp_path / "run" / "loss_curve.png").stat().st_size > 1000
    state = load_checkpoint(tmp_path / "run" / CHECKPOINT_NAME)
    assert state["iteration"] == 40
    assert state["config"]["lr_generator"] == 1e-3 and state["config"]["w_adv"] == 0.25


class _KilledError(Exception):
    pass


def test_resume_after_a_kill_equals_an_uninterrupted_run(
    pair: tuple[Character, Character], tmp_path: Path
) -> None:
    cfg = replace(TINY, iterations=10)
    whole = fit_tiny(pair, tmp_path / "whole", cfg)

    def kill_at_7(i: int) -> None:  # the last checkpoint was at 4; 5..7 are lost
        if i == 7:
            raise _KilledError

    with pytest.raises(_KilledError):
        fit_tiny(pair, tmp_path / "cut", cfg, callback=kill_at_7)
    assert load_checkpoint(tmp_path / "cut" / CHECKPOINT_NAME)["iteration"] == 4
    with pytest.raises(FaceretError, match="--resume"):
        fit_tiny(pair, tmp_path / "cut", cfg)
    resumed = fit_tiny(pair, tmp_path / "cut", cfg, resume=True)
    assert resumed.iterations == 10
    a = load_checkpoint(tmp_path / "whole" / CHECKPOINT_NAME)
    b = load_checkpoint(tmp_path / "cut" / CHECKPOINT_NAME)
    for k, v in a["net"].items():
        assert torch.equal(v, b["net"][k]), k
    assert torch.equal(a["samplers"][0], b["samplers"][0])
    keys = ["iteration", "loss_g", "rec", "cyc", "adv_g", "loss_d", "test_rec_a"]

    def strip(log: list[dict[str, float]]) -> np.ndarray:
        return np.array([[r.get(k, -1.0) for k in keys] for r in log], np.float64)

    np.testing.assert_array_equal(strip(whole.log), strip(resumed.log))  # NaN == NaN here
    # another seed gives another run
    other = fit_tiny(pair, tmp_path / "seed1", replace(cfg, seed=1, iterations=4))
    assert other.log[0]["loss_g"] != whole.log[0]["loss_g"]


def test_plateau_detection() -> None:
    rows = [{"iteration": float(i), "loss_g": 1.0 / (1 + i) + 0.1} for i in range(0, 1000, 10)]
    p = plateau_iteration(rows)
    assert 100 < p < 900


def test_torchrun_two_cpu_processes(tmp_path: Path) -> None:
    """DDP with gloo: two processes split the batch, end in sync, write one checkpoint."""
    torchrun = Path(sys.executable).with_name("torchrun")
    if not torchrun.exists():
        pytest.skip("torchrun is not installed beside this python")
    out = tmp_path / "ddp"
    cmd = [
        str(torchrun),
        "--standalone",
        "--nproc_per_node",
        "2",
        "-m",
        "faceret_train",
        "fit",
        "--config",
        "paper",
        *DEMO_FIT_ARGS,
        "--out",
        str(out),
        "--iterations",
        "4",
        "--frames",
        "24",
        "--device",
        "cpu",
        "--threads",
        "1",
        "--quiet",
        "--no-export",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "cpu ×2" in r.stdout
    state = load_checkpoint(out / CHECKPOINT_NAME)
    assert state["iteration"] == 4 and state["world_size"] == 2
    assert len(state["samplers"]) == 2
    assert not torch.equal(state["samplers"][0], state["samplers"][1])
    assert np.isfinite(state["log"][-1]["loss_g"])
    shutil.rmtree(out)
