"""Regression tests of the hardening findings (issues 11 and 18) on the Python side, the
command line and the files it reads and writes: every `faceret-train` subcommand failing on bad
input with one line, never a traceback; every reader refusing special files without blocking;
no command writing over what it reads, atomic writes that replace no link or device; a bundle
file changed behind its checksum; templates, trainer inputs and units as one-line errors naming
their files; memory on ordinary inputs. Checkpoints and resumed runs:
test_hardening_checkpoints.py; the readers agreeing with Rust: test_hardening_readers.py."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from faceret_train.bundle.read import load_bundle
from faceret_train.cli import main
from faceret_train.core import obj as io_obj
from faceret_train.core.errors import FaceretError
from faceret_train.core.landmarks import LandmarkFile
from faceret_train.core.paths import REPO_ROOT
from faceret_train.data import load_character

DEMO = REPO_ROOT / "models" / "demo"
PYTHON = REPO_ROOT / "python"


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
# inputs in every writing command, templates as one-line errors, memory on ordinary files,
# errors that name their files, the bundle's checksums.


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


def test_without_the_binding_a_command_says_how_to_install_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The readers are the library's: without `faceret_py` in the venv, `faceret-train` says in
    one line how to install it instead of failing in the first reader with a traceback."""
    from faceret_train.core import native

    monkeypatch.setattr(native, "_lib", None)
    code, stderr = run_cli(
        ["tables", str(DEMO / "a_rest.glb"), "--landmarks", str(DEMO / "a_landmarks.json")]
    )
    assert_one_line_error(code, stderr, "faceret_py", "scripts/setup.sh")
