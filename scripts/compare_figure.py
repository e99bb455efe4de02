"""Two bundles retargeting the same take, side by side on one error scale
(docs/rig_alignment_rpm.png, shown in the README and docs/results.md):

    .venv/bin/python scripts/compare_figure.py BUNDLE_1 BUNDLE_2 TAKE.csv A_RIG B_RIG OUT.png \\
        FRAME,FRAME "label 1|label 2" [MM_PER_UNIT]

Columns: A's frame, B's ground truth (the take's weights on B's rig), then each bundle's
prediction and its error against the truth."""

from __future__ import annotations

import sys

import numpy as np
from faceret_train.bundle.read import OrtRetargeter, load_bundle
from faceret_train.data import frames_of_part
from faceret_train.pictures.plots import _draw


def main(argv: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first, second, take, a_rig, b_rig, out, picks, names = argv[:8]
    mm = float(argv[8]) if len(argv) > 8 else 1000.0
    frames = [int(x) for x in picks.split(",")]
    labels = names.split("|")
    bundles = [load_bundle(first), load_bundle(second)]
    src = frames_of_part(take, bundles[0].a, rig=a_rig)[frames]
    truth = frames_of_part(take, bundles[0].b, rig=b_rig)[frames]
    preds = [OrtRetargeter(b).a_to_b(src) for b in bundles]
    errs = [np.linalg.norm(p - truth, axis=2) * mm for p in preds]
    vmax = float(np.percentile(np.concatenate(errs), 99.5))
    fig, ax = plt.subplots(
        len(frames), 6, figsize=(16, 3.0 * len(frames)), squeeze=False
    )
    for r, f in enumerate(frames):
        _draw(ax[r, 0], src[r], bundles[0].a.mesh.triangles)
        ax[r, 0].set_title(f"frame {f}: A (source)", fontsize=9)
        _draw(ax[r, 1], truth[r], bundles[0].b.mesh.triangles)
        ax[r, 1].set_title("B: ground truth", fontsize=9)
        for k, bundle in enumerate(bundles):
            tris = bundle.b.mesh.triangles
            _draw(ax[r, 2 + 2 * k], preds[k][r], tris)
            ax[r, 2 + 2 * k].set_title(labels[k], fontsize=9)
            _draw(ax[r, 3 + 2 * k], truth[r], tris, errs[k][r].astype(np.float64), vmax)
            ax[r, 3 + 2 * k].set_title(
                f"error: mean {errs[k][r].mean():.2f} mm", fontsize=9
            )
    sm = plt.cm.ScalarMappable(cmap="inferno", norm=plt.Normalize(0, vmax))
    fig.colorbar(sm, ax=ax[:, 5].tolist(), shrink=0.6, label="error (mm)")
    fig.savefig(out, dpi=80, bbox_inches="tight")


if __name__ == "__main__":
    main(sys.argv[1:])
