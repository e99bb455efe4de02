"""Reading an input file safely (mirrors crates/faceret/src/files.rs): only a regular file, and at
most a bounded number of bytes.

A path can name anything: a symlink to `/dev/zero` never ends and fills memory, a FIFO blocks the
reader forever, a folder is not an input. The file type is checked on the path before opening
(opening a FIFO waits for a writer), the file is opened non-blocking so that a FIFO swapped in
between cannot block either, the type is checked again on the open handle, and reads are capped,
so a file that grows while it is read, or a kernel file whose size says 0 (`/proc`), still ends.
Every reader of the package goes through `open_regular` or `read_regular`.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import BinaryIO

from .errors import FaceretError, file_error

MAX_JSON_BYTES = 64 << 20  # a manifest or landmark file: real ones are kilobytes
MAX_FILE_BYTES = 2 << 30  # a mesh, an animation, a take, a checkpoint: real ones are megabytes


def open_regular(path: str | Path) -> BinaryIO:
    """The regular file `path` opened for reading (binary), or a one-line `FaceretError`
    naming it and why not."""
    p = Path(path)
    try:
        _check(p, os.stat(p))
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FaceretError:
        raise
    except FileNotFoundError:
        raise file_error(p, "no such file") from None
    except OSError as e:
        raise file_error(p, f"cannot read the file ({e.strerror or e})") from None
    try:
        _check(p, os.fstat(fd))
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)  # a regular file: reads are whole again
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str | Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The whole of the regular file `path`, which must hold at most `limit` bytes."""
    p = Path(path)
    with open_regular(p) as f:
        size = os.fstat(f.fileno()).st_size
        if size > limit:
            raise _too_big(p, size, limit)
        try:
            data = f.read(limit + 1)
        except OSError as e:
            raise file_error(p, f"cannot read the file ({e.strerror or e})") from None
    if len(data) > limit:
        raise _too_big(p, len(data), limit)
    return data


def is_regular(path: str | Path) -> bool:
    """Whether `path` names a regular file (a symlink followed): what a reader may open."""
    try:
        return stat.S_ISREG(os.stat(path).st_mode)
    except OSError:
        return False


def not_regular_error(path: str | Path) -> FaceretError | None:
    """The error for an existing `path` that is not a regular file; None when it is one or
    does not exist."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    try:
        _check(Path(path), st)
    except FaceretError as e:
        return e
    return None


def _check(p: Path, st: os.stat_result) -> None:
    if stat.S_ISREG(st.st_mode):
        return
    what = "a folder" if stat.S_ISDIR(st.st_mode) else "a device, FIFO or socket"
    raise file_error(p, f"not a regular file ({what}): not read")


def _too_big(p: Path, size: int, limit: int) -> FaceretError:
    return file_error(
        p, f"{size} bytes, more than the {limit >> 20} MiB faceret reads from such a file"
    )
