"""Regression tests of the hardening findings (issue 11) on the Python side: checkpoints that
would run code are refused, a run stopped by SIGTERM resumes from exactly its state, the OBJ
reader's fast paths read exactly what its exact path (and the Rust reader) reads, the
neighbour-count limit, bundle manifests and landmark files as strict as Rust's (the cases in
tests/fixtures/strict/), and every `faceret-train` subcommand failing on bad input with one
line, never a traceback."""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import shutil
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

from faceret_train.bundle.read import check_manifest, load_bundle
from faceret_train.checkpoint import CHECKPOINT_NAME, plain, save_checkpoint
from faceret_train.cli import build_parser, main
from faceret_train.core import obj as io_obj
from faceret_train.core.errors import FaceretError
from faceret_train.core.jsonfile import MAX_DEPTH, parse_json
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.obj import parse_obj, parse_obj_polygons
from faceret_train.core.paths import REPO_ROOT
from faceret_train.core.tables import MAX_NEIGHBOURS, NeighborTable, PoolingTables
from faceret_train.data import Character, load_character
from faceret_train.methods.paper.config import CONFIGS, TrainConfig
from faceret_train.methods.paper.trainer import fit
from faceret_train.methods.registry import load_checkpoint

DEMO = REPO_ROOT / "models" / "demo"
STRICT = REPO_ROOT / "tests" / "fixtures" / "strict"
PYTHON = REPO_ROOT / "python"

TINY = replace(
    CONFIGS["paper"],
    batch_size=6,
    frames=48,
    log_every=4,
    test_every=8,
    checkpoint_every=1000,
    test_frames_max=16,
)


@pytest.fixture(scope="module")
def pair() -> tuple[Character, Character]:
    a = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    b = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    return a, b


def _fit(pair: tuple[Character, Character], out: Path, config: TrainConfig, **kw: Any):  # noqa: ANN202
    a, b = pair
    return fit(
        source=a,
        source_anims=[DEMO / "source_anim.glb"],
        target=b,
        target_anims=[DEMO / "target_anim.glb"],
        out_dir=out,
        config=config,
        device="cpu",
        threads=1,
        progress=False,
        **kw,
    )


def run_cli(argv: list[str]) -> tuple[int, str]:
    """`faceret-train ARGV` in this process: (exit status, stderr). An exception escaping
    `main` fails the test (that would be a traceback for a user)."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            main(argv)
            code = 0
        except SystemExit as e:
            code = int(e.code or 0)
    return code, err.getvalue()


def assert_one_line_error(code: int, stderr: str, *words: str) -> None:
    lines = [x for x in stderr.strip().splitlines() if x]
    assert code in (1, 2), (code, stderr)
    assert lines and lines[-1].startswith("error: "), stderr
    assert "Traceback" not in stderr and "unexpected" not in stderr, stderr
    for w in words:
        assert w in lines[-1], (w, stderr)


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
    argv += ["--source", str(DEMO / "source_rig.glb")]
    argv += ["--source-landmarks", str(DEMO / "source_landmarks.json")]
    argv += ["--source-anim", str(DEMO / "source_anim.glb")]
    argv += ["--target", str(DEMO / "target_rig.glb")]
    argv += ["--target-landmarks", str(DEMO / "target_landmarks.json")]
    argv += ["--target-anim", str(DEMO / "target_anim.glb"), "--out", str(tmp_path)]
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
from faceret_train.data import load_character
from faceret_train.methods.paper.config import CONFIGS
from faceret_train.methods.paper.trainer import fit
demo, out = Path(sys.argv[1]), Path(sys.argv[2])
config = replace(CONFIGS["paper"], batch_size=6, frames=48, log_every=4, test_every=8,
                 checkpoint_every=1000, test_frames_max=16, iterations=int(sys.argv[3]))
a = load_character("source", demo / "source_rig.glb", demo / "source_landmarks.json")
b = load_character("target", demo / "target_rig.glb", demo / "target_landmarks.json")
def tell(i):
    print(f"iteration {i}", flush=True)
try:
    fit(source=a, source_anims=[demo / "source_anim.glb"], target=b,
        target_anims=[demo / "target_anim.glb"], out_dir=out, config=config, device="cpu",
        threads=1, progress=False, callback=tell, resume=sys.argv[4] == "1")
except KeyboardInterrupt:
    sys.exit(130)
"""


