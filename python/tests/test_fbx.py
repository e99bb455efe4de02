"""FBX heads through Blender (`core/fbx.py`), in both languages: FBX files made with Blender
(`tests/make_fbx.py`) from the avatar fixture (`tests/fixtures/avatar.glb`: six meshes under a
0.01-scaled armature, the face `AvatarHead` with the demo's 18 shapes) — binary in metres with
Maya's `blendShape1.` prefix, ASCII in centimetres with `shapes.` — read like the avatar they
were made from, by Python and by the Rust CLI (the same cached GLB), then an FBX head goes
through `fit` (landmarks placed for it, the demo target's take binding to its prefixed shapes)
→ `run --rig --into` the FBX → a valid GLB with the face moving with the take.

Skips without a Python that imports `bpy` (fails with FACERET_REQUIRE_BLENDER=1). About 40 s
on a shared 2-core CPU, most of it Blender and the fit (run in this process)."""

from __future__ import annotations

import json
import os
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from test_cross_rust import faceret_bin
from test_e2e_avatar import validator_errors

from faceret_train.cli import main as fit_command
from faceret_train.core import fbx
from faceret_train.core.errors import FaceretError
from faceret_train.core.gltf import load_gltf
from faceret_train.core.load import load_mesh
from faceret_train.core.paths import REPO_ROOT
from faceret_train.core.region import select_parts

AVATAR = REPO_ROOT / "tests" / "fixtures" / "avatar.glb"
DEMO = REPO_ROOT / "models" / "demo"
#: name → (make_fbx.py options, the shape keys' prefix)
KINDS = {
    "binary_m": (["--prefix", "blendShape1.", "--unit", "m"], "blendShape1."),
    "ascii_cm": (["--prefix", "shapes.", "--unit", "cm", "--ascii"], "shapes."),
}
#: Meshes compared with the avatar's. The hair hangs under a joint node, which Blender's glTF
#: importer (making the test files, not reading them) places 9.9 m off; it is left out.
MESHES = ["AvatarHead", "AvatarTeeth", "AvatarBody", "EyeLeft", "EyeRight"]


def blender_or_skip() -> Path:
    try:
        return fbx.blender_python()
    except FaceretError as e:
        if os.environ.get("FACERET_REQUIRE_BLENDER") == "1":
            pytest.fail(str(e))
        pytest.skip(str(e))


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Path]]:
    """The FBX files, with the conversion cache in a folder of this module's own."""
    python = blender_or_skip()
    root = tmp_path_factory.mktemp("fbx")
    with pytest.MonkeyPatch.context() as env:
        env.setenv("FACERET_CACHE", str(root / "cache"))
        files = {}
        for kind, (options, _) in KINDS.items():
            out = root / f"head_{kind}.fbx"
            subprocess.run(
                [str(python), str(REPO_ROOT / "tests" / "make_fbx.py"), str(AVATAR), str(out)]
                + options,
                check=True,
                capture_output=True,
            )
            files[kind] = out
        yield files


def test_the_files_are_what_they_claim(made: dict[str, Path]) -> None:
    assert made["binary_m"].read_bytes().startswith(b"Kaydara FBX Binary")
    text = made["ascii_cm"].read_text()
    assert text.startswith("; FBX 7.4.0 project file")
    # A unit is a centimetre, and the coordinates are centimetres (the head is 1.5-1.8 m up).
    unit = re.search(r'"UnitScaleFactor", "double", "Number", "", ([0-9.e+-]+)', text)
    assert unit is not None and float(unit.group(1)) == 1.0
    vertices = re.findall(r"Vertices: \*\d+ \{\s*a: ([^}]*)\}", text)
    assert max(abs(float(v)) for block in vertices for v in block.split(",")) > 100


@pytest.mark.parametrize("kind", list(KINDS))
def test_an_fbx_reads_like_the_avatar_it_was_made_from(made: dict[str, Path], kind: str) -> None:
    prefix = KINDS[kind][1]
    mesh = load_mesh(made[kind])
    avatar = load_gltf(AVATAR)[0]
    for name in MESHES:
        got, want = select_parts(mesh, name).mesh, select_parts(avatar, name).mesh
        # In metres whatever the file's unit, each mesh's vertices in the avatar's order.
        np.testing.assert_allclose(got.positions, want.positions, rtol=0, atol=2e-6)
        assert got.morph_names == [prefix + n for n in want.morph_names], name
        np.testing.assert_allclose(got.morph_deltas, want.morph_deltas, rtol=0, atol=2e-6)


