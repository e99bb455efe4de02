"""Blendshape name matching across ARKit, ICT-FaceKit and camel-case conventions
(mirrors crates/faceret/src/names.rs)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .errors import FaceretError

_SEPARATORS = "_.- "
# the 52 ARKit blendshapes in Live Link Face's column order
ARKIT_NAMES = [
    "EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft", "EyeLookOutLeft", "EyeLookUpLeft",
    "EyeSquintLeft", "EyeWideLeft", "EyeBlinkRight", "EyeLookDownRight", "EyeLookInRight",
    "EyeLookOutRight", "EyeLookUpRight", "EyeSquintRight", "EyeWideRight", "JawForward",
    "JawRight", "JawLeft", "JawOpen", "MouthClose", "MouthFunnel", "MouthPucker", "MouthRight",
    "MouthLeft", "MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight",
    "MouthDimpleLeft", "MouthDimpleRight", "MouthStretchLeft", "MouthStretchRight",
    "MouthRollLower", "MouthRollUpper", "MouthShrugLower", "MouthShrugUpper", "MouthPressLeft",
    "MouthPressRight", "MouthLowerDownLeft", "MouthLowerDownRight", "MouthUpperUpLeft",
    "MouthUpperUpRight", "BrowDownLeft", "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft",
    "BrowOuterUpRight", "CheekPuff", "CheekSquintLeft", "CheekSquintRight", "NoseSneerLeft",
    "NoseSneerRight", "TongueOut",
]  # fmt: skip


def canonical_name(name: str) -> str:
    """`EyeBlinkLeft`, `eyeBlink_L` and `eyeBlinkLeft` all become `eyeblinkleft`; a prefix up to
    the last `.`, `:` or `|` (an FBX deformer or namespace: `blendShape1.jawOpen`,
    `shapes.jawOpen`, `head:jawOpen`) is dropped."""
    s = name.strip()
    side = ""
    if len(s) >= 2 and s[-2] in _SEPARATORS and s[-1] in "LlRr":
        side = "left" if s[-1] in "Ll" else "right"
        s = s[:-2]
    cut = max(s.rfind(c) for c in ".:|")
    if 0 <= cut < len(s) - 1:
        s = s[cut + 1 :]
    return "".join(c.lower() for c in s if c.isascii() and c.isalnum()) + side


def bind_curves(curve_names: list[str], rig_names: list[str]) -> list[tuple[int, int]]:
    """(curve index, rig target index) pairs: exact name, canonical key, then split L/R shapes."""
    keys = [canonical_name(n) for n in rig_names]
    pairs: list[tuple[int, int]] = []
    for c, name in enumerate(curve_names):
        if name in rig_names:
            pairs.append((c, rig_names.index(name)))
            continue
        key = canonical_name(name)
        if key in keys:
            pairs.append((c, keys.index(key)))
            continue
        for k in (key + "left", key + "right"):
            if k in keys:
                pairs.append((c, keys.index(k)))
    if curve_names and not pairs:
        raise FaceretError(
            f"animation curves: none of the {len(curve_names)} curves ({curve_names[0]}...) "
            f"matches a morph target of the mesh ({len(rig_names)} targets)"
        )
    return pairs


def rig_weights(
    curve_names: list[str], curve_values: NDArray[np.float32], rig_names: list[str]
) -> NDArray[np.float32]:
    """(F, K) curve values → (F, M) weights for the rig's morph targets."""
    values = np.asarray(curve_values, np.float32)
    out = np.zeros(values.shape[:-1] + (len(rig_names),), np.float32)
    for c, t in bind_curves(curve_names, rig_names):
        out[..., t] = values[..., c]
    return out
