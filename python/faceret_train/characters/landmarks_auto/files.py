"""What a placement writes: the landmark file, its picture (front and side with the 68), and
`fit`'s landmarks placed for you."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from ...core.errors import FaceretError
from ...core.load import load_mesh
from ...core.mesh import Mesh
from ...pictures.figures import save_png, shaded_front_view
from .geometry import F64, I64
from .place import Placement, landmark_file, place_landmarks


def landmark_picture(
    positions: F64,
    triangles: I64,
    indices: I64,
    out: str | Path,
    title: str,
    truth: I64 | None = None,
) -> None:
    """Front view with the 68 numbered landmarks and a side view (from the subject's right),
    positions in faceret's axes; `truth` adds the true landmarks (green) and the error lines."""
    import matplotlib.pyplot as plt

    p = np.asarray(positions, np.float64)
    side = np.stack([-p[:, 2], p[:, 1], -p[:, 0]], axis=1)  # turned: the right cheek faces us
    fig, axes = plt.subplots(1, 2, figsize=(15, 9), gridspec_kw={"width_ratios": [1.25, 1]})
    for ax, view in zip(axes, (p, side), strict=True):
        tri = np.asarray(triangles, np.int64)
        shaded_front_view(ax, view.astype(np.float32), tri)
        pts = view[indices]
        if truth is not None:
            true = view[truth]
            for a, b in zip(pts, true, strict=True):
                ax.plot([a[0], b[0]], [a[1], b[1]], color="tab:red", lw=0.8, zorder=3)
            ax.scatter(true[:, 0], true[:, 1], s=10, c="tab:green", zorder=4)
        ax.scatter(pts[:, 0], pts[:, 1], s=12, c="tab:blue", zorder=5)
    for k, (x, y) in enumerate(p[indices][:, :2]):
        axes[0].annotate(
            str(k), (x, y), fontsize=6, color="navy", xytext=(2, 2), textcoords="offset points"
        )
    axes[0].set_title(title)
    axes[1].set_title("side (subject's right)")
    fig.tight_layout()
    save_png(fig, Path(out), dpi=80)


def picture_path_for(landmarks_out: Path) -> Path:
    return landmarks_out.with_suffix(".png")


def write_placement(
    mesh: Mesh,
    placement: Placement,
    out: Path,
    picture: Path | None,
    inputs: list[Path],
    title: str,
) -> None:
    """The landmark file (and picture) of a placement, atomically, never over an input."""
    resolved = {Path(p).resolve() for p in inputs}
    for written in (out, picture):
        if written is not None and written.resolve() in resolved:
            raise FaceretError(f"{written}: refusing to write over an input")
    landmark_file(placement).save(out)
    if picture is not None:
        landmark_picture(
            mesh.positions.astype(np.float64) @ placement.rotation.T,
            mesh.triangles,
            placement.indices,
            picture,
            title,
        )


def landmarks_for_fit(
    side: str, mesh_path: Path, out_dir: Path, part: str | None, inputs: list[Path]
) -> Path:
    """`fit` without `--SIDE-landmarks`: place them, write OUT/auto_SIDE_landmarks.json and its
    picture, say so; returns the landmark file's path."""
    mesh = load_mesh(mesh_path)
    out = out_dir / f"auto_{side}_landmarks.json"
    picture = picture_path_for(out)
    t0 = time.perf_counter()
    try:
        placement = place_landmarks(mesh, part=part)
    except FaceretError as e:
        if str(e).startswith(f"{mesh_path}:"):
            raise
        raise FaceretError(f"{mesh_path}: {e}") from None
    if placement.orientation_note:
        print(f"{side}: {placement.orientation_note}")
    write_placement(mesh, placement, out, picture, inputs, f"{mesh_path.name}: 68 landmarks")
    print(
        f"{side}: no --{side}-landmarks given: placed the 68 landmarks on {mesh_path} in "
        f"{time.perf_counter() - t0:.1f} s ({placement.summary()}); wrote {out} and {picture} "
        f"(check or correct them: faceret view ANIM --edit-landmarks {side} "
        f"--{side}-landmarks {out})"
    )
    if placement.poor:
        print(
            f"warning: the {side} landmarks may be wrong; check {picture} and pass "
            f"--{side}-landmarks with corrected ones",
            file=sys.stderr,
        )
    return out
