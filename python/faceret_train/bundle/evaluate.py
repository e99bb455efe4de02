"""Evaluation of a bundle against ground truth, beside the classical baselines.

Ground truth: the source animation's weights played on the target rig (the same blendshape
names on both characters make that a true pair), or an explicit `--target-gt` animation of
the target. The model runs through onnxruntime on the bundle's model.onnx, fed with tables
computed from the bundle's own rest meshes and landmark files (as the engine does).

Metrics, per method, in millimetres (the target's unit: `--units`, else the bundle's
"units", else read off the target face's size — `core/units.py`; never assumed), over the vertices
of every frame:

- `mean_mm`: mean vertex error |prediction − truth|;
- `relative`: mean_mm / the mean motion (mean |truth − rest| over the same vertices and
  frames), so zero motion scores exactly 1.0;
- `p95_mm`: 95th percentile of the vertex errors;
- `regions`: mean_mm and relative on the vertices of the target's landmark regions (each
  vertex belongs to its nearest landmark, the pooling assignment) of a landmark group:
  mouth = ibug 48–67 (outer and inner lips), eyes = ibug 36–47 (both eye contours),
  brows = ibug 17–26 (both brows);
- `moving`: mean_mm and relative on the target vertices that move (peak ground-truth motion at
  least 10% of the largest vertex's), so that a large still area (a neck, the back of a head)
  does not dilute the scores;
- `max_motion_mm`: the largest displacement of any vertex in any frame of the prediction (a
  decoder that explodes shows here first);
- `jitter_ratio` (all frames): the prediction's mean frame-to-frame acceleration over the
  truth's (1.0: as smooth as the truth).

The per-shape table (`per_shape`, when both rigs have morph targets): each ARKit shape alone at
1.0 on A, its ground truth the same shape at 1.0 on B (names bound as for Live Link Face
curves), every method's relative error and largest vertex displacement.

Each table is given for all frames and for the top half by deformation (the frames whose mean
ground-truth motion is at least the median).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.errors import FaceretError
from ..core.mesh import Mesh
from ..core.names import ARKIT_NAMES, rig_weights
from ..core.units import MM_PER_UNIT, check_units, face_height, infer_units
from ..data import Character, frames_of_part, rig_of
from ..methods.baselines import BASELINES
from ..pictures.plots import retarget_figure_png
from .format import MANIFEST
from .read import Bundle, OrtRetargeter, load_bundle

UNIT_SCALE = MM_PER_UNIT
MOVING_FRACTION = 0.1  # a vertex "moves" when its peak motion is ≥ this share of the largest
REGIONS: dict[str, list[int]] = {
    "mouth": list(range(48, 68)),
    "eyes": list(range(36, 48)),
    "brows": list(range(17, 27)),
}
REGION_TEXT = {"mouth": "ibug 48-67", "eyes": "ibug 36-47", "brows": "ibug 17-26"}
METHOD_ORDER = ["model", "zero_motion", "landmark_rbf", "nearest_point"]


def region_masks(target: Character) -> dict[str, NDArray[np.bool_]]:
    a = target.tables.assignment
    return {name: np.isin(a, np.asarray(lms)) for name, lms in REGIONS.items()}


def moving_vertices(truth: NDArray[np.float32], rest: NDArray[np.float32]) -> NDArray[np.bool_]:
    """The vertices whose peak motion is at least MOVING_FRACTION of the largest peak."""
    peak = np.linalg.norm(truth.astype(np.float64) - rest[None], axis=2).max(axis=0, initial=0)
    return peak >= MOVING_FRACTION * float(peak.max(initial=0.0))


def _ratio(e: float, motion: float) -> float:
    return e / motion if motion > 0 else float("nan")


def error_metrics(
    pred: NDArray[np.float32],
    truth: NDArray[np.float32],
    rest: NDArray[np.float32],
    scale: float,
    masks: dict[str, NDArray[np.bool_]],
    moving: NDArray[np.bool_] | None = None,
) -> dict[str, Any]:
    err = np.linalg.norm(pred.astype(np.float64) - truth, axis=2) * scale  # (F, V)
    motion = np.linalg.norm(truth.astype(np.float64) - rest[None], axis=2) * scale
    pred_motion = np.linalg.norm(pred.astype(np.float64) - rest[None], axis=2) * scale
    out: dict[str, Any] = {
        "mean_mm": float(err.mean()),
        "relative": _ratio(float(err.mean()), float(motion.mean())),
        "p95_mm": float(np.percentile(err, 95)),
        "max_motion_mm": float(pred_motion.max(initial=0.0)),
        "regions": {},
    }
    for name, m in masks.items():
        e, mo = float(err[:, m].mean()), float(motion[:, m].mean())
        out["regions"][name] = {"mean_mm": e, "relative": _ratio(e, mo)}
    if moving is not None and moving.any():
        e, mo = float(err[:, moving].mean()), float(motion[:, moving].mean())
        out["moving"] = {"mean_mm": e, "relative": _ratio(e, mo)}
    return out


def jitter_ratio(pred: NDArray[np.float32], truth: NDArray[np.float32]) -> float:
    """Mean second difference along the frames (acceleration) of the prediction over the
    truth's: 1.0 is as smooth as the truth, more is jitter the retargeting added."""
    if pred.shape[0] < 3:
        return float("nan")

    def acc(x: NDArray[np.float32]) -> float:
        x = x.astype(np.float64)
        return float(np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=2).mean())

    return _ratio(acc(pred), acc(truth))


