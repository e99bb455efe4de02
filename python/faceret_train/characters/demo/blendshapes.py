"""The demo pair's blendshapes: displacement fields defined on the canonical face and scaled
to each character, so the same weights make the same expression on both (the pair's ground
truth)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from .fields import F64, bump, kernel, mouth_line, smoothstep
from .geometry import DemoCharacter, jaw_weight, surface
from .params import BLENDSHAPES, FaceParams

# Offsets smaller than this (cm) are stored as exact zeros, so morph targets stay sparse.
_DELTA_EPS = 1e-4


def blendshape_deltas(ch: DemoCharacter) -> NDArray[np.float32]:
    """(M, V, 3) morph-target offsets for BLENDSHAPES, in cm."""
    p = ch.params
    u, v = ch.uv[:, 0], ch.uv[:, 1]
    rest = surface(p, u, v)
    base = surface(p, u, v, features=False)
    mw, sw, sh = p.mouth_w, p.s_w, p.s_h
    ss = 0.5 * (sw + sh)

    def slide(du: F64, dv: F64, full: bool = False) -> F64:
        """Offsets that move the skin by (du, dv) canonical over the skull (or the face)."""
        return surface(p, u + du, v + dv, features=full) - (rest if full else base)

    def vec(dx: F64, dy: F64, dz: F64) -> F64:
        return np.stack([dx * sw, dy * sh, dz * ss], axis=1)

    zero = np.zeros_like(u)
    out: dict[str, F64] = {}

    # jaw: the lower face (below the mouth line, fading over the cheeks) rotates about a
    # pivot behind the face at ear level, and glides a little down and forward
    d = ch.lip_sign
    w_jaw = jaw_weight(p, ch.uv, d)
    pivot = surface(p, np.array([0.0]), np.array([0.15]))[0]
    pivot[2] -= 0.9 * p.depth
    ang = np.radians(6.5) * w_jaw
    rel = ch.mesh.positions.astype(np.float64) - pivot
    cos, sin = np.cos(ang), np.sin(ang)
    rot = np.stack([zero, rel[:, 1] * cos - rel[:, 2] * sin, rel[:, 1] * sin + rel[:, 2] * cos], 1)
    jaw = rot - np.stack([zero, rel[:, 1], rel[:, 2]], 1) + vec(zero, -0.45 * w_jaw, 0.35 * w_jaw)
    out["jawOpen"] = jaw
    out["jawLeft"] = vec(0.75 * w_jaw, zero, -0.1 * w_jaw)
    out["jawRight"] = vec(-0.75 * w_jaw, zero, -0.1 * w_jaw)

    lips = bump(u, v, 0.0, p.mouth_v, 1.15 * mw, 0.17)
    lower = d < 0
    upper_side = np.where(lower, 0.0, 1.0)
    out["mouthClose"] = (-0.85 * lips * lower)[:, None] * jaw + vec(
        zero, -0.12 * lips * upper_side, zero
    )

    for sgn, suffix in ((1.0, "_L"), (-1.0, "_R")):
        corner_v = float(mouth_line(p, mw))
        corner = bump(u, v, sgn * mw, corner_v, 0.3, 0.22)
        cheek = bump(u, v, sgn * 0.45, p.mouth_v + 0.3, 0.26, 0.2)
        out["mouthSmile" + suffix] = vec(
            sgn * 0.45 * corner, 0.55 * corner + 0.25 * cheek, -0.35 * corner + 0.3 * cheek
        )
        out["mouthFrown" + suffix] = vec(sgn * 0.12 * corner, -0.45 * corner, -0.05 * corner)
        puff = bump(u, v, sgn * 0.5, p.mouth_v + 0.1, 0.3, 0.28)
        out["cheekPuff" + suffix] = vec(sgn * 0.3 * puff, zero, 0.8 * puff)

    # pucker and funnel: the lips gather toward the middle and push forward
    toward = np.clip(u / mw, -1.3, 1.3)
    gather = smoothstep(1.6 * mw, 0.8 * mw, np.abs(u)) * kernel(((v - p.mouth_v) / 0.2) ** 2)
    wide_lips = bump(u, v, 0.0, p.mouth_v, 1.4 * mw, 0.22)
    out["mouthPucker"] = vec(
        -0.5 * toward * gather, -0.06 * np.sign(d) * wide_lips, 0.9 * wide_lips + 0.2 * gather
    )
    opening = np.tanh(d / 0.02) * kernel((u / (0.95 * mw)) ** 2)
    out["mouthFunnel"] = vec(
        -0.3 * toward * gather, 0.32 * opening * lips, 0.6 * wide_lips + 0.1 * gather
    )

    for sgn, suffix in ((1.0, "_L"), (-1.0, "_R")):
        out["eyeBlink" + suffix] = _blink(p, u, v, sgn, slide)
        inner = bump(u, v, sgn * 0.14, p.brow_v - 0.02, 0.26, 0.22)
        out["browInnerUp" + suffix] = slide(-sgn * 0.01 * inner, 0.065 * inner)
        brow = bump(u, v, sgn * 0.3, p.brow_v - 0.02, 0.34, 0.2)
        inner_w = brow * (1.0 - 0.5 * np.clip(np.abs(u) / 0.6, 0.0, 1.0))
        out["browDown" + suffix] = slide(-sgn * 0.03 * inner_w, -0.045 * brow) + vec(
            zero, zero, 0.1 * brow
        )

    deltas = np.stack([out[n] for n in BLENDSHAPES]).astype(np.float32)
    deltas[np.abs(deltas) < _DELTA_EPS] = 0.0
    return deltas


def _blink(p: FaceParams, u: F64, v: F64, sgn: float, slide: Callable[..., F64]) -> F64:
    """The upper lid slides down over the eye to just above the lower lid (which rises a
    little); the skin above follows with a falloff toward the brow."""
    t = (u - sgn * p.eye_u) / p.eye_w
    prof = np.clip(1.0 - t * t, 0.0, None)
    v_up = p.eye_v + p.eye_open_up * prof
    v_lo = p.eye_v - p.eye_open_lo * prof
    h = v_up - v_lo
    v_close = v_lo + 0.15 * h
    dv = np.zeros_like(v)
    below = (v < v_lo) & (v > v_lo - 0.07)
    dv[below] = (0.15 * h * (1.0 - smoothstep(0.0, 1.0, (v_lo - v) / 0.07)))[below]
    band = (v >= v_lo) & (v <= v_up)
    dv[band] = (v_close + (v - v_lo) * 0.05 - v)[band]
    above = v > v_up
    fall = 1.0 - smoothstep(0.0, 1.0, (v - v_up) / 0.13)
    dv[above] = (-0.8 * h * fall)[above]
    dv[prof == 0.0] = 0.0
    lid = np.where(v >= v_lo, prof * np.where(above, fall, 1.0), 0.0)
    off = slide(np.zeros_like(u), dv, True)
    off[:, 2] += 0.12 * lid * p.s_w
    return off
