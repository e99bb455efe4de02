"""Regression tests of the hardening findings (issues 11 and 18) on checkpoints: a checkpoint
that would run code, a broken, compressed or crafted one is refused with one line; saved
checkpoints are plain data; a run stopped by SIGTERM resumes from exactly its state, and a
resumed run that skips or repeats a step is told apart."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from test_hardening import assert_one_line_error, run_cli
from tiny_paper import DEMO_FIT_ARGS, TINY, demo_pair, fit_tiny

from faceret_train.bundle.read import load_bundle
from faceret_train.checkpoint import CHECKPOINT_NAME, plain, save_checkpoint
from faceret_train.cli import build_parser
from faceret_train.core.errors import FaceretError
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import Character
from faceret_train.methods.registry import load_checkpoint

PYTHON = REPO_ROOT / "python"


@pytest.fixture(scope="module")
def pair() -> tuple[Character, Character]:
    return demo_pair()


# --------------------------------------------------------------------------- checkpoints


class _RunsCode:
    """Pickles as a call of os.system: what a crafted checkpoint.pt carries."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return (os.system, (f"touch {self.marker}",))


def _crafted_checkpoint(path: Path, marker: Path) -> None:
    state = {"format": "faceret-checkpoint", "version": 1, "config": _RunsCode(marker)}
    torch.save(state, path)


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path: Path) -> None:
    evil, marker = tmp_path / "checkpoint.pt", tmp_path / "code_ran"
    _crafted_checkpoint(evil, marker)
    with pytest.raises(FaceretError, match=r"refused: .*posix\.system.*could run code"):
        load_checkpoint(evil)
    assert not marker.exists()
    # through the command line: export, and fit --resume on a folder holding it
    code, err = run_cli(["export", str(evil), "--out", str(tmp_path / "bundle")])
    assert_one_line_error(code, err, str(evil), "refused")
    argv = ["fit", "--config", "paper", "--resume", "--iterations", "1", "--quiet"]
    argv += [*DEMO_FIT_ARGS, "--out", str(tmp_path)]
    code, err = run_cli(argv)
    assert_one_line_error(code, err, "refused")
    assert not marker.exists()
    assert not (tmp_path / "bundle").exists()


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda p: torch.save({"x": np.zeros(3)}, p), "refused"),  # numpy: not plain data
        (lambda p: torch.save({"x": eval}, p), "refused"),
        (lambda p: torch.save([1, 2], p), "not a faceret checkpoint"),
        (
            lambda p: torch.save(
                {"format": "faceret-checkpoint", "version": 1},
                p,
                _use_new_zipfile_serialization=False,
            ),
            "not a torch.save zip file",
        ),
        (lambda p: p.write_bytes(b""), "empty"),
        (lambda p: p.write_bytes(b"PK\x03\x04 not really a zip"), "not a torch.save zip file"),
        (lambda p: torch.save({"format": "faceret-checkpoint", "version": 1.0}, p), "version 1.0"),
        (lambda p: torch.save({"format": "faceret-checkpoint", "version": 1}, p), "no 'config'"),
    ],
)
def test_broken_checkpoints_are_one_line_errors(make: Any, words: str, tmp_path: Path) -> None:
    p = tmp_path / "c.pt"
    make(p)
    with pytest.raises(FaceretError, match=words) as e:
        load_checkpoint(p)
    assert str(e.value).startswith(str(p)) and "\n" not in str(e.value)


def test_a_compressed_bomb_is_refused_before_unpacking(tmp_path: Path) -> None:
    p = tmp_path / "bomb.pt"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("archive/data.pkl", b"\0" * (64 << 20))  # 64 MiB in a few KiB
    with pytest.raises(FaceretError, match="unpack to"):
        load_checkpoint(p)