def resolve_units(explicit: str | None, bundle: Bundle) -> tuple[str, str]:
    """(unit of B's mesh, where it came from): --units, the bundle's manifest, or B's face."""
    if explicit:
        return check_units(explicit), "--units"
    declared = bundle.manifest.get("units")
    if isinstance(declared, dict):
        declared = declared.get("b")
    if isinstance(declared, str) and declared in MM_PER_UNIT:
        return declared, "the bundle"
    if declared is not None:  # the manifest's own mistake, not a wrong --units
        raise FaceretError(
            f"{bundle.path / MANIFEST}: the 'units' of character 'b' is {declared!r}, not one "
            f"of {', '.join(MM_PER_UNIT)} (pass --units to override it)"
        )
    b = bundle.b
    height = face_height(b.mesh.positions, b.landmarks)
    return infer_units(b.mesh.positions, b.landmarks), f"the target's face ({height:.3g} tall)"


def per_shape_frames(
    a_rig: Mesh, b_rig: Mesh
) -> tuple[list[str], NDArray[np.float32], NDArray[np.float32]]:
    """(names, A frames, B frames): each ARKit shape both rigs have, alone at 1.0."""
    if not a_rig.morph_names or not b_rig.morph_names:
        return [], np.zeros((0, a_rig.vertex_count, 3), np.float32), np.zeros(0, np.float32)
    names, wa, wb = [], [], []
    for name in ARKIT_NAMES:
        try:
            a = rig_weights([name], np.ones((1, 1), np.float32), a_rig.morph_names)
            b = rig_weights([name], np.ones((1, 1), np.float32), b_rig.morph_names)
        except FaceretError:  # a rig without this shape
            continue
        names.append(name)
        wa.append(a[0])
        wb.append(b[0])
    if not names:
        return [], np.zeros((0, a_rig.vertex_count, 3), np.float32), np.zeros(0, np.float32)
    return (
        names,
        a_rig.blend(np.stack(wa)).astype(np.float32),
        b_rig.blend(np.stack(wb)).astype(np.float32),
    )


