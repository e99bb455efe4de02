"""The demo characters' 68 ibug landmarks: placed in canonical coordinates, snapped to
distinct vertices (inner-lip points to their own lip)."""

from __future__ import annotations

import numpy as np

from .fields import F64, mouth_line
from .geometry import DemoCharacter
from .params import FaceParams


def landmark_targets(p: FaceParams) -> tuple[F64, list[int]]:
    """(68, 2) canonical ibug positions, and the side each inner-lip point must snap to."""
    pts: list[tuple[float, float]] = []
    # 0-16 jaw line, from the subject's right (-X) at eye level, under the chin, to the left
    for k in range(17):
        phi = np.radians(174.0 + 12.0 * k)
        pts.append((0.965 * float(np.cos(phi)), 0.965 * float(np.sin(phi))))
    # 17-21 right brow (outer → inner), 22-26 left brow (inner → outer)
    brow_u = np.linspace(0.64, 0.13, 5)
    for bu in brow_u:
        pts.append((-bu, p.brow_v + 0.015 - 0.05 * bu**2 + 0.03 * np.sin(np.pi * bu / 0.7)))
    for bu in brow_u[::-1]:
        pts.append((bu, p.brow_v + 0.015 - 0.05 * bu**2 + 0.03 * np.sin(np.pi * bu / 0.7)))
    # 27-30 nose bridge down to the tip, 31-35 under the nose (right → left)
    for t in np.linspace(0.0, 1.0, 4):
        pts.append((0.0, (1 - t) * (p.eye_v + 0.02) + t * (p.nose_tip_v + 0.01)))
    for k in range(5):
        pts.append(((k - 2) * 0.055 * p.nose_width, p.nose_tip_v - 0.07 + 0.02 * abs(k - 2) / 2))
    # 36-41 right eye: outer corner, upper lid ×2, inner corner, lower lid ×2; 42-47 left eye
    # from its inner corner
    for sgn in (-1.0, 1.0):
        ring = [(-1.0, 0.0), (-0.4, 1.0), (0.4, 1.0), (1.0, 0.0), (0.4, -1.0), (-0.4, -1.0)]
        # the right eye starts at its outer corner, the left at its inner one: both at -X
        for t, lid in ring:
            eu = sgn * p.eye_u + t * 0.97 * p.eye_w
            prof = 1.0 - t * t
            ev = p.eye_v + (p.eye_open_up if lid > 0 else p.eye_open_lo) * prof * lid
            pts.append((eu, ev))
    # 48-59 outer lip from the right corner over the upper lip and back under the lower lip
    mw = p.mouth_w
    upper = [(-1.04, 0.0), (-0.62, 0.06), (-0.27, 0.08), (0.0, 0.07), (0.27, 0.08), (0.62, 0.06)]
    lower = [(1.04, 0.0), (0.6, -0.075), (0.28, -0.1), (0.0, -0.105), (-0.28, -0.1), (-0.6, -0.075)]
    for t, dv in upper + lower:
        pts.append((t * mw, float(mouth_line(p, t * mw)) + dv))
    # 60-67 inner lip: right corner, upper ×3, left corner, lower ×3 (left → right)
    sides = [0] * 60
    for t, s in [
        (-0.88, 0),
        (-0.45, 1),
        (0.0, 1),
        (0.45, 1),
        (0.88, 0),
        (0.45, -1),
        (0.0, -1),
        (-0.45, -1),
    ]:
        pts.append((t * mw, float(mouth_line(p, t * mw))))
        sides.append(s)
    return np.asarray(pts, np.float64), sides


def snap_landmarks(ch: DemoCharacter) -> list[int]:
    """Each ibug point snaps (in order) to the nearest vertex not already taken, measured in
    the character's own cm over the canonical face; inner-lip points keep to their lip."""
    p = ch.params
    targets, sides = landmark_targets(p)
    scale = np.array([p.half_width, p.half_height])
    taken: set[int] = set()
    out: list[int] = []
    for q, s in zip(targets, sides, strict=True):
        d2 = np.sum(((ch.uv - q) * scale) ** 2, axis=1)
        if s > 0:
            d2[ch.lip_sign < 0] = np.inf
        elif s < 0:
            d2[ch.lip_sign > 0] = np.inf
        for i in np.argsort(d2, kind="stable").tolist():
            if i not in taken:
                taken.add(i)
                out.append(int(i))
                break
    return out
