"""Stylisation: smooth space warps with named presets, anchored at a face's ibug-68 landmarks.

A warp W moves every point of space, so it applies to a rest shape and to each of its
expressions alike: the new rest is W(rest) and the new morph target m is
W(rest + delta_m) − W(rest), so the expressions follow the warped geometry. Rims that touch at
rest (the mouth and eye slits) still touch after the warp: W is one continuous map.

Presets (the amount is a dimensionless strength; the default in `PRESETS`):

- `wide-mouth`: scale x about the mouth centre (between the corners 48 and 54) by up to 1 + a,
  under a Gaussian bump the size of the mouth: the mouth corners move apart.
- `big-eyes`: scale x and y about each eye's centre (mean of 36..41 and 42..47) by up to 1 + a,
  under a Gaussian bump a little larger than the eye.
- `long-chin`: move points below the lower lip (57) down, ramping smoothly from 0 at the lip to
  a · (lip-to-chin height) at the chin (8) and below, fading out sideways from the midline.

Each warp's Jacobian stays positive for the default amounts (checked by `min_jacobian`), so the
warp folds nothing.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..core.errors import FaceretError

PRESETS: dict[str, float] = {"wide-mouth": 0.25, "big-eyes": 0.2, "long-chin": 0.25}
MAX_AMOUNT = 0.6

Warp = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def parse_presets(
    text: str, defaults: dict[str, float], option: str, max_amount: float
) -> list[tuple[str, float]]:
    """`a,b=0.3` → [("a", defaults["a"]), ("b", 0.3)]: preset names with optional amounts in
    [0, max_amount]; `option` names the command-line flag in errors."""
    out: list[tuple[str, float]] = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        name, sep, amount_text = item.partition("=")
        name = name.strip()
        if name not in defaults:
            raise FaceretError(
                f"{option}: unknown preset '{name}' (known: {', '.join(sorted(defaults))})"
            )
        amount = defaults[name]
        if sep:
            try:
                amount = float(amount_text)
            except ValueError:
                raise FaceretError(f"{option}: '{item}': the amount is not a number") from None
        if not (np.isfinite(amount) and 0.0 <= amount <= max_amount):
            raise FaceretError(f"{option}: '{item}': the amount must be between 0 and {max_amount}")
        out.append((name, amount))
    return out


def parse_stylise(text: str) -> list[tuple[str, float]]:
    """`wide-mouth,big-eyes=0.3` → [("wide-mouth", 0.25), ("big-eyes", 0.3)]."""
    return parse_presets(text, PRESETS, "--stylise", MAX_AMOUNT)


def _bump(
    points: NDArray[np.float64], centre: NDArray[np.float64], radii: NDArray[np.float64]
) -> NDArray[np.float64]:
    """exp(−½ Σ ((x − c) / r)²), an anisotropic Gaussian."""
    u = (points - centre) / radii
    return np.exp(-0.5 * np.sum(u * u, axis=-1))


def _smootherstep(t: NDArray[np.float64]) -> NDArray[np.float64]:
    t = np.clip(t, 0.0, 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def preset_warp(name: str, amount: float, landmarks: NDArray[np.float64]) -> Warp:
    """The warp of preset `name` at strength `amount`, anchored at the 68 landmark positions."""
    lm = np.asarray(landmarks, np.float64)
    if lm.shape != (68, 3):
        raise FaceretError(f"stylise: expected 68 landmark positions, got {lm.shape}")
    a = float(amount)
    if name == "wide-mouth":
        centre = 0.5 * (lm[48] + lm[54])
        half = 0.5 * float(np.linalg.norm(lm[54] - lm[48]))
        radii = half * np.array([1.6, 0.75, 1.2])

        def wide_mouth(p: NDArray[np.float64]) -> NDArray[np.float64]:
            out = p.copy()
            out[..., 0] += a * (p[..., 0] - centre[0]) * _bump(p, centre, radii)
            return out

        return wide_mouth
    if name == "big-eyes":
        eyes = [lm[36:42].mean(axis=0), lm[42:48].mean(axis=0)]
        widths = [
            0.5 * float(np.linalg.norm(lm[39] - lm[36])),
            0.5 * float(np.linalg.norm(lm[45] - lm[42])),
        ]

        def big_eyes(p: NDArray[np.float64]) -> NDArray[np.float64]:
            out = p.copy()
            for centre, half in zip(eyes, widths, strict=True):
                phi = _bump(p, centre, np.full(3, 1.6 * half))
                out[..., :2] += a * (p[..., :2] - centre[:2]) * phi[..., None]
            return out

        return big_eyes
    if name == "long-chin":
        lip = float(lm[57, 1])
        height = lip - float(lm[8, 1])
        if height <= 0:
            raise FaceretError("stylise long-chin: the chin (8) is not below the lower lip (57)")
        midline = float(lm[8, 0])
        sigma = 0.25 * float(np.linalg.norm(lm[12] - lm[4]))

        def long_chin(p: NDArray[np.float64]) -> NDArray[np.float64]:
            out = p.copy()
            ramp = _smootherstep((lip - p[..., 1]) / height)
            side = np.exp(-0.5 * ((p[..., 0] - midline) / sigma) ** 2)
            out[..., 1] -= a * height * ramp * side
            return out

        return long_chin
    raise FaceretError(f"stylise: unknown preset '{name}' (known: {', '.join(sorted(PRESETS))})")


def apply_warp(
    warp: Warp, rest: NDArray[np.float64], deltas: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(W(rest), W(rest + deltas) − W(rest)); vertices a target leaves still stay exactly still."""
    new_rest = warp(rest)
    new_deltas = np.empty_like(deltas)
    for m in range(deltas.shape[0]):
        d = warp(rest + deltas[m]) - new_rest
        d[~np.any(deltas[m] != 0, axis=1)] = 0.0
        new_deltas[m] = d
    return new_rest, new_deltas


def stylise(
    rest: NDArray[np.floating],
    deltas: NDArray[np.floating],
    landmarks: NDArray[np.integer],
    presets: list[tuple[str, float]],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Apply the presets in order, each anchored at the landmarks of the shape so far."""
    r = np.asarray(rest, np.float64)
    d = np.asarray(deltas, np.float64)
    lm = np.asarray(landmarks, np.int64)
    for name, amount in presets:
        r, d = apply_warp(preset_warp(name, amount, r[lm]), r, d)
    return r, d


def min_jacobian(warp: Warp, points: NDArray[np.floating], step: float = 1e-4) -> float:
    """The smallest Jacobian determinant of `warp` over `points` (central differences)."""
    p = np.asarray(points, np.float64)
    jac = np.empty(p.shape[:-1] + (3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        jac[..., :, k] = (warp(p + e) - warp(p - e)) / (2.0 * step)
    return float(np.linalg.det(jac).min())


__all__ = [
    "PRESETS",
    "apply_warp",
    "min_jacobian",
    "parse_presets",
    "parse_stylise",
    "preset_warp",
    "stylise",
]
