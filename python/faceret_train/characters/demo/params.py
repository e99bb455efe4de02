"""The demo pair's parameters: the blendshape names, the frame rate and each character's shape
(`SOURCE` is A, `TARGET` is B), in centimetres and canonical face coordinates (u, v)."""

from __future__ import annotations

from dataclasses import dataclass

FPS = 30.0

# ICT-FaceKit names (the names module matches them to ARKit's, e.g. eyeBlink_L ~ eyeBlinkLeft).
BLENDSHAPES: list[str] = [
    "jawOpen",
    "jawLeft",
    "jawRight",
    "mouthClose",
    "mouthSmile_L",
    "mouthSmile_R",
    "mouthFrown_L",
    "mouthFrown_R",
    "mouthPucker",
    "mouthFunnel",
    "cheekPuff_L",
    "cheekPuff_R",
    "eyeBlink_L",
    "eyeBlink_R",
    "browInnerUp_L",
    "browInnerUp_R",
    "browDown_L",
    "browDown_R",
]

# How far apart (cm) the lips are at rest, in the middle of the mouth.
REST_LIP_GAP = 0.08


@dataclass(frozen=True)
class FaceParams:
    """One character's shape. Lengths in cm; feature positions in canonical (u, v)."""

    name: str
    half_width: float  # W: x = W·u (before the jaw taper)
    half_height: float  # H: y = H·v (before the chin stretch)
    jaw_taper: float  # how much narrower the lower face is
    chin_stretch: float  # extra length of the face below the nose
    depth: float  # how far the sides of the mask curve back
    nose: float  # nose protrusion
    nose_width: float
    brow: float  # brow ridge height
    cheek: float  # cheekbone height
    lips: float  # lip fullness
    chin: float  # chin protrusion
    eye_u: float
    eye_v: float
    eye_w: float  # half width of the eye opening
    eye_open_up: float  # upper lid above the eye line
    eye_open_lo: float  # lower lid below it
    brow_v: float
    nose_tip_v: float
    mouth_v: float
    mouth_w: float  # half width of the mouth
    seed: int  # the mesh jitter (B only)

    @property
    def s_w(self) -> float:
        return self.half_width / SOURCE.half_width

    @property
    def s_h(self) -> float:
        return self.half_height / SOURCE.half_height


SOURCE = FaceParams(
    name="A",
    half_width=7.2,
    half_height=10.8,
    jaw_taper=0.30,
    chin_stretch=0.12,
    depth=12.0,
    nose=1.9,
    nose_width=1.0,
    brow=0.5,
    cheek=0.7,
    lips=0.45,
    chin=1.5,
    eye_u=0.40,
    eye_v=0.19,
    eye_w=0.16,
    eye_open_up=0.048,
    eye_open_lo=0.034,
    brow_v=0.34,
    nose_tip_v=-0.20,
    mouth_v=-0.52,
    mouth_w=0.33,
    seed=0,
)

TARGET = FaceParams(
    name="B",
    half_width=8.1,
    half_height=11.4,
    jaw_taper=0.18,
    chin_stretch=0.40,
    depth=13.0,
    nose=2.7,
    nose_width=1.3,
    brow=0.8,
    cheek=0.9,
    lips=0.6,
    chin=2.0,
    eye_u=0.38,
    eye_v=0.21,
    eye_w=0.15,
    eye_open_up=0.044,
    eye_open_lo=0.030,
    brow_v=0.36,
    nose_tip_v=-0.19,
    mouth_v=-0.50,
    mouth_w=0.30,
    seed=20240611,
)
