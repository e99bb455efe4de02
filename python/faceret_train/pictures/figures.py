"""Pictures people would rather see than read: landmarks on a face."""

from __future__ import annotations

from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.atomic import write_bytes_atomic
from ..core.landmarks import IBUG_COUNT, LANDMARK_NAMES
from ..core.mesh import Mesh
from ..core.tables import assign_regions


def _pyplot() -> Any:
    """matplotlib's pyplot on the file backend, imported when a picture is drawn (2 s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def shaded_front_view(
    ax: Any,
    positions: NDArray[np.float32],
    triangles: NDArray[np.int64],
    colors: NDArray[np.float64] | None = None,
) -> None:
    """Orthographic front view (+Z toward the viewer), painter-sorted, Lambert-shaded."""
    from matplotlib.collections import PolyCollection

    p = positions.astype(np.float64)
    tri = p[triangles]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
    light = np.array([0.3, 0.4, 1.0]) / np.linalg.norm([0.3, 0.4, 1.0])
    shade = np.clip(np.abs(n @ light), 0.15, 1.0)
    base = np.ones((len(triangles), 3)) * 0.85 if colors is None else colors
    face_colors = base * shade[:, None]
    order = np.argsort(tri[:, :, 2].mean(1))
    polys = PolyCollection(tri[order][:, :, :2], facecolors=face_colors[order], edgecolors="none")
    ax.add_collection(polys)
    ax.set_xlim(p[:, 0].min(), p[:, 0].max())
    ax.set_ylim(p[:, 1].min(), p[:, 1].max())
    ax.set_aspect("equal")
    ax.axis("off")


def landmark_figure(
    positions: NDArray[np.float32],
    triangles: NDArray[np.int64],
    landmarks88: NDArray[np.int64],
    out: Path,
    title: str,
) -> None:
    """Left: the 68 ibug (blue) and 20 derived (red) landmarks, numbered. Right: their regions."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(16, 10))
    shaded_front_view(axes[0], positions, triangles)
    pts = positions[landmarks88]
    axes[0].scatter(pts[:IBUG_COUNT, 0], pts[:IBUG_COUNT, 1], s=14, c="tab:blue", zorder=3)
    axes[0].scatter(pts[IBUG_COUNT:, 0], pts[IBUG_COUNT:, 1], s=22, c="tab:red", zorder=3)
    for k, (x, y) in enumerate(pts[:, :2]):
        label = str(k) if k < IBUG_COUNT else f"{k} {LANDMARK_NAMES[k]}"
        axes[0].annotate(
            label,
            (x, y),
            fontsize=6 if k < IBUG_COUNT else 7,
            zorder=4,
            color="navy" if k < IBUG_COUNT else "darkred",
            xytext=(2, 2),
            textcoords="offset points",
        )
    axes[0].set_title(f"{title}: 68 ibug (blue) + 20 derived (red) landmarks")
    edges = Mesh(positions=positions, triangles=triangles).edges()
    region = assign_regions(positions, edges, landmarks88)
    palette = plt.get_cmap("tab20")(np.arange(20))[:, :3]
    colors = palette[(region * 7) % 20][triangles[:, 0]]
    shaded_front_view(axes[1], positions, triangles, colors)
    axes[1].scatter(pts[:, 0], pts[:, 1], s=8, c="k", zorder=3)
    axes[1].set_title("landmark regions (each vertex → nearest landmark)")
    fig.tight_layout()
    save_png(fig, out, dpi=110)


def save_png(fig: Any, out: Path, dpi: int) -> None:
    """Saves a palette PNG (a third of the RGBA size for these flat-shaded renders)."""
    from PIL import Image

    buffer = BytesIO()
    fig.savefig(buffer, dpi=dpi, format="png")
    _pyplot().close(fig)
    image = Image.open(BytesIO(buffer.getvalue())).convert("RGB").quantize(256)
    packed = BytesIO()
    image.save(packed, format="png", optimize=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out, packed.getvalue())
