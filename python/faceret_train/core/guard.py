"""Outputs never go over what a command reads, nor over each other (mirrors
crates/faceret/src/output/guard.rs).

An `OutputGuard` is told every file the command reads and every output; `output` refuses an
output whose path is one of them (compared by resolved path, so `./x` and a symlinked folder are
caught) or that exists as something other than a regular file (`check_replaceable`): the atomic
write renames a new file into place, which would replace a symlink's target's name or a device.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from .errors import file_error


def canonical(path: str | Path) -> Path:
    """The path with every symlink resolved, also when it does not exist yet."""
    return Path(os.path.realpath(path))


def check_replaceable(path: str | Path) -> None:
    """Refuse a path whose current entry is not a regular file (absent is fine)."""
    p = Path(path)
    try:
        st = os.lstat(p)
    except OSError:
        return
    if stat.S_ISREG(st.st_mode):
        return
    if stat.S_ISLNK(st.st_mode):
        what = "a symbolic link"
    elif stat.S_ISDIR(st.st_mode):
        what = "a folder"
    else:
        what = "a device, FIFO or socket"
    raise file_error(
        p,
        f"is {what}, not a regular file: faceret-train writes through a temporary file and a "
        "rename, which would replace it; write to a regular file path instead",
    )


class OutputGuard:
    """The paths a command reads and writes."""

    def __init__(self) -> None:
        self.inputs: dict[Path, str] = {}
        self.outputs: dict[Path, str] = {}

    def input(self, path: str | Path | None, what: str) -> None:
        """Record a file the command reads (None is skipped); a folder records every regular
        file in it (a folder of OBJ frames, a bundle)."""
        if path is None:
            return
        p = Path(path)
        if p.is_dir():
            for child in sorted(p.iterdir()):
                if child.is_file():
                    self.inputs[canonical(child)] = f"{what}'s {child.name}"
            return
        self.inputs[canonical(p)] = what

    def output(self, path: str | Path, what: str) -> None:
        """Check an output path and record it: an error when it is an input, another output,
        or exists as something other than a regular file."""
        key = canonical(path)
        if key in self.inputs:
            raise file_error(
                path, f"the {what} would overwrite {self.inputs[key]}, which this command reads"
            )
        if key in self.outputs:
            raise file_error(
                path, f"the {what} is also the {self.outputs[key]}; give them different paths"
            )
        check_replaceable(path)
        self.outputs[key] = what
