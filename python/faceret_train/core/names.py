"""Blendshape name matching across ARKit, ICT-FaceKit and camel-case conventions, by the faceret
library (`faceret::names` through `faceret_py`): curves bind to a rig's targets in training as
they do in `faceret run`."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .native import library, translated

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


@translated
def canonical_name(name: str) -> str:
    """`EyeBlinkLeft`, `eyeBlink_L` and `eyeBlinkLeft` all become `eyeblinkleft`; a prefix up to
    the last `.`, `:` or `|` (an FBX deformer or namespace: `blendShape1.jawOpen`,
    `shapes.jawOpen`, `head:jawOpen`) is dropped (`names::canonical_name`)."""
    key: str = library().canonical_name(name)
    return key


@translated
def bind_curves(curve_names: list[str], rig_names: list[str]) -> list[tuple[int, int]]:
    """(curve index, rig target index) pairs: exact name, canonical key, then split L/R shapes;
    an error when curves are given and none drives a target (`names::bind_curves`)."""
    return [(int(c), int(t)) for c, t in library().bind_curves(list(curve_names), list(rig_names))]


def rig_weights(
    curve_names: list[str], curve_values: NDArray[np.float32], rig_names: list[str]
) -> NDArray[np.float32]:
    """(F, K) curve values → (F, M) weights for the rig's morph targets."""
    values = np.asarray(curve_values, np.float32)
    out = np.zeros(values.shape[:-1] + (len(rig_names),), np.float32)
    for c, t in bind_curves(curve_names, rig_names):
        out[..., t] = values[..., c]
    return out
