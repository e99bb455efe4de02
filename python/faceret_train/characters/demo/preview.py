"""A picture of the demo pair: both characters in a few poses, flat-shaded, landmarks dotted
(matplotlib imported only when drawn)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .build import build_character
from .fields import F64, mouth_line
from .geometry import DemoCharacter
from .params import BLENDSHAPES, SOURCE, TARGET

PREVIEW_POSES: list[tuple[str, dict[str, float], float]] = [
    ("neutral", {}, 0.0),
    ("jawOpen + smile", {"jawOpen": 1.0, "mouthSmile_L": 1.0, "mouthSmile_R": 1.0}, 0.0),
    (
        "blink L, brows up, pucker",
        {"eyeBlink_L": 1.0, "browInnerUp_L": 1.0, "browInnerUp_R": 1.0, "mouthPucker": 1.0},
        0.0,
    ),
    ("jawOpen + smile, 3/4", {"jawOpen": 1.0, "mouthSmile_L": 1.0, "mouthSmile_R": 1.0}, 40.0),
    ("jawOpen, profile", {"jawOpen": 1.0}, 90.0),
    ("neutral, profile", {}, 90.0),
]


def _region_colours(ch: DemoCharacter) -> F64:
    """Per-triangle preview colours from the rest canonical coordinates: eyes, iris, lips."""
    p = ch.params
    c = ch.uv[ch.mesh.triangles].mean(axis=1)
    u, v = c[:, 0], c[:, 1]
    col = np.tile(np.array([0.93, 0.74, 0.62]), (len(u), 1))
    mw = p.mouth_w
    t = np.clip(np.abs(u) / (1.04 * mw), 0.0, 1.0)
    m = mouth_line(p, u)
    lip = (
        (np.abs(u) < 1.04 * mw)
        & (v < m + 0.08 * np.sqrt(1 - t * t))
        & (v > m - 0.105 * np.sqrt(1 - t * t))
    )
    col[lip] = [0.78, 0.42, 0.42]
    for sgn in (-1.0, 1.0):
        te = (u - sgn * p.eye_u) / p.eye_w
        prof = 1.0 - te * te
        eye = (
            (prof > 0) & (v < p.eye_v + p.eye_open_up * prof) & (v > p.eye_v - p.eye_open_lo * prof)
        )
        col[eye] = [0.95, 0.95, 0.92]
        col[eye & (np.abs(te) < 0.35)] = [0.3, 0.2, 0.12]
    return col


def pose_weights(pose: dict[str, float]) -> NDArray[np.float32]:
    w = np.zeros(len(BLENDSHAPES), np.float32)
    for name, value in pose.items():
        w[BLENDSHAPES.index(name)] = value
    return w


def render_preview(png: Path, characters: list[DemoCharacter] | None = None) -> None:
    """Flat-shaded orthographic renders of both characters in a few poses, landmarks dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    chars = characters or [build_character(SOURCE), build_character(TARGET)]
    fig, axes = plt.subplots(
        len(chars), len(PREVIEW_POSES), figsize=(3.2 * len(PREVIEW_POSES), 4.4 * len(chars))
    )
    light = np.array([-0.35, 0.45, 1.0])
    light /= np.linalg.norm(light)
    for row, ch in enumerate(chars):
        for col, (title, pose, yaw) in enumerate(PREVIEW_POSES):
            ax = axes[row, col]
            pos = ch.mesh.blend(pose_weights(pose)).astype(np.float64)
            c, s_ = np.cos(np.radians(yaw)), np.sin(np.radians(yaw))
            view = pos @ np.array([[c, 0.0, -s_], [0.0, 1.0, 0.0], [s_, 0.0, c]])
            tri = ch.mesh.triangles
            p0, p1, p2 = view[tri[:, 0]], view[tri[:, 1]], view[tri[:, 2]]
            n = np.cross(p1 - p0, p2 - p0)
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
            shade = np.clip(n @ light, 0.0, 1.0) * 0.75 + 0.25
            front = n[:, 2] > 0
            order = np.argsort((p0[:, 2] + p1[:, 2] + p2[:, 2])[front], kind="stable")
            back = np.array([0.35, 0.12, 0.12])
            colors = np.where(front[:, None], _region_colours(ch), back) * shade[:, None]
            polys = view[tri][:, :, :2]
            idx = np.concatenate([np.flatnonzero(~front), np.flatnonzero(front)[order]])
            ax.add_collection(
                PolyCollection(
                    polys[idx], facecolors=colors[idx], edgecolors="none", antialiased=False
                )
            )
            lm = view[ch.landmarks]
            if yaw > 60:
                lm = lm[:0]
            ax.scatter(lm[:, 0], lm[:, 1], s=5, c="tab:blue", zorder=3)
            ax.set_facecolor((0.12, 0.12, 0.14))
            ax.set_aspect("equal")
            ax.set_xlim(view[:, 0].min() - 0.5, view[:, 0].max() + 0.5)
            ax.set_ylim(view[:, 1].min() - 0.5, view[:, 1].max() + 0.5)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{ch.params.name}: {title}", fontsize=9)
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=90)
    plt.close(fig)
