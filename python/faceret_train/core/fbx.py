"""FBX files, read as the ecosystem reads them: through Blender. `glb_of_fbx` converts an FBX
to a GLB with Blender's importer and glTF exporter (`fbx_blender.py`, run by a Python that
imports `bpy`), and the glTF reader takes it from there: meshes, parts, shape keys as named
morph targets, units in metres, animations. The Rust engine (`crates/faceret/src/io/fbx.rs`)
runs the same converter and shares the cache, so both sides read the same vertices.

The conversion is cached by content: `CACHE/fbx/SHA.glb`, where SHA is the SHA-256 of the
converter script, a zero byte and the FBX file's bytes, and CACHE is `$FACERET_CACHE`, else
`$XDG_CACHE_HOME/faceret`, else `~/.cache/faceret`. It is written atomically (Blender writes a
temporary name, then a rename) and never beside the user's file.

The Python with `bpy`: `$FACERET_BLENDER_PYTHON` (then nowhere else), else the Blender venv
`scripts/setup.sh` makes (`$FACERET_BPY_VENV`, `$FACERET_VENV-bpy`, the checkout's
`.venv-bpy`)."""

from __future__ import annotations

import hashlib
import os
import subprocess
from pathlib import Path

from .errors import FaceretError, file_error
from .paths import REPO_ROOT

CONVERTER = Path(__file__).with_name("fbx_blender.py")
#: Longest a conversion may take (a large avatar takes seconds).
TIMEOUT_S = 600
_CHUNK = 1 << 20


def blender_python() -> Path:
    """The Python that imports `bpy`, or a one-line error saying how to get one."""
    explicit = os.environ.get("FACERET_BLENDER_PYTHON")
    if explicit:
        if Path(explicit).is_file():
            return Path(explicit)
        raise FaceretError(f"FACERET_BLENDER_PYTHON={explicit}: no such file")
    for candidate in _venv_candidates():
        if candidate.is_file():
            return candidate
    raise FaceretError(
        "reading FBX needs Blender as a Python module (bpy): run scripts/setup.sh (it makes "
        ".venv-bpy) or set FACERET_BLENDER_PYTHON to a Python that imports bpy"
    )


def _venv_candidates() -> list[Path]:
    out = []
    bpy_venv = os.environ.get("FACERET_BPY_VENV")
    if bpy_venv:
        out.append(Path(bpy_venv) / "bin" / "python")
    venv = os.environ.get("FACERET_VENV")
    if venv:
        out.append(Path(f"{venv}-bpy") / "bin" / "python")
    out.append(REPO_ROOT / ".venv-bpy" / "bin" / "python")
    return out


def cache_dir() -> Path:
    """Where converted files are kept (see the module's docstring)."""
    root = os.environ.get("FACERET_CACHE")
    if root:
        return Path(root) / "fbx"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "faceret" / "fbx"


def cache_key(path: Path) -> str:
    """SHA-256 of the converter, a zero byte and the file (read in pieces: memory stays flat)."""
    digest = hashlib.sha256(CONVERTER.read_bytes() + b"\0")
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def glb_of_fbx(path: str | Path) -> Path:
    """The GLB Blender makes of the FBX file at `path` (converted once, then cached)."""
    p = Path(path)
    if not p.is_file():
        raise file_error(p, "not a regular file" if p.exists() else "no such file")
    try:
        key = cache_key(p)
    except OSError as e:
        raise file_error(p, f"cannot read the file ({e.strerror or e})") from None
    folder = cache_dir()
    glb = folder / f"{key}.glb"
    if glb.is_file():
        return glb
    python = blender_python()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise file_error(folder, f"cannot create the FBX cache ({e.strerror or e})") from None
    tmp = folder / f".{key}.{os.getpid()}.tmp.glb"
    try:
        _run_converter(python, p, tmp)
        os.replace(tmp, glb)
    finally:
        tmp.unlink(missing_ok=True)
    return glb


def _run_converter(python: Path, source: Path, out: Path) -> None:
    try:
        done = subprocess.run(
            [str(python), str(CONVERTER), str(source.resolve()), str(out)],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
            check=False,
        )
    except subprocess.TimeoutExpired:
        raise file_error(source, f"Blender did not convert it within {TIMEOUT_S} s") from None
    except OSError as e:
        raise file_error(source, f"cannot run Blender's Python {python} ({e})") from None
    if done.returncode == 0 and out.is_file():
        return
    # The converter's own one line names the file as it was given to it (absolute).
    prefix = f"error: {source.resolve()}: "
    said = [line for line in done.stderr.splitlines() if line.startswith(prefix)]
    if said:
        raise file_error(source, said[-1][len(prefix) :])
    last = (done.stderr.strip().splitlines() or ["no message"])[-1][:300]
    raise file_error(
        source, f"Blender's Python {python} failed to convert it (status {done.returncode}: {last})"
    )
