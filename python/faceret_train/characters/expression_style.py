"""Expression styles: a character's blendshapes changed per shape, so that its expressions are
not a warp of another character's (`make-ict --expression-style`).

A space warp (`stylise.py`) changes the face's geometry and carries every expression along, so
two warped characters still move "the same way". An artist's character does not: its jaw opens
wider with another lip shape, its smile lifts the corners higher, its blink squeezes the lower
lid. An expression style models that as a mixing of the rig's own shapes: B's target j is
Σ_k M[j, k] · A-style target k, with M = I + a · (M₀ − I) for a preset M₀ at strength a.
Because B's shapes stay inside the span of the original ones, the same weights on both rigs
are still a true pair (the ground truth), but no similarity or warp maps one onto the other.

Presets (ICT-FaceKit / ARKit shape names; `_L`/`_R` presets apply to both sides):

- `wide-jaw`: jawOpen opens 30% wider and funnels and drops the lower lip
  (jawOpen ← 1.3 jawOpen + 0.35 mouthFunnel + 0.25 mouthLowerDown_L/R).
- `high-smile`: mouthSmile lifts the corners and the upper lip and squints the cheeks
  (mouthSmile ← 1.2 mouthSmile + 0.4 mouthUpperUp + 0.5 cheekSquint).
- `strong-blink`: eyeBlink squeezes the lower lid (eyeBlink ← eyeBlink + 0.6 eyeSquint
  + 0.2 cheekSquint).
- `big-brows`: brows travel further and the frown wrinkles the nose (browInnerUp ← 1.5
  browInnerUp, browOuterUp ← 1.4 browOuterUp, browDown ← 0.8 browDown + 0.3 noseSneer).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..core.errors import FaceretError
from .stylise import parse_presets

SIDES = ("_L", "_R")
# preset → {target: {source shape: coefficient}}; a trailing "*" stands for each side
PRESETS: dict[str, dict[str, dict[str, float]]] = {
    "wide-jaw": {
        "jawOpen": {
            "jawOpen": 1.3,
            "mouthFunnel": 0.35,
            "mouthLowerDown_L": 0.25,
            "mouthLowerDown_R": 0.25,
        },
    },
    "high-smile": {
        "mouthSmile*": {"mouthSmile*": 1.2, "mouthUpperUp*": 0.4, "cheekSquint*": 0.5},
    },
    "strong-blink": {
        "eyeBlink*": {"eyeBlink*": 1.0, "eyeSquint*": 0.6, "cheekSquint*": 0.2},
    },
    "big-brows": {
        "browInnerUp*": {"browInnerUp*": 1.5},
        "browOuterUp*": {"browOuterUp*": 1.4},
        "browDown*": {"browDown*": 0.8, "noseSneer*": 0.3},
    },
}
DEFAULT_AMOUNT = 1.0
MAX_AMOUNT = 2.0


def parse_expression_style(text: str) -> list[tuple[str, float]]:
    """`wide-jaw,high-smile=0.5` → [("wide-jaw", 1.0), ("high-smile", 0.5)]."""
    defaults = {name: DEFAULT_AMOUNT for name in PRESETS}
    return parse_presets(text, defaults, "--expression-style", MAX_AMOUNT)


def _expand(rule: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """Rules with `*` written out for both sides."""
    out: dict[str, dict[str, float]] = {}
    for target, mix in rule.items():
        sides = SIDES if target.endswith("*") else ("",)
        for side in sides:
            out[target.rstrip("*") + side] = {
                k.rstrip("*") + (side if k.endswith("*") else ""): v for k, v in mix.items()
            }
    return out


def style_matrix(names: list[str], presets: list[tuple[str, float]]) -> NDArray[np.float64]:
    """The (M, M) mixing matrix of `presets` (applied in order) over the rig's shape `names`."""
    m = len(names)
    index = {n: i for i, n in enumerate(names)}
    total = np.eye(m)
    for preset, amount in presets:
        step = np.eye(m)
        for target, mix in _expand(PRESETS[preset]).items():
            missing = [n for n in (target, *mix) if n not in index]
            if missing:
                raise FaceretError(
                    f"expression style '{preset}': the rig has no shape {', '.join(missing)}"
                )
            row = np.zeros(m)
            for source, coefficient in mix.items():
                row[index[source]] += coefficient
            step[index[target]] = (1.0 - amount) * step[index[target]] + amount * row
        total = step @ total
    return total


def apply_expression_style(
    deltas: NDArray[np.floating], names: list[str], presets: list[tuple[str, float]]
) -> NDArray[np.float64]:
    """(M, V, 3) morph deltas mixed by the presets' style matrix."""
    d = np.asarray(deltas, np.float64)
    mix = style_matrix(names, presets)
    return np.tensordot(mix, d, axes=1)


__all__ = ["PRESETS", "apply_expression_style", "parse_expression_style", "style_matrix"]
