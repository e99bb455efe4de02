"""Atomic file writes: a temporary file beside the target, then a rename, so no reader ever sees
half a file and a failed write leaves the old one in place; and output folders, checked and
made before the work that fills them."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import file_error
from .guard import check_replaceable


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write `data` to `path` atomically; a failure is a one-line `FaceretError` naming
    `path` (not the temporary file) and why."""
    target = Path(path)
    try:
        _write(target, data)
    except OSError as e:
        raise file_error(target, f"cannot write the file ({e.strerror or e})") from None


def _write(target: Path, data: bytes) -> None:
    folder = target.parent if str(target.parent) else Path(".")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise NotADirectoryError(20, f"{folder} is a file, not a folder") from None
    if target.is_dir():
        raise IsADirectoryError(21, "it is a folder")
    check_replaceable(target)  # a symlink, device or FIFO would be replaced by the rename
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes the file private; give it normal rights
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    write_bytes_atomic(path, text.encode("utf-8"))


def make_output_folder(out: Path) -> None:
    """Create `out` (and its parents) for writing, or a one-line error saying why not."""
    if out.exists() and not out.is_dir():
        raise file_error(out, "exists and is not a folder (the output names a folder)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise file_error(out, f"cannot create the folder ({e.strerror or e})") from None


def check_writable_folder(out: Path) -> None:
    """Fail now, before any work, when `out` could not be created or written: the nearest
    folder that exists must take a new file (tried, not guessed from permission bits)."""
    existing = out
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise file_error(existing, "exists and is not a folder (the output names a folder)")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as e:
        raise file_error(out, f"cannot write there ({e.strerror or e})") from None