def per_shape_table(
    names: list[str],
    truth: NDArray[np.float32],
    preds: dict[str, NDArray[np.float32]],
    rest: NDArray[np.float32],
    scale: float,
) -> dict[str, Any]:
    """Per shape and method: relative error, mean mm, the largest vertex displacement."""
    table: dict[str, Any] = {}
    for i, name in enumerate(names):
        gt_motion = np.linalg.norm(truth[i].astype(np.float64) - rest, axis=1) * scale
        row: dict[str, Any] = {"truth_max_motion_mm": float(gt_motion.max(initial=0.0))}
        for method, p in preds.items():
            err = np.linalg.norm(p[i].astype(np.float64) - truth[i], axis=1) * scale
            motion = np.linalg.norm(p[i].astype(np.float64) - rest, axis=1) * scale
            row[method] = {
                "mean_mm": float(err.mean()),
                "relative": _ratio(float(err.mean()), float(gt_motion.mean())),
                "max_motion_mm": float(motion.max(initial=0.0)),
            }
        table[name] = row
    return table


def _frames_on(path: Path, rig_path: Path | None, fallback: Character, what: str) -> np.ndarray:
    """The frames of the bundle's character `fallback` (its A or B) from `path`, played on
    `rig_path` (picked out of a whole avatar as `faceret run` picks it) or on its own rest."""
    if rig_path is not None:
        print(f"{what}: {rig_of(rig_path, fallback).description}")
    return frames_of_part(path, fallback, rig=rig_path)


def pick_figure_frames(motion: NDArray[np.float64], count: int) -> list[int]:
    order = np.argsort(-motion, kind="stable")
    n = order.size
    picks: list[int] = []
    for q in (0.0, 0.08, 0.2, 0.4, 0.6):
        f = int(order[min(int(q * n), n - 1)])
        if f not in picks:
            picks.append(f)
        if len(picks) == count:
            break
    return sorted(picks)


def evaluate(
    bundle_dir: str | Path,
    source_anim: str | Path,
    *,
    source_rig: str | Path | None = None,
    target_rig: str | Path | None = None,
    target_gt: str | Path | None = None,
    units: str | None = None,
    figure: str | Path | None = None,
    figure_frames: int = 4,
    bundle: Bundle | None = None,
) -> dict[str, Any]:
    """The evaluation table (a JSON-ready dict); writes `figure` (PNG) when given."""
    b = bundle or load_bundle(bundle_dir)
    units, units_from = resolve_units(units, b)
    scale = UNIT_SCALE[units]
    src_path = Path(source_anim)
    src = _frames_on(src_path, Path(source_rig) if source_rig else None, b.a, "source")
    if target_gt is not None:
        truth = _frames_on(Path(target_gt), Path(target_rig) if target_rig else None, b.b, "target")
    else:
        truth = _frames_on(src_path, Path(target_rig) if target_rig else None, b.b, "target")
    if truth.shape[0] != src.shape[0]:
        raise FaceretError(
            f"{target_gt or src_path}: {truth.shape[0]} ground-truth frames for "
            f"{src.shape[0]} source frames"
        )
    rest_b = b.b.mesh.positions
    t0 = time.perf_counter()
    runner = OrtRetargeter(b)
    preds: dict[str, NDArray[np.float32]] = {"model": runner.a_to_b(src)}
    model_s = time.perf_counter() - t0
    methods = [cls(b.a, b.b) for cls in BASELINES]
    for method in methods:
        preds[method.name] = method.predict(src)
    masks = region_masks(b.b)
    moving = moving_vertices(truth, rest_b)
    motion = np.linalg.norm(truth.astype(np.float64) - rest_b[None], axis=2).mean(axis=1)
    top = np.flatnonzero(motion >= np.median(motion))
    subsets = {"all": np.arange(src.shape[0]), "top_half": top}
    table: dict[str, Any] = {}
    for name in METHOD_ORDER:
        table[name] = {
            k: error_metrics(preds[name][idx], truth[idx], rest_b, scale, masks, moving)
            for k, idx in subsets.items()
        }
        table[name]["all"]["jitter_ratio"] = jitter_ratio(preds[name], truth)
    result: dict[str, Any] = {
        "source_anim": str(src_path),
        "target_gt": str(target_gt) if target_gt else "the source weights on the target rig",
        "frames": int(src.shape[0]),
        "frames_top_half": int(top.size),
        "units": "mm",
        "mesh_units": units,
        "mesh_units_from": units_from,
        "moving_vertices": int(moving.sum()),
        "mean_motion_mm": {k: float(motion[idx].mean() * scale) for k, idx in subsets.items()},
        "regions": {
            name: {"landmarks": REGION_TEXT[name], "vertices": int(m.sum())}
            for name, m in masks.items()
        },
        "model_ms_per_frame": model_s / max(src.shape[0], 1) * 1e3,
        "methods": table,
    }
    a_rig = rig_of(source_rig, b.a).mesh if source_rig else b.a.mesh
    b_rig = rig_of(target_rig, b.b).mesh if target_rig else b.b.mesh
    names, shape_src, shape_truth = per_shape_frames(a_rig, b_rig)
    if names:
        shape_preds = {"model": runner.a_to_b(shape_src)}
        for method in methods:
            shape_preds[method.name] = method.predict(shape_src)
        result["per_shape"] = per_shape_table(names, shape_truth, shape_preds, rest_b, scale)
    if figure is not None and src.shape[0]:
        frames = pick_figure_frames(motion, figure_frames)
        retarget_figure_png(
            Path(figure),
            frames,
            src,
            b.a.mesh.triangles,
            truth,
            preds["model"],
            b.b.mesh.triangles,
            scale,
            title=f"{b.path.name}: {src_path.name}",
        )
        result["figure"] = str(figure)
        result["figure_frames"] = frames
    return result