def _fit_process(out: Path, iterations: int, resume: bool) -> subprocess.Popen[str]:
    """A training run in its own process, every thread count pinned to one."""
    env = {**os.environ, "PYTHONPATH": str(PYTHON)}
    env.update({k: "1" for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
    cmd = [sys.executable, "-c", _FIT_SCRIPT, str(DEMO), str(out), str(iterations)]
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
    proc = _fit_process(tmp_path / "whole", total, resume=False)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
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
    a = load_checkpoint(tmp_path / "whole" / CHECKPOINT_NAME)
    b = load_checkpoint(cut / CHECKPOINT_NAME)
    _same_training_state(a, b)


def test_a_resumed_run_that_skips_or_repeats_a_step_is_told_apart(tmp_path: Path) -> None:
    """The tolerance of `_same_training_state` is no blind spot: one generator step more
    (what a resume repeating its interrupted iteration would do) is far outside it."""
    runs = {}
    for n in (8, 9):
        proc = _fit_process(tmp_path / str(n), n, resume=False)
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

    _fit(pair, out, replace(TINY, iterations=7), checkpoint_every=3, callback=look)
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
        _fit(pair, tmp_path / "zero", replace(TINY, iterations=1), checkpoint_every=0)


# --------------------------------------------------------------------------- OBJ reader


def _exact_only(monkeypatch: pytest.MonkeyPatch) -> None:
    """Turn the numpy fast paths off: every line takes the exact path."""
    monkeypatch.setattr(io_obj, "_vertex_chunk", lambda lines: None)
    monkeypatch.setattr(io_obj, "_face_chunk", lambda lines: None)
    monkeypatch.setattr(io_obj, "_long_face", lambda raw: None)


def _outcome(text: bytes) -> tuple[Any, ...]:
    try:
        p = parse_obj_polygons(text, "r.obj")
    except FaceretError as e:
        return ("error", str(e))
    return (
        p.positions.tobytes(),
        p.sizes.tolist(),
        p.indices.tolist(),
        p.lines.tolist(),
        p.part_names,
        p.part_materials,
        p.part_starts,
    )


_TOKENS = [
    "0", "1", "-1", "2", "3", "7", "12", "1.5", "-0.25", ".5", "5.", "1e3", "1E-2", "+4", "nan",
    "inf", "1_0", "x", "0x10", "1e", "--1", "", "1/1", "2//3", "3/4/5", "/2", "-2/1", "0",
    "99999999999", "4294967297", "99999999999999999999999", "#", "# c", "\x0b", "\x0c", "\xa0",
]  # fmt: skip
_KEYWORDS = ["v", "f", "fo", "vt", "vn", "o", "g", "usemtl", "s", "#", "", " v", "\tf", "v\x0b"]


def _random_obj(rng: random.Random) -> bytes:
    """OBJ-like text: mostly lines the fast paths take, some of every other kind (parts,
    comments, odd whitespace, bad numbers), so both paths meet valid and broken files."""
    lines = [f"v {rng.random():.4f} {rng.random():.4f} {rng.random():.4f}" for _ in range(4)]
    vertices, garbage = 4, rng.choice([0.0, 0.05, 0.3])
    for _ in range(rng.randrange(1, 40)):
        r = rng.random()
        if r < garbage:
            kw = rng.choice(_KEYWORDS)
            toks = [rng.choice(_TOKENS) for _ in range(rng.randrange(0, 6))]
            lines.append(kw + " " + " ".join(toks))
        elif r < 0.5:
            lines.append("v " + " ".join(f"{rng.uniform(-2, 2):.3g}" for _ in range(3)))
            vertices += 1
        elif r < 0.6:
            lines.append(rng.choice(["o head", "g a b", "usemtl skin", "usemtl", "s 1", "vt 0 0"]))
        else:
            corners = [str(rng.randrange(1, vertices + 2)) for _ in range(rng.randrange(3, 7))]
            if rng.random() < 0.3:
                corners = [c + "/1/1" for c in corners]
            lines.append("f " + " ".join(corners))
    ending = rng.choice(["\n", "\r\n"])
    return ending.join(lines).encode("utf-8") + ending.encode()


def test_fast_paths_read_exactly_what_the_exact_path_reads(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = random.Random(11)
    texts = [_random_obj(rng) for _ in range(400)]
    big = b"".join(f"v {i} {i % 7} 0.5\n".encode() for i in range(3000))
    big += b"".join(f"f {i + 1} {i + 2} {i + 3} {i + 4}\n".encode() for i in range(2000))
    texts.append(big)
    texts.append(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf" + b" 1 2 3" * 20000 + b"\n")  # a huge face
    fast = [_outcome(t) for t in texts]
    monkeypatch.setattr(io_obj, "_CHUNK_BYTES", 300)  # many chunk ends, huge-face windows
    small_chunks = [_outcome(t) for t in texts]
    _exact_only(monkeypatch)
    exact = [_outcome(t) for t in texts]
    for t, f, c, e in zip(texts, fast, small_chunks, exact, strict=True):
        assert f == e == c, t[:300]
    read = sum(1 for f in fast if f[0] != "error")
    assert 100 < read < len(texts) - 50, read  # both files read and files refused


def test_lines_end_at_newlines_only_as_in_rust() -> None:
    # Python's splitlines() would cut at \x0c, \x1c, \x85, \u2028...: Rust's lines() does not
    text = "v 0 0 0\nv 1 0 0\x0cv 5 5 5\nv 0 1 0\x85\no a\u2028b\nf 1 2 3\n"
    mesh = parse_obj(text, "ff.obj")
    assert mesh.vertex_count == 3 and mesh.triangle_count == 1
    assert [p.name for p in mesh.parts] == ["a\u2028b/"]
    # a vertical tab is no separator for Rust's split_ascii_whitespace
    with pytest.raises(FaceretError, match=r"vt\.obj:2: bad vertex coordinate"):
        parse_obj("v 0 0 0\nv 1\x0b2 0 0\nv 0 1 0\nf 1 2 3\n", "vt.obj")


@pytest.mark.parametrize(
    "index", ["99999999999999999999999", "9223372036854775808", "4294967297", "-99999999999"]
)
def test_huge_obj_indices_are_line_errors(index: str) -> None:
    with pytest.raises(FaceretError, match=r"^big\.obj:4: "):
        parse_obj(f"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 {index}\n", "big.obj")


def test_obj_files_that_are_not_files(tmp_path: Path) -> None:
    with pytest.raises(FaceretError, match="is a folder"):
        io_obj.load_obj(tmp_path)
    p = tmp_path / "bin.obj"
    p.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(FaceretError, match="bin.obj"):
        io_obj.load_obj(p)


def test_obj_reader_agrees_with_rust_on_tricky_files(tmp_path: Path) -> None:
    from test_cross_rust import faceret_bin

    exe = faceret_bin()
    rng = random.Random(5)
    texts = [_random_obj(rng) for _ in range(60)] + [
        b"v 0 0 0\nv 1 0 0\x0cv 5 5 5\nv 0 1 0\x85\nf 1 2 3\n",
        b"\xa0v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3 # c\nf -1 -2 -3\nfo 1 2 3\n",
        b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n",
        b"v 0 0 0\nv 1 0 3.40282356e38\nv 0 1 0\nf 1 2 3\n",
    ]
    for k, text in enumerate(texts):
        path = tmp_path / f"t{k}.obj"
        path.write_bytes(text)
        r = subprocess.run(
            [str(exe), "inspect", str(path), "--json"], capture_output=True, text=True, check=False
        )
        try:
            mesh = io_obj.load_obj(path)
        except FaceretError as e:
            where = str(e).split(": ", 1)[0]
            assert r.returncode != 0, (text, str(e), r.stdout)
            assert where in r.stderr, (text, str(e), r.stderr)
            continue
        assert r.returncode == 0, (text, r.stderr)
        info = json.loads(r.stdout)
        assert (info["vertices"], info["triangles"]) == (mesh.vertex_count, mesh.triangle_count)


# --------------------------------------------------------------------------- tables


def _fan(corners: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(1, corners) / corners * 2 * np.pi
    pos = np.concatenate([[[0, 0, 0]], np.stack([np.cos(t), np.sin(t), 0 * t], 1)])
    tris = np.array([[0, i, i + 1] for i in range(1, corners - 1)], np.int64)
    from faceret_train.core.mesh import Mesh

    return pos.astype(np.float32), Mesh(positions=pos.astype(np.float32), triangles=tris).edges()


def test_a_vertex_with_too_many_neighbours_is_refused() -> None:
    _, edges = _fan(MAX_NEIGHBOURS + 1)
    assert NeighborTable.from_edges(MAX_NEIGHBOURS + 1, edges).width == MAX_NEIGHBOURS + 1
    _, edges = _fan(MAX_NEIGHBOURS + 2)
    with pytest.raises(FaceretError, match="vertex 0 has 257 neighbours"):
        NeighborTable.from_edges(MAX_NEIGHBOURS + 2, edges)
    pos, edges = _fan(26719)  # the issue's polygon: padded tables of over 4 GB
    with pytest.raises(FaceretError, match="26718 neighbours.*split the huge polygon"):
        PoolingTables.compute(pos, edges, np.arange(0, 88 * 300, 300))


def test_rust_refuses_the_same_polygon(tmp_path: Path) -> None:
    from test_cross_rust import faceret_bin

    exe = faceret_bin()
    lm = tmp_path / "lm.json"
    LandmarkFile(indices=list(range(0, 204, 3))).save(lm)
    for corners, refused in ((MAX_NEIGHBOURS + 1, False), (MAX_NEIGHBOURS + 2, True)):
        obj = tmp_path / f"fan{corners}.obj"
        pos, _ = _fan(corners)
        lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in pos.tolist()]
        lines.append("f " + " ".join(str(i + 1) for i in range(corners)))
        obj.write_text("\n".join(lines) + "\n")
        r = subprocess.run([str(exe), "tables", str(obj), "--landmarks", str(lm)], text=True,
                           capture_output=True, check=False)  # fmt: skip
        code, err = run_cli(["tables", str(obj), "--landmarks", str(lm)])
        assert (r.returncode != 0) == refused == (code != 0), (r.stderr, err)
        if refused:
            assert "257 neighbours" in r.stderr and "257 neighbours" in err


# --------------------------------------------------------------------------- strict files


def _strict(name: str, kind: str) -> list[tuple[str, str]]:
    doc = json.loads((STRICT / name).read_text())
    return [(c["case"], c["text"]) for c in doc[kind]]


@pytest.mark.parametrize(("case", "text"), _strict("manifests.json", "refused"))
def test_manifests_rust_refuses_are_refused(case: str, text: str) -> None:
    p = Path("faceret.json")
    with pytest.raises(FaceretError, match=r"^faceret\.json: "):
        check_manifest(parse_json(text.encode(), p, "a faceret bundle manifest"), p)


@pytest.mark.parametrize(("case", "text"), _strict("manifests.json", "accepted"))
def test_manifests_rust_takes_are_taken(case: str, text: str) -> None:
    p = Path("faceret.json")
    entries = check_manifest(parse_json(text.encode(), p, "a faceret bundle manifest"), p)
    assert entries["a"].vertices > 0


@pytest.mark.parametrize(("case", "text"), _strict("landmark_files.json", "refused"))
def test_landmark_files_rust_refuses_are_refused(case: str, text: str, tmp_path: Path) -> None:
    p = tmp_path / "lm.json"
    p.write_text(text)
    with pytest.raises(FaceretError, match=str(p)):
        LandmarkFile.load(p)


@pytest.mark.parametrize(("case", "text"), _strict("landmark_files.json", "accepted"))
def test_landmark_files_rust_takes_are_taken(case: str, text: str, tmp_path: Path) -> None:
    p = tmp_path / "lm.json"
    p.write_text(text)
    assert len(LandmarkFile.load(p).indices) == 68


def test_json_nesting_limit_is_serde_jsons() -> None:
    ok = b"[" * MAX_DEPTH + b"]" * MAX_DEPTH
    assert parse_json(ok, "x.json", "JSON") is not None
    with pytest.raises(FaceretError, match="nested 128 levels"):
        parse_json(b"[" + ok + b"]", "x.json", "JSON")
    assert parse_json(b'{"a": "[[[[[[" }', "x.json", "JSON") == {"a": "[[[[[["}  # in a string


def _bundle_copy(tmp_path: Path, **manifest: Any) -> Path:
    d = tmp_path / "bundle"
    shutil.copytree(DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*"))
    m = json.loads((d / "faceret.json").read_text())
    m.update(manifest)
    (d / "faceret.json").write_text(json.dumps(m))
    return d


def test_bundle_model_outside_the_folder_is_refused(tmp_path: Path) -> None:
    for name in ("/etc/passwd", "../x"):
        d = _bundle_copy(tmp_path, model=name)
        with pytest.raises(FaceretError, match="must be a file name inside the bundle folder"):
            load_bundle(d)
        shutil.rmtree(d)


def test_bundle_reader_agrees_with_rust(tmp_path: Path) -> None:
    from test_cross_rust import faceret_bin

    exe = faceret_bin()
    for case, text in _strict("manifests.json", "refused")[:12]:
        d = _bundle_copy(tmp_path)
        (d / "faceret.json").write_text(text)
        r = subprocess.run(
            [str(exe), "run", str(DEMO / "source_test_anim.glb"), "--model", str(d)]
            + ["-o", str(tmp_path / "out.glb")],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode != 0 and "faceret.json" in r.stderr, (case, r.stderr)
        with pytest.raises(FaceretError, match="faceret.json"):
            load_bundle(d)
        shutil.rmtree(d)


# --------------------------------------------------------------------------- the CLI


def _read_only(path: Path) -> contextlib.AbstractContextManager[None]:
    """A folder nobody may write in, root included (chattr +i), else skip."""

    @contextlib.contextmanager
    def guard() -> Any:
        if os.geteuid() == 0:
            if subprocess.run(["chattr", "+i", str(path)], check=False).returncode != 0:
                pytest.skip("root, and chattr +i does not work here")
            try:
                yield
            finally:
                subprocess.run(["chattr", "-i", str(path)], check=False)
        else:
            path.chmod(0o555)
            try:
                yield
            finally:
                path.chmod(0o755)

    return guard()


def _bad_files(tmp: Path) -> dict[str, Path]:
    def w(name: str, data: bytes) -> Path:
        p = tmp / name
        p.write_bytes(data)
        return p

    (tmp / "folder.json").mkdir()
    return {
        "missing": tmp / "missing.json",
        "folder": tmp / "folder.json",
        "empty": w("empty.json", b""),
        "garbage": w("garbage.json", bytes(range(256)) * 4),
        "latin-1": w("latin.json", '{"scheme": "ibug68", "n": "\xe9"}'.encode("latin-1")),
        "deep": w("deep.json", b"[" * 100000 + b"]" * 100000),
        "a list": w("list.json", b"[1, 2]"),
        "huge numbers": w(
            "huge.json", json.dumps({"scheme": "ibug68", "indices": [10**30]}).encode()
        ),
    }


def test_the_cli_answers_bad_inputs_with_one_line(tmp_path: Path) -> None:
    bad = _bad_files(tmp_path)
    rig, anim = str(DEMO / "source_rig.glb"), str(DEMO / "source_test_anim.glb")
    gt = str(DEMO / "target_test_gt.glb")
    cases: list[list[str]] = []
    for p in bad.values():
        cases.append(["tables", rig, "--landmarks", str(p)])
        obj = p.with_suffix(".obj")  # the same content as a mesh
        if p.is_dir():
            obj.mkdir()
        elif p.exists():
            shutil.copy(p, obj)
        cases.append(["tables", str(obj), "--landmarks", str(DEMO / "source_landmarks.json")])
        cases.append(["export", str(p), "--out", str(tmp_path / "x")])
        cases.append(
            [
                "eval",
                str(DEMO),
                "--source-anim",
                str(p),
                "--no-manifest",
                "--json",
                str(tmp_path / "e.json"),
                "--figure",
                str(tmp_path / "e.png"),
            ]
        )
    big = tmp_path / "bigindex.obj"
    big.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n")
    cases.append(["tables", str(big), "--landmarks", str(DEMO / "source_landmarks.json")])
    for name, value in [("model", "/etc/passwd"), ("version", 1.0), ("landmark_count", 68)]:
        d = tmp_path / f"b_{name}"
        shutil.copytree(
            DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*", "target_*")
        )
        m = json.loads((d / "faceret.json").read_text())
        m[name] = value
        (d / "faceret.json").write_text(json.dumps(m))
        cases.append(["eval", str(d), "--source-anim", anim, "--target-gt", gt, "--no-manifest"])
    d = tmp_path / "b_list"
    shutil.copytree(
        DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*", "target_*")
    )
    (d / "faceret.json").write_text("[1, 2]")
    cases.append(["eval", str(d), "--source-anim", anim, "--target-gt", gt, "--no-manifest"])
    d = tmp_path / "b_onnx"
    shutil.copytree(
        DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*", "target_*")
    )
    (d / "model.onnx").write_bytes(b"not a model" * 100)
    cases.append(
        [
            "eval",
            str(d),
            "--source-anim",
            anim,
            "--target-gt",
            gt,
            "--no-manifest",
            "--json",
            str(tmp_path / "o.json"),
            "--figure",
            str(tmp_path / "o.png"),
        ]
    )
    for argv in cases:
        code, err = run_cli(argv)
        assert_one_line_error(code, err)
    # outputs that cannot be written
    ro = tmp_path / "readonly"
    d = tmp_path / "b_ro"
    shutil.copytree(
        DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*", "target_*")
    )
    ro.mkdir()
    fit = ["fit", "--source", rig, "--source-landmarks", str(DEMO / "source_landmarks.json")]
    fit += [
        "--source-anim",
        str(DEMO / "source_anim.glb"),
        "--target",
        str(DEMO / "target_rig.glb"),
    ]
    fit += ["--target-landmarks", str(DEMO / "target_landmarks.json")]
    fit += ["--target-anim", str(DEMO / "target_anim.glb"), "--quiet"]
    with _read_only(ro), _read_only(d):
        code, err = run_cli(["eval", str(d), "--source-anim", anim, "--target-gt", gt])
        assert_one_line_error(code, err, "cannot write the file")
        assert ".tmp" not in err  # the file it wanted, not the temporary one
        code, err = run_cli([*fit, "--out", str(ro / "model")])
        assert_one_line_error(code, err, "cannot write there")
        code, err = run_cli(["demo", "--out", str(ro / "demo")])
        assert_one_line_error(code, err, "cannot write the file")
    code, err = run_cli([*fit, "--out", str(bad["empty"])])
    assert_one_line_error(code, err, "not a folder")


def test_the_installed_entry_point_prints_no_traceback(tmp_path: Path) -> None:
    """The real process: `python -m faceret_train` on two bad inputs."""
    env = {**os.environ, "PYTHONPATH": str(PYTHON)}
    bad = tmp_path / "lm.json"
    bad.write_bytes(b"[" * 50000)
    for argv in (
        ["tables", str(DEMO / "source_rig.glb"), "--landmarks", str(bad)],
        ["export", str(bad), "--out", str(tmp_path / "x")],
    ):
        r = subprocess.run(
            [sys.executable, "-m", "faceret_train", *argv],
            capture_output=True,
            text=True,
            env=env,
            check=False,
        )
        assert r.returncode == 1, r.stderr
        assert "Traceback" not in r.stderr and r.stderr.startswith(f"error: {bad}"), r.stderr


# --------------------------------------------------------------------------- issue 18
# Hardening, second round: special files and unbounded reads in every reader, outputs over
# inputs in every writing command, crafted checkpoints and templates as one-line errors,
# memory on ordinary files, errors that name their files, the bundle's checksums.


def _finishes(what: str, f: Any) -> BaseException | None:
    """Runs `f()` on a daemon thread that must end within a minute (a reader blocked on a
    FIFO fails the test instead of hanging the suite; not a timing assertion); returns the
    exception it raised, or None."""
    import threading

    raised: list[BaseException | None] = [None]

    def run() -> None:
        try:
            f()
        except BaseException as e:  # noqa: BLE001 - handed to the test
            raised[0] = e

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(60)
    assert not t.is_alive(), f"{what}: still reading after a minute (blocked on a FIFO?)"
    return raised[0]


def _readers() -> dict[str, Any]:
    from faceret_train.characters.landmarks_auto.template import Template
    from faceret_train.checkpoint import read_checkpoint
    from faceret_train.core.gltf import load_gltf
    from faceret_train.core.jsonfile import read_json
    from faceret_train.core.livelink import load_livelink_csv

    return {
        "face.obj": io_obj.load_obj,
        "take.csv": load_livelink_csv,
        "landmarks.json": LandmarkFile.load,
        "rig.glb": load_gltf,
        "checkpoint.pt": read_checkpoint,
        "template.npz": Template.load,
        "faceret.json": lambda p: read_json(p, "a faceret bundle manifest"),
    }


@pytest.mark.parametrize("special", ["zero", "fifo"])
def test_every_reader_refuses_special_files_without_blocking(special: str, tmp_path: Path) -> None:
    """Issue 18: a symlink to /dev/zero as an OBJ, CSV, landmark file, checkpoint filled
    memory (8 GB for `landmarks zero.obj`, 5.2 GB for `export zero.pt`); a FIFO hung
    `landmarks`, `fit --source-anim`, `export`, `eval`."""
    for name, read in _readers().items():
        path = tmp_path / f"{special}_{name}"
        if special == "zero":
            path.symlink_to("/dev/zero")
        else:
            os.mkfifo(path)
        e = _finishes(name, lambda read=read, path=path: read(path))
        assert isinstance(e, FaceretError), (name, e)
        assert str(e).startswith(f"{path}: not a regular file"), (name, str(e))


def test_a_bundle_member_that_is_not_a_file_is_not_called_missing(tmp_path: Path) -> None:
    d = tmp_path / "b"
    shutil.copytree(
        DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*", "target_*")
    )
    (d / "a_landmarks.json").unlink()
    (d / "a_landmarks.json").symlink_to("/dev/zero")
    with pytest.raises(FaceretError, match=r"a_landmarks\.json: not a regular file") as e:
        load_bundle(d)
    assert "missing" not in str(e.value)


def _digest(p: Path) -> bytes:
    return p.read_bytes() if p.is_file() else b""


def test_no_command_writes_over_what_it_reads(tmp_path: Path) -> None:
    """Issue 18: `eval BUNDLE --figure BUNDLE/model.onnx` turned the model into a PNG (and
    `--json`/`--figure` over every bundle file, `--figure` equal to `--json`), `make-avatar
    --out D --face D/avatar.glb` overwrote the face it read. Every writing command now applies
    `run`'s rule (core/guard.py) before any work."""
    d = tmp_path / "bundle"
    shutil.copytree(DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "target_*"))
    anim = str(d / "source_test_anim.glb") if (d / "source_test_anim.glb").exists() else None
    anim = anim or str(DEMO / "source_test_anim.glb")
    members = ["model.onnx", "faceret.json", "a_rest.glb", "b_rest.glb", "a_landmarks.json"]
    for member in members:
        target = d / member
        before = _digest(target)
        for flag in ("--figure", "--json"):
            code, err = run_cli(["eval", str(d), "--source-anim", anim, flag, str(target)])
            assert_one_line_error(code, err, str(target), f"the bundle's {member}")
            assert _digest(target) == before, member
    same = tmp_path / "same.out"
    code, err = run_cli(
        ["eval", str(d), "--source-anim", anim, "--json", str(same), "--figure", str(same)]
    )
    assert_one_line_error(code, err, "give them different paths")
    code, err = run_cli(["eval", str(d), "--source-anim", anim, "--figure", anim])
    assert_one_line_error(code, err, "--source-anim")

    me = tmp_path / "me"
    me.mkdir()
    face = me / "avatar.glb"
    shutil.copy(REPO_ROOT / "tests/fixtures/avatar_tiny/avatar.glb", face)
    before = face.read_bytes()
    code, err = run_cli(["make-avatar", "--out", str(me), "--face", str(face)])
    assert_one_line_error(code, err, "the face")
    assert face.read_bytes() == before

    ckpt = tmp_path / "out" / "model.onnx"  # a checkpoint named like a bundle file
    ckpt.parent.mkdir()
    ckpt.write_bytes(b"pretend")
    code, err = run_cli(["export", str(ckpt), "--out", str(ckpt.parent)])
    assert_one_line_error(code, err, "the checkpoint")
    assert ckpt.read_bytes() == b"pretend"

    mesh = tmp_path / "face.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    code, err = run_cli(["landmarks", str(mesh), "-o", str(mesh)])
    assert_one_line_error(code, err, "the input")
    code, err = run_cli(["landmarks", str(mesh), "-o", str(tmp_path / "l.json"), "--picture",
                         str(tmp_path / "l.json")])  # fmt: skip
    assert_one_line_error(code, err, "give them different paths")


def test_atomic_writes_do_not_replace_links_or_devices(tmp_path: Path) -> None:
    from faceret_train.core.atomic import write_text_atomic

    real = tmp_path / "real.json"
    real.write_text("keep")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    with pytest.raises(FaceretError, match="is a symbolic link, not a regular file"):
        write_text_atomic(link, "new")
    assert real.read_text() == "keep" and link.is_symlink()
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    with pytest.raises(FaceretError, match="device, FIFO or socket"):
        write_text_atomic(fifo, "new")


@pytest.fixture(scope="module")
def anchored_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("anchored")
    argv = ["fit", "--source", str(DEMO / "source_rig.glb")]
    argv += ["--source-landmarks", str(DEMO / "source_landmarks.json")]
    argv += ["--source-anim", str(DEMO / "source_anim.glb")]
    argv += ["--target", str(DEMO / "target_rig.glb")]
    argv += ["--target-landmarks", str(DEMO / "target_landmarks.json")]
    argv += ["--target-anim", str(DEMO / "target_anim.glb"), "--out", str(out), "--quiet"]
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


def test_a_changed_bundle_file_is_refused_by_its_checksum(tmp_path: Path) -> None:
    """Issue 18: 87 of 100 bit flips in model.onnx were accepted; with `checksums` (every
    export, and the committed bundles) the trainer's reader refuses them as the engine does."""
    d = tmp_path / "b"
    shutil.copytree(
        DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*", "target_*")
    )
    load_bundle(d)
    model = d / "model.onnx"
    data = bytearray(model.read_bytes())
    data[len(data) // 2] ^= 0x10
    model.write_bytes(bytes(data))
    with pytest.raises(
        FaceretError, match=r"model\.onnx: its SHA-256 is .* changed or was damaged"
    ):
        load_bundle(d)
    m = json.loads((d / "faceret.json").read_text())
    del m["checksums"]
    (d / "faceret.json").write_text(json.dumps(m))
    load_bundle(d)  # an older bundle, without checksums, still loads


def test_a_bad_landmark_template_is_one_line(tmp_path: Path) -> None:
    """Issue 18: `landmarks --template` on a bad npz ended in `unexpected IndexError` or
    `Factor is exactly singular`."""
    from faceret_train.characters.landmarks_auto.template import DEFAULT_TEMPLATE, Template

    good = Template.load(DEFAULT_TEMPLATE)
    face = tmp_path / "face.glb"
    shutil.copy(DEMO / "source_rig.glb", face)
    cases = {
        "out of range": dict(landmarks68=np.full(68, 10**6)),
        "negative": dict(landmarks68=-np.arange(68)),
        "a point": dict(positions=np.zeros_like(good.positions)),
        "bad triangles": dict(triangles=np.full((4, 3), 10**6)),
        "flat rows": dict(positions=good.positions[:, :2]),
    }
    for case, change in cases.items():
        arrays = {"positions": good.positions, "triangles": good.triangles,
                  "landmarks68": good.landmarks, **change}  # fmt: skip
        p = tmp_path / f"{case.replace(' ', '_')}.npz"
        np.savez(p, **arrays)
        code, err = run_cli(["landmarks", str(face), "--template", str(p), "-o",
                             str(tmp_path / "l.json")])  # fmt: skip
        assert_one_line_error(code, err, str(p))
    p = tmp_path / "not.npz"
    p.write_bytes(b"PK\x03\x04 not really")
    code, err = run_cli(
        ["landmarks", str(face), "--template", str(p), "-o", str(tmp_path / "x.json")]
    )
    assert_one_line_error(code, err)


def test_obj_parts_are_limited_and_a_byte_order_mark_is_skipped() -> None:
    """Issue 18: 400,000 `g` lines (7 MB) took 1.4 GB in Rust and 50 s here; the readers stop
    at MAX_PARTS parts. A byte order mark made the first `v` line a keyword of its own."""
    head = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
    body = "".join(f"g g{i}\nf 1 2 3\n" for i in range(io_obj.MAX_PARTS))
    assert len(parse_obj(head + body, "g.obj").parts) == io_obj.MAX_PARTS
    line = 3 + 2 * io_obj.MAX_PARTS + 2
    with pytest.raises(FaceretError, match=rf"^g\.obj:{line}: more than {io_obj.MAX_PARTS} parts"):
        parse_obj(head + body + "g one_too_many\nf 1 2 3\n", "g.obj")
    assert parse_obj(b"\xef\xbb\xbf" + head.encode() + b"f 1 2 3\n", "bom.obj").vertex_count == 3


def test_wide_takes_are_limited() -> None:
    from faceret_train.core.livelink import MAX_COLUMNS, parse_livelink_csv

    def wide(n: int) -> str:
        names = ",".join(f"c{i}" for i in range(n))
        return f"Timecode,BlendShapeCount,{names}\n00:00:00:00.000,1,{','.join(['0'] * n)}\n"

    assert len(parse_livelink_csv(wide(MAX_COLUMNS - 2), "w.csv").curve_names) == MAX_COLUMNS - 2
    with pytest.raises(FaceretError, match=rf"^w\.csv:1: the header has {MAX_COLUMNS + 1} columns"):
        parse_livelink_csv(wide(MAX_COLUMNS - 1), "w.csv")


def test_ties_are_broken_by_hops_then_by_index() -> None:
    """The tie-breaking now runs one landmark at a time (it kept a (vertices × 88) hop table:
    1.1 GB for a million coincident vertices); the rule written out agrees."""
    from faceret_train.core.tables import adjacency_csr, assign_regions, hop_distances

    positions = np.zeros((12, 3), np.float32)
    positions[[3, 8]] = [1, 0, 0]
    edges = np.array([[i, i + 1] for i in range(11)], np.int64)
    landmarks = np.array([0, 5, 11, 3, 8], np.int64)
    got = assign_regions(positions, edges, landmarks)
    indptr, nbrs = adjacency_csr(12, edges)
    hops = [hop_distances(indptr, nbrs, int(v)) for v in landmarks]
    for v in range(12):
        tied = [k for k in range(5) if (positions[landmarks[k]] == positions[v]).all()]
        assert got[v] == min(tied, key=lambda k: (hops[k][v], k)), v


def _peak_mb(code: str) -> float:
    """The peak memory (MB) of a fresh Python process running `code`, or of the children it
    ran. Its own is VmHWM, the high-water mark of its memory since it started: `ru_maxrss`
    would carry over the size of the process that forked it (pytest with torch, 570 MB). The
    children's `ru_maxrss` carries over only this small process's."""
    probe = (
        "import resource, sys\n" + code + "\n"
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM:')][0].split()[1]\n"
        "print(max(int(hwm), resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(PYTHON)}
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, env=env, check=True
    )
    return int(out.stdout.split()[-1]) / 1024


def test_ordinary_inputs_under_10_mb_stay_under_512_mb(tmp_path: Path) -> None:
    """Issue 18: `tables` on a one-million-vertex OBJ (8 MB) peaked at 1.1 GB here and 936 MB
    in Rust; an OBJ of 400,000 groups (7 MB) at 1.4 GB in Rust. Peak memory is measured, not
    timed, in fresh processes; both languages must stay under the issue's 512 MB."""
    if not Path("/proc/self/status").is_file():
        pytest.skip("peak memory is read from /proc (Linux)")
    big = tmp_path / "big.obj"
    big.write_bytes(b"v 0 0 0\n" * 1_000_000 + b"f 1 2 3\n")
    lm = tmp_path / "lm.json"
    LandmarkFile(indices=list(range(68))).save(lm)
    groups = tmp_path / "groups.obj"
    groups.write_text(
        "v 0 0 0\nv 1 0 0\nv 0 1 0\n" + "".join(f"g g{i}\nf 1 2 3\n" for i in range(400_000))
    )
    for path in (big, groups):
        assert path.stat().st_size < 10_000_000
    python = _peak_mb(
        "from faceret_train.cli import main\n"
        f"try:\n    main(['tables', {str(big)!r}, '--landmarks', {str(lm)!r}])\n"
        "except SystemExit:\n    pass"
    )
    print(f"python tables on a 1M-vertex OBJ: {python:.0f} MB")
    assert python < 512, python
    from test_cross_rust import faceret_bin

    exe = str(faceret_bin())
    for argv in (["tables", str(big), "--landmarks", str(lm)], ["inspect", str(groups)]):
        rust = _peak_mb(f"import subprocess\nsubprocess.run({[exe, *argv]!r}, capture_output=True)")
        print(f"rust {argv[0]} {Path(argv[1]).name}: {rust:.0f} MB")
        assert rust < 512, (argv, rust)


def test_trainer_errors_name_their_files(tmp_path: Path) -> None:
    """Issue 18: `1 frame(s) cannot be split`, `the character never moves` and `the face has
    3 vertices, fewer than the 68 landmarks` named no file."""
    from faceret_train.data import prepare_character

    source = load_character("source", DEMO / "source_rig.glb", DEMO / "source_landmarks.json")
    one = tmp_path / "one.csv"
    one.write_text("Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,1,0.5\n")
    still = tmp_path / "still.csv"
    still.write_text("Timecode,BlendShapeCount,JawOpen\n" + "".join(
        f"00:00:00:{2 * f:02}.000,1,0\n" for f in range(6)))  # fmt: skip
    for take, words in ((one, "cannot be split"), (still, "never moves")):
        with pytest.raises(FaceretError, match=words) as e:
            prepare_character(source, [take], frame_count=None, test_fraction=0.2,
                              std_floor_rel=0.01, seed=0)  # fmt: skip
        assert str(take) in str(e.value)
    tri = tmp_path / "tri.obj"
    tri.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    code, err = run_cli(["landmarks", str(tri), "-o", str(tmp_path / "l.json")])
    assert_one_line_error(code, err, f"{tri}: the face has 3 vertices")


def test_a_unit_the_manifest_gets_wrong_is_the_manifests_error(tmp_path: Path) -> None:
    """Issue 18: `"units": "furlong"` in faceret.json read as a wrong `--units`."""
    from faceret_train.bundle.evaluate import resolve_units

    d = tmp_path / "b"
    shutil.copytree(
        DEMO, d, ignore=shutil.ignore_patterns("*.png", "eval_*", "source_*", "target_*")
    )
    m = json.loads((d / "faceret.json").read_text())
    m["units"] = "furlong"
    (d / "faceret.json").write_text(json.dumps(m))
    with pytest.raises(
        FaceretError, match=r"faceret\.json: the 'units' of character 'b' is 'furlong'"
    ):
        resolve_units(None, load_bundle(d))
    assert resolve_units("cm", load_bundle(d)) == ("cm", "--units")
