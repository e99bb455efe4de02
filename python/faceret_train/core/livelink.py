"""Live Link Face CSV (ARKit blendshape curves), read by the faceret library
(`faceret::io::livelink` through `faceret_py`, the engine's reader).

Columns: `Timecode` (HH:MM:SS:FF.fff, FF on a 60-frame base), `BlendShapeCount`, the ARKit
blendshapes in PascalCase, then head and eye rotations (not curves: left out). Rows with
`BlendShapeCount` 0 are tracking losses and are skipped; values are clamped to [0, 1]; the
frame rate is `round(1 / median(dt))`.
"""

from __future__ import annotations

from pathlib import Path

from .mesh import Animation
from .native import animation_from_dict, library, limit, translated

# the library's limit: each column costs memory per row and in reports
MAX_COLUMNS = limit("LIVELINK_MAX_COLUMNS", 10_000)


@translated
def is_rotation(column: str) -> bool:
    """Whether a header column is a head or eye rotation rather than a blendshape curve (the
    library's rule, for callers that look at a file's header themselves)."""
    rotation: bool = library().is_rotation(column)
    return rotation


@translated
def parse_livelink_csv(text: str | bytes, path: str | Path) -> Animation:
    """Parse Live Link Face CSV text; `path` names it in errors and the animation."""
    data = text.encode("utf-8") if isinstance(text, str) else bytes(text)
    return animation_from_dict(library().parse_livelink_csv(data, Path(path)))


@translated
def load_livelink_csv(path: str | Path) -> Animation:
    """A Live Link Face CSV file's curves as a weights animation."""
    return animation_from_dict(library().load_livelink_csv(Path(path)))


__all__ = ["MAX_COLUMNS", "is_rotation", "load_livelink_csv", "parse_livelink_csv"]