def format_table(result: dict[str, Any]) -> str:
    """A Markdown table of every method on both frame subsets."""
    lines = [
        f"{result['source_anim']}: {result['frames']} frames "
        f"(top half: {result['frames_top_half']}); mean motion "
        f"{result['mean_motion_mm']['all']:.3f} mm (top half "
        f"{result['mean_motion_mm']['top_half']:.3f} mm)",
        "",
        f"units: {result['mesh_units']} (from {result['mesh_units_from']}); "
        f"{result['moving_vertices']} moving vertices",
        "",
        "| method | frames | mean mm | relative | p95 mm | moving rel | max motion mm | jitter "
        "| mouth mm (rel) | eyes mm (rel) | brows mm (rel) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for subset in ("all", "top_half"):
        for name in METHOD_ORDER:
            m = result["methods"][name][subset]
            r = m["regions"]
            cells = [
                name,
                subset,
                f"{m['mean_mm']:.3f}",
                f"{m['relative']:.3f}",
                f"{m['p95_mm']:.3f}",
                f"{m['moving']['relative']:.3f}" if "moving" in m else "-",
                f"{m['max_motion_mm']:.2f}",
                f"{m['jitter_ratio']:.2f}" if "jitter_ratio" in m else "-",
            ] + [f"{r[k]['mean_mm']:.3f} ({r[k]['relative']:.2f})" for k in REGIONS]
            lines.append("| " + " | ".join(cells) + " |")
    if result.get("per_shape"):
        lines += ["", format_per_shape(result["per_shape"])]
    return "\n".join(lines)


def format_per_shape(table: dict[str, Any]) -> str:
    """Each shape alone at 1.0: relative error per method, the model's largest displacement."""
    lines = [
        "Each ARKit shape alone at 1.0 (relative error; max motion mm: model / ground truth):",
        "",
        "| shape | " + " | ".join(METHOD_ORDER) + " | max motion mm |",
        "|---|" + "---|" * (len(METHOD_ORDER) + 1),
    ]
    for name, row in table.items():
        cells = [name] + [f"{row[m]['relative']:.3f}" for m in METHOD_ORDER]
        cells.append(f"{row['model']['max_motion_mm']:.2f} / {row['truth_max_motion_mm']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    means = [np.nanmean([row[m]["relative"] for row in table.values()]) for m in METHOD_ORDER]
    lines.append("| **mean** | " + " | ".join(f"**{v:.3f}**" for v in means) + " | |")
    return "\n".join(lines)