def test_the_conversion_is_cached_deterministic_and_shared_with_rust(
    made: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    source = made["binary_m"]
    glb = fbx.glb_of_fbx(source)
    assert glb.parent == Path(os.environ["FACERET_CACHE"]) / "fbx"
    assert not any(p.suffix == ".glb" for p in source.parent.iterdir()), "nothing beside it"
    # Cached: no Blender is needed the second time.
    with monkeypatch.context() as env:
        env.setenv("FACERET_BLENDER_PYTHON", str(tmp_path / "no-python"))
        assert fbx.glb_of_fbx(source) == glb
    # The Rust CLI converts it again in a cache of its own: the same bytes, the same mesh.
    rust_cache = tmp_path / "rust-cache"
    out = subprocess.run(
        [str(faceret_bin()), "inspect", str(source), "--json"],
        capture_output=True,
        text=True,
        env={**os.environ, "FACERET_CACHE": str(rust_cache)},
        check=False,
    )
    assert out.returncode == 0, out.stderr
    (rust_glb,) = (rust_cache / "fbx").glob("*.glb")
    assert rust_glb.name == glb.name
    assert rust_glb.read_bytes() == glb.read_bytes()
    report = json.loads(out.stdout)
    assert report["vertices"] == load_mesh(source).vertex_count
    head = next(m for m in report["meshes"] if m["name"] == "AvatarHead")
    assert head["target_names"][0].startswith("blendShape1.")


def test_bad_fbx_files_and_no_blender_are_one_line_errors(
    made: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    broken = tmp_path / "broken.fbx"
    broken.write_bytes(b"Kaydara FBX Binary  \x00\x1a\x00" + b"\xff" * 64)
    with pytest.raises(FaceretError) as e:
        load_mesh(broken)
    assert str(e.value).startswith(f"{broken}: ") and "\n" not in str(e.value), e.value
    monkeypatch.setenv("FACERET_BLENDER_PYTHON", str(tmp_path / "no-python"))
    fresh = tmp_path / "fresh.fbx"
    fresh.write_bytes(made["binary_m"].read_bytes() + b"\0")
    with pytest.raises(FaceretError, match="FACERET_BLENDER_PYTHON"):
        load_mesh(fresh)


def test_an_fbx_head_through_fit_run_and_into(
    made: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    head = made["ascii_cm"]
    bundle = tmp_path / "model"
    # `faceret-train fit` in this process (the command's own entry point): torch and its ONNX
    # exporter are warm from the tests before, which saves a fresh process's 15 s or so.
    fit_command(
        ["fit", "--quiet"]
        + ["--source", str(DEMO / "source_rig.glb")]
        + ["--source-landmarks", str(DEMO / "source_landmarks.json")]
        + ["--source-anim", str(DEMO / "source_anim.glb")]
        + ["--target", str(head), "--target-anim", str(DEMO / "target_anim.glb")]
        + ["--frames", "120", "--out", str(bundle)]
    )
    said = capsys.readouterr().out
    assert "target: using mesh 'AvatarHead' (333 vertices, 18 morph targets)" in said, said

    out = tmp_path / "head_animated.glb"
    run = subprocess.run(
        [str(faceret_bin()), "run", str(DEMO / "source_test_anim.glb"), "--model", str(bundle)]
        + ["--rig", "--into", str(head), "-o", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    assert "the animation drives 'AvatarHead' (18 targets)" in run.stdout, run.stdout

    converted = fbx.glb_of_fbx(head)
    errors, before = validator_errors(out), validator_errors(converted)
    if errors is not None and before is not None:
        assert errors <= before, f"{errors} validator errors, the converted FBX has {before}"
    # The take plays on the head's own, prefixed shapes: its jaw follows A's.
    animations = load_gltf(out)[1]
    take = animations[-1]
    assert take.curve_names is not None and take.weights is not None
    assert "shapes.jawOpen" in take.curve_names, take.curve_names
    (source_take,) = load_gltf(DEMO / "source_test_anim.glb")[1]
    assert source_take.curve_names is not None and source_take.weights is not None
    a_jaw = source_take.weights[:, source_take.curve_names.index("jawOpen")]
    b_jaw = take.weights[:, take.curve_names.index("shapes.jawOpen")]
    correlation = float(np.corrcoef(a_jaw, b_jaw)[0, 1])
    assert correlation > 0.8, correlation
    print(f"fbx e2e: validator errors {errors} (converted {before}); jaw {correlation:.3f}")
