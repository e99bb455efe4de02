"""The demo animations, scripted: blinks, talking syllables and held expressions as weight
curves over the blendshapes ("source" for A, "target" for B, "test" held out)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.mesh import Animation
from .fields import F64, smoothstep
from .params import BLENDSHAPES, FPS


def _bump_curve(t: F64, start: float, dur: float, amp: float) -> F64:
    """A smooth hump (sin²) from `start` lasting `dur`."""
    x = np.clip((t - start) / dur, 0.0, 1.0)
    return amp * np.sin(np.pi * x) ** 2


def _hold_curve(
    t: F64, start: float, attack: float, hold: float, release: float, amp: float
) -> F64:
    up = smoothstep(start, start + attack, t)
    down = 1.0 - smoothstep(start + attack + hold, start + attack + hold + release, t)
    return amp * up * down


@dataclass
class _Script:
    t: F64
    curves: dict[str, F64]

    def add(self, name: str, values: F64) -> None:
        self.curves[name] = self.curves.get(name, np.zeros_like(self.t)) + values


def _blinks(s: _Script, rng: np.random.Generator, times: list[float]) -> None:
    for t0 in times:
        t0 += float(rng.uniform(-0.1, 0.1))
        dur = float(rng.uniform(0.22, 0.3))
        amp = float(rng.uniform(0.9, 1.0))
        lag = float(rng.uniform(0.0, 0.02))
        s.add("eyeBlink_L", _bump_curve(s.t, t0, dur, amp))
        s.add("eyeBlink_R", _bump_curve(s.t, t0 + lag, dur, amp * float(rng.uniform(0.95, 1.0))))


def _talk(s: _Script, rng: np.random.Generator, start: float, end: float) -> None:
    """Syllables: jaw humps, some rounded (pucker/funnel) and some closed (mouthClose)."""
    t0 = start
    while t0 < end - 0.15:
        dur = float(rng.uniform(0.16, 0.3))
        amp = float(rng.uniform(0.15, 0.55))
        s.add("jawOpen", _bump_curve(s.t, t0, dur, amp))
        kind = rng.uniform()
        if kind < 0.2:
            s.add("mouthFunnel", _bump_curve(s.t, t0, dur, float(rng.uniform(0.3, 0.6))))
        elif kind < 0.32:
            s.add("mouthPucker", _bump_curve(s.t, t0, dur, float(rng.uniform(0.3, 0.6))))
        elif kind < 0.45:
            s.add("mouthClose", _bump_curve(s.t, t0 + 0.3 * dur, 0.5 * dur, 0.6 * amp))
        if rng.uniform() < 0.15:
            side = "jawLeft" if rng.uniform() < 0.5 else "jawRight"
            s.add(side, _bump_curve(s.t, t0, dur, float(rng.uniform(0.1, 0.3))))
        t0 += dur * float(rng.uniform(0.75, 0.95))


def performance(kind: str) -> Animation:
    """The demo animations: "source" (A, 6 s), "target" (B, 4.5 s), "test" (A, 3 s)."""
    seconds, seed = {"source": (6.0, 11), "target": (4.5, 22), "test": (3.0, 33)}[kind]
    frames = int(round(seconds * FPS))
    t = np.arange(frames, dtype=np.float64) / FPS
    rng = np.random.default_rng(seed)
    s = _Script(t, {})
    if kind == "source":  # talking, a smile, a brow raise, a kiss, a scowl
        _blinks(s, rng, [0.4, 2.3, 4.1, 5.5])
        _talk(s, rng, 0.2, 2.0)
        s.add("mouthSmile_L", _hold_curve(t, 1.6, 0.5, 1.1, 0.6, 0.85))
        s.add("mouthSmile_R", _hold_curve(t, 1.65, 0.5, 1.0, 0.6, 0.75))
        s.add("browInnerUp_L", _hold_curve(t, 2.0, 0.3, 0.5, 0.4, 0.7))
        s.add("browInnerUp_R", _hold_curve(t, 2.0, 0.3, 0.5, 0.4, 0.65))
        s.add("mouthPucker", _hold_curve(t, 3.6, 0.3, 0.4, 0.35, 0.9))
        s.add("jawOpen", _hold_curve(t, 2.6, 0.25, 0.3, 0.4, 0.7))
        s.add("cheekPuff_L", _hold_curve(t, 4.2, 0.2, 0.2, 0.3, 0.4))
        s.add("cheekPuff_R", _hold_curve(t, 4.2, 0.2, 0.2, 0.3, 0.4))
        s.add("browDown_L", _hold_curve(t, 4.9, 0.3, 0.4, 0.3, 0.8))
        s.add("browDown_R", _hold_curve(t, 4.95, 0.3, 0.35, 0.3, 0.7))
        s.add("mouthFrown_L", _hold_curve(t, 4.9, 0.3, 0.4, 0.3, 0.6))
        s.add("mouthFrown_R", _hold_curve(t, 4.9, 0.3, 0.4, 0.3, 0.7))
        s.add("jawRight", _hold_curve(t, 5.0, 0.25, 0.2, 0.25, 0.4))
    elif kind == "target":  # surprise, anger, a puff, a grin, a little talking
        _blinks(s, rng, [0.2, 1.9, 3.6])
        s.add("browInnerUp_L", _hold_curve(t, 0.3, 0.25, 0.6, 0.4, 0.9))
        s.add("browInnerUp_R", _hold_curve(t, 0.3, 0.25, 0.6, 0.4, 0.9))
        s.add("jawOpen", _hold_curve(t, 0.35, 0.25, 0.5, 0.4, 0.8))
        s.add("browDown_L", _hold_curve(t, 1.5, 0.3, 0.6, 0.4, 0.8))
        s.add("browDown_R", _hold_curve(t, 1.5, 0.3, 0.6, 0.4, 0.75))
        s.add("mouthFrown_L", _hold_curve(t, 1.5, 0.3, 0.6, 0.4, 0.7))
        s.add("mouthFrown_R", _hold_curve(t, 1.55, 0.3, 0.6, 0.4, 0.6))
        s.add("cheekPuff_L", _hold_curve(t, 2.4, 0.25, 0.4, 0.3, 0.8))
        s.add("cheekPuff_R", _hold_curve(t, 2.4, 0.25, 0.4, 0.3, 0.7))
        s.add("mouthSmile_L", _hold_curve(t, 3.2, 0.4, 0.5, 0.4, 0.9))
        s.add("mouthSmile_R", _hold_curve(t, 3.2, 0.4, 0.5, 0.4, 0.9))
        _talk(s, rng, 3.3, 4.4)
    else:  # held-out: talking while smiling, a blink, the jaw to the side, a funnel
        _blinks(s, rng, [1.2])
        _talk(s, rng, 0.1, 1.6)
        s.add("mouthSmile_L", _hold_curve(t, 0.5, 0.4, 0.8, 0.4, 0.6))
        s.add("mouthSmile_R", _hold_curve(t, 0.5, 0.4, 0.8, 0.4, 0.7))
        s.add("jawLeft", _hold_curve(t, 1.8, 0.3, 0.2, 0.3, 0.6))
        s.add("mouthFunnel", _hold_curve(t, 2.1, 0.25, 0.3, 0.3, 0.8))
        s.add("browDown_L", _hold_curve(t, 2.0, 0.3, 0.3, 0.3, 0.5))
        s.add("browDown_R", _hold_curve(t, 2.0, 0.3, 0.3, 0.3, 0.5))
    weights = np.zeros((frames, len(BLENDSHAPES)), np.float64)
    for name, values in s.curves.items():
        weights[:, BLENDSHAPES.index(name)] = values
    weights = np.clip(weights, 0.0, 1.0)
    weights[weights < 1e-4] = 0.0
    return Animation(
        name=f"demo_{kind}",
        fps=FPS,
        curve_names=list(BLENDSHAPES),
        weights=weights.astype(np.float32),
    )
