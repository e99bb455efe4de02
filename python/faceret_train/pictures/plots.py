"""Figures: the training loss curve, and source / ground truth / prediction / error frames."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.atomic import write_bytes_atomic


def _figure_bytes(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def loss_curve_png(path: Path, log: list[dict[str, float]], title: str = "training") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    it = np.array([r["iteration"] for r in log])

    def series(key: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        v = np.array([r.get(key, math.nan) for r in log], np.float64)
        ok = np.isfinite(v) & (v > 0)
        return it[ok], v[ok]

    ax = axes[0]
    for key in ("loss_g", "rec", "cyc", "test_rec_a", "test_rec_b"):
        x, y = series(key)
        if x.size:
            ax.plot(x, y, label=key, marker="o" if key.startswith("test") else None, ms=3)
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_title(f"{title}: generator (standardised MSE)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1]
    for key in ("adv_g", "loss_d"):
        x, y = series(key)
        if x.size:
            ax.plot(x, y, label=key)
    ax.set_xlabel("iteration")
    ax.set_title("adversarial (least squares)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    write_bytes_atomic(path, _figure_bytes(fig))


def _shade(positions: NDArray[np.float32], triangles: NDArray[np.int64]) -> NDArray[np.float64]:
    p = positions.astype(np.float64)
    n = np.cross(p[triangles[:, 1]] - p[triangles[:, 0]], p[triangles[:, 2]] - p[triangles[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    light = np.array([0.3, 0.4, 1.0])
    light /= np.linalg.norm(light)
    return np.clip(np.abs(n @ light), 0.0, 1.0)


def _draw(
    ax: Any,
    positions: NDArray[np.float32],
    triangles: NDArray[np.int64],
    values: NDArray[np.float64] | None = None,
    vmax: float = 1.0,
) -> None:
    """Front view (x right, y up, looking along −z), triangles painted back to front."""
    from matplotlib.collections import PolyCollection

    p = positions
    depth = p[triangles, 2].mean(axis=1)
    order = np.argsort(depth)
    tri = triangles[order]
    polys = p[tri][:, :, :2]
    if values is None:
        g = 0.25 + 0.7 * _shade(p, tri)
        colours = np.stack([g * 0.95, g * 0.85, g * 0.78, np.ones_like(g)], axis=1)
    else:
        import matplotlib

        cmap = matplotlib.colormaps["inferno"]
        v = values[tri].mean(axis=1) / max(vmax, 1e-12)
        colours = cmap(np.clip(v, 0.0, 1.0))
    # edges in the face colour close the hairline gaps between neighbouring triangles
    ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors=colours, linewidths=0.3))
    ax.set_xlim(p[:, 0].min(), p[:, 0].max())
    ax.set_ylim(p[:, 1].min(), p[:, 1].max())
    ax.set_aspect("equal")
    ax.axis("off")


def retarget_figure_png(
    path: Path,
    frames: list[int],
    source: NDArray[np.float32],
    source_tris: NDArray[np.int64],
    truth: NDArray[np.float32],
    prediction: NDArray[np.float32],
    target_tris: NDArray[np.int64],
    unit_scale: float,
    title: str = "",
) -> None:
    """Rows: frames; columns: source, ground truth, prediction, error heatmap (mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    err = np.linalg.norm(prediction - truth, axis=2) * unit_scale  # (F, V) mm
    vmax = float(np.percentile(err[frames], 99)) if frames else 1.0
    fig, axes = plt.subplots(len(frames), 4, figsize=(12, 3.2 * len(frames)), squeeze=False)
    for r, f in enumerate(frames):
        _draw(axes[r, 0], source[f], source_tris)
        _draw(axes[r, 1], truth[f], target_tris)
        _draw(axes[r, 2], prediction[f], target_tris)
        _draw(axes[r, 3], truth[f], target_tris, err[f].astype(np.float64), vmax)
        axes[r, 0].set_title(f"frame {f}: source", fontsize=9)
        axes[r, 1].set_title("ground truth", fontsize=9)
        axes[r, 2].set_title("prediction", fontsize=9)
        axes[r, 3].set_title(f"error: mean {err[f].mean():.2f} mm", fontsize=9)
    sm = plt.cm.ScalarMappable(cmap="inferno", norm=plt.Normalize(0, vmax))
    fig.colorbar(sm, ax=axes[:, 3].tolist(), shrink=0.6, label="error (mm)")
    if title:
        fig.suptitle(title)
    write_bytes_atomic(path, _figure_bytes(fig))