def test_saved_checkpoints_are_plain_data(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    state = {
        "format": "faceret-checkpoint",
        "version": 1,
        "numbers": [np.float64(1.5), np.int64(7), np.bool_(True)],
        "rng": rng.bit_generator.state,  # numpy generator state: plain after `plain`
        "path": Path("a/b"),
        "t": torch.arange(3),
        "pair": (1, "x"),
        "by_index": {0: 1.0},
    }
    p = plain(state)
    assert p["numbers"] == [1.5, 7, True] and type(p["numbers"][0]) is float
    assert p["path"] == "a/b" and p["pair"] == (1, "x")
    buf = io.BytesIO()
    torch.save(p, buf)
    back = torch.load(io.BytesIO(buf.getvalue()), weights_only=True)  # loads: plain data
    assert back["rng"] == rng.bit_generator.state
    with pytest.raises(TypeError, match="ndarray"):
        plain({"x": np.zeros(2)})
    with pytest.raises(TypeError, match="not plain data"):
        save_checkpoint(tmp_path / "x.pt", {"x": object()})


# --------------------------------------------------------------------------- training

_FIT_SCRIPT = r"""
import sys
from dataclasses import replace
from pathlib import Path
from tiny_paper import DEMO_FIT_ARGS, TINY, demo_pair, fit_tiny
# No periodic checkpoint: the only one a stopped run has is the one it saved where it stopped.
config = replace(TINY, checkpoint_every=1000, iterations=int(sys.argv[2]))
def tell(i):
    print(f"iteration {i}", flush=True)
try:
    fit_tiny(demo_pair(), Path(sys.argv[1]), config, callback=tell, resume=sys.argv[3] == "1")
except KeyboardInterrupt:
    sys.exit(130)
"""


def _fit_process(out: Path, iterations: int, resume: bool) -> subprocess.Popen[str]:
    """A training run in its own process, every thread count pinned to one."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(PYTHON), str(Path(__file__).parent)])}
    env.update({k: "1" for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
    cmd = [sys.executable, "-c", _FIT_SCRIPT, str(out), str(iterations)]
    return subprocess.Popen(
        [*cmd, "1" if resume else "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


# float state: the same to rounding (measured 0 between such processes here; a step of
# Adam at lr 1e-3 moves weights by ~1e-4..1e-3, so one step more or less is far outside)
_CLOSE = {"rtol": 1e-4, "atol": 1e-5}


def _same_net(a: dict[str, Any], b: dict[str, Any]) -> None:
    for k, v in a["net"].items():
        if v.is_floating_point():
            torch.testing.assert_close(v, b["net"][k], **_CLOSE, msg=k)
        else:
            assert torch.equal(v, b["net"][k]), k  # batch-norm counters


def _same_training_state(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a["iteration"] == b["iteration"]
    _same_net(a, b)
    for opt in ("opt_g", "opt_d"):
        for p, s in a[opt]["state"].items():
            for k, v in s.items():
                torch.testing.assert_close(v, b[opt]["state"][p][k], **_CLOSE, msg=f"{opt} {k}")
    assert torch.equal(a["samplers"][0], b["samplers"][0])  # the same batches were drawn
    keys = ["iteration", "loss_g", "rec", "cyc", "adv_g", "loss_d", "test_rec_a"]

    def strip(log: list[dict[str, float]]) -> np.ndarray:
        return np.array([[r.get(k, -1.0) for k in keys] for r in log], np.float64)

    assert [r["iteration"] for r in a["log"]] == [r["iteration"] for r in b["log"]]
    np.testing.assert_allclose(strip(a["log"]), strip(b["log"]), rtol=1e-4, atol=1e-6)


def test_sigterm_mid_run_then_resume_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    """The signal lands inside an iteration (after its batch was drawn): the run finishes that
    iteration, saves and exits; resuming continues from exactly that state and ends where the
    uninterrupted run ends. All three runs are processes with the same pinned thread settings
    (like with like: numpy's and torch's thread counts change the float rounding of the data
    preparation and the training steps, measured up to 6e-3 on a weight after 16 iterations);
    the discrete state is compared exactly, the floats to a tolerance far below one Adam step."""
    total = 16
    # The uninterrupted run goes on beside the other two (one thread each: 2 cores suffice).
    whole = _fit_process(tmp_path / "whole", total, resume=False)
    cut = tmp_path / "cut"
    proc = _fit_process(cut, total, resume=False)
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.strip() == "iteration 5":
            time.sleep(0.02)  # into iteration 6, past its batch draw (where it used to break)
            proc.send_signal(signal.SIGTERM)
            break
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "SIGTERM: stopping after this iteration" in err
    stopped = load_checkpoint(cut / CHECKPOINT_NAME)["iteration"]
    assert 5 <= stopped < total, stopped  # saved where it stopped, not at a checkpoint step
    proc = _fit_process(cut, total, resume=True)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    _, err = whole.communicate(timeout=300)
    assert whole.returncode == 0, err
    a = load_checkpoint(tmp_path / "whole" / CHECKPOINT_NAME)
    b = load_checkpoint(cut / CHECKPOINT_NAME)
    _same_training_state(a, b)


def test_a_resumed_run_that_skips_or_repeats_a_step_is_told_apart(tmp_path: Path) -> None:
    """The tolerance of `_same_training_state` is no blind spot: one generator step more
    (what a resume repeating its interrupted iteration would do) is far outside it."""
    runs = {}
    procs = {n: _fit_process(tmp_path / str(n), n, resume=False) for n in (8, 9)}  # side by side
    for n, proc in procs.items():
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        runs[n] = load_checkpoint(tmp_path / str(n) / CHECKPOINT_NAME)
    runs[9]["iteration"] = 8  # only the arithmetic differs
    with pytest.raises(AssertionError):
        _same_net(runs[8], runs[9])


def test_checkpoint_every_sets_the_interval(
    pair: tuple[Character, Character], tmp_path: Path
) -> None:
    seen: dict[int, int] = {}
    out = tmp_path / "run"

    def look(i: int) -> None:
        if (out / CHECKPOINT_NAME).exists():
            seen[i] = load_checkpoint(out / CHECKPOINT_NAME)["iteration"]

    fit_tiny(pair, out, replace(TINY, iterations=7), checkpoint_every=3, callback=look)
    assert seen == {3: 3, 4: 3, 5: 3, 6: 6, 7: 7}
    # a checkpoint as the code before checkpoint.py wrote it (a bare torch.save) still loads
    state = load_checkpoint(out / CHECKPOINT_NAME)
    torch.save(state, tmp_path / "before.pt")
    assert load_checkpoint(tmp_path / "before.pt")["iteration"] == 7
    args = build_parser().parse_args(
        ["fit", "--source", "a", "--source-landmarks", "b", "--source-anim", "c"]
        + ["--target", "d", "--target-landmarks", "e", "--target-anim", "f", "--out", "g"]
        + ["--config", "paper", "--checkpoint-every", "25"]
    )
    assert args.checkpoint_every == 25
    with pytest.raises(FaceretError, match="--checkpoint-every must be ≥ 1"):
        fit_tiny(pair, tmp_path / "zero", replace(TINY, iterations=1), checkpoint_every=0)


# --------------------------------------------------------------------------- crafted (issue 18)


@pytest.fixture(scope="module")
def anchored_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("anchored")
    argv = ["fit", *DEMO_FIT_ARGS, "--out", str(out), "--quiet"]
    argv += ["--threads", "1"]
    code, err = run_cli(argv)
    assert code == 0, err
    return out / CHECKPOINT_NAME


def _shared_list() -> list[Any]:
    """20 lists of 20, eight deep, all one object: small as a pickle, 20⁸ leaves as JSON."""
    leaf: list[Any] = ["x"] * 20
    for _ in range(7):
        leaf = [leaf] * 20
    return leaf


def test_crafted_checkpoints_are_one_line_errors(anchored_checkpoint: Path, tmp_path: Path) -> None:
    """Issue 18: a plain-data checkpoint with one mis-shaped tensor printed a 52-line torch
    traceback from `export`; others ended in `unexpected KeyError: 'name'`; one whose `summary`
    is a shared-reference list hung and left a bundle without faceret.json."""
    from faceret_train.checkpoint import read_checkpoint

    state = read_checkpoint(anchored_checkpoint)
    config_without_name = {k: v for k, v in state["config"].items() if k != "name"}
    crafted = {
        "a_basis (2, 2)": ({**state, "a_basis": torch.zeros(2, 2)}, "'a_basis' has shape (2, 2)"),
        "a_to_b (3, 3)": ({**state, "a_to_b": torch.zeros(3, 3)}, "'a_to_b' has shape (3, 3)"),
        "no config name": ({**state, "config": config_without_name}, "no 'config.name'"),
        "iteration 10**30": ({**state, "iteration": 10**30}, "'iteration' is 1000"),
        "shared summary": ({**state, "summary": {"deep": _shared_list()}}, "'summary' holds more"),
        "bound inf": ({**state, "a_bound": float("inf")}, "'a_bound' is inf"),
    }
    for case, (bad, words) in crafted.items():
        p = tmp_path / f"{len(words)}.pt"
        torch.save(bad, p)
        out = tmp_path / f"out_{len(words)}"
        code, err = run_cli(["export", str(p), "--out", str(out)])
        assert_one_line_error(code, err, str(p), words)
        assert not out.exists(), case  # refused before any file is written
    # the export of the real one writes checksums both readers check
    out = tmp_path / "good"
    code, err = run_cli(["export", str(anchored_checkpoint), "--out", str(out)])
    assert code == 0, err
    sums = json.loads((out / "faceret.json").read_text())["checksums"]
    assert sorted(sums) == sorted(["model.onnx", "a_rest.glb", "b_rest.glb", "a_landmarks.json",
                                   "b_landmarks.json"])  # fmt: skip
    load_bundle(out)
