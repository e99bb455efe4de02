"""Evaluation against ground truth and the baselines."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from test_export import DEMO, demo_pair, tiny_bundle

from faceret_train.bundle.evaluate import REGIONS, evaluate
from faceret_train.cli import main as cli_main
from faceret_train.data import Character, animation_frames
from faceret_train.methods.baselines import (
    LandmarkRBF,
    NearestPoint,
    _closest_on_triangles,
    rbf_matrix,
    similarity_fit,
)


@pytest.fixture(scope="module")
def bundle() -> Path:
    return tiny_bundle()


@pytest.fixture(scope="module")
def result(bundle: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    fig = tmp_path_factory.mktemp("eval") / "eval.png"
    return evaluate(
        bundle,
        DEMO / "source_test_anim.glb",
        target_gt=DEMO / "target_test_gt.glb",
        figure=fig,
        figure_frames=2,
    )


def test_zero_motion_error_is_the_mean_motion(result: dict) -> None:
    for subset in ("all", "top_half"):
        z = result["methods"]["zero_motion"][subset]
        assert z["mean_mm"] == pytest.approx(result["mean_motion_mm"][subset], rel=1e-9)
        assert z["relative"] == pytest.approx(1.0, abs=1e-9)
        for name in REGIONS:
            assert z["regions"][name]["relative"] == pytest.approx(1.0, abs=1e-9)
    # the top half moves more than the average frame
    assert result["mean_motion_mm"]["top_half"] > result["mean_motion_mm"]["all"] > 0.1


def test_baselines_are_sane_and_the_model_is_measured(result: dict) -> None:
    m = result["methods"]
    assert m["landmark_rbf"]["all"]["relative"] < 0.8
    assert m["nearest_point"]["all"]["relative"] < 0.5
    for name in ("model", "landmark_rbf", "nearest_point"):
        for subset in ("all", "top_half"):
            row = m[name][subset]
            assert np.isfinite(row["mean_mm"]) and row["p95_mm"] >= 0
            assert set(row["regions"]) == set(REGIONS)
    assert result["frames"] == 90 and result["frames_top_half"] >= 45
    assert all(result["regions"][r]["vertices"] > 20 for r in REGIONS)
    assert Path(result["figure"]).stat().st_size > 10_000


def test_same_weights_ground_truth_equals_the_given_one(bundle: Path, result: dict) -> None:
    again = evaluate(bundle, DEMO / "source_test_anim.glb", target_rig=DEMO / "target_rig.glb")
    for name in ("model", "zero_motion", "nearest_point"):
        assert again["methods"][name]["all"]["mean_mm"] == pytest.approx(
            result["methods"][name]["all"]["mean_mm"], rel=1e-6
        )


def test_eval_command_writes_json_png_and_the_manifest(bundle: Path, tmp_path: Path) -> None:
    copy = tmp_path / "b"
    shutil.copytree(bundle, copy)
    out = tmp_path / "e.json"
    cli_main(
        [
            "eval",
            str(copy),
            "--source-anim",
            str(DEMO / "source_test_anim.glb"),
            "--target-gt",
            str(DEMO / "target_test_gt.glb"),
            "--json",
            str(out),
            "--figure",
            str(tmp_path / "e.png"),
            "--figure-frames",
            "1",
        ]
    )
    data = json.loads(out.read_text())
    assert data["methods"]["zero_motion"]["all"]["relative"] == pytest.approx(1.0)
    manifest = json.loads((copy / "faceret.json").read_text())
    assert manifest["metrics"]["source_test_anim"]["frames"] == 90
    assert (tmp_path / "e.png").is_file()


# --------------------------------------------------------------------------- baselines


def test_similarity_fit_recovers_a_transform() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(30, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    dst = 1.7 * src @ q.T + np.array([1.0, -2.0, 0.5])
    s, r, t = similarity_fit(src, dst)
    assert s == pytest.approx(1.7)
    np.testing.assert_allclose(r, q, atol=1e-9)
    np.testing.assert_allclose(t, [1.0, -2.0, 0.5], atol=1e-9)


def test_rbf_interpolates_its_centres_and_affine_fields() -> None:
    rng = np.random.default_rng(1)
    c = rng.normal(size=(20, 3))
    np.testing.assert_allclose(rbf_matrix(c, c), np.eye(20), atol=1e-8)
    p = rng.normal(size=(50, 3))
    values = c @ np.array([[1.0, 0, 2], [0, 3, 0], [1, 1, 1]]) + 0.5  # affine: reproduced
    np.testing.assert_allclose(
        rbf_matrix(c, p) @ values, p @ [[1, 0, 2], [0, 3, 0], [1, 1, 1]] + 0.5, atol=1e-7
    )


def test_closest_point_on_triangles_matches_dense_sampling() -> None:
    rng = np.random.default_rng(2)
    n = 200
    a, b, c, p = (rng.normal(size=(n, 3)) for _ in range(4))
    bary, d2 = _closest_on_triangles(p, a, b, c)
    assert (bary >= -1e-9).all() and np.allclose(bary.sum(1), 1.0)
    u, v = np.meshgrid(np.linspace(0, 1, 101), np.linspace(0, 1, 101))
    keep = (u + v) <= 1
    u, v = u[keep], v[keep]
    pts = a[:, None] * (1 - u - v)[None, :, None] + b[:, None] * u[None, :, None]
    pts = pts + c[:, None] * v[None, :, None]
    dense = ((pts - p[:, None]) ** 2).sum(2).min(1)
    assert (d2 <= dense + 1e-12).all()
    assert np.allclose(d2, dense, atol=2e-3 * max(1.0, float(dense.max())))


def test_baselines_on_a_character_and_itself_copy_the_motion() -> None:
    a, _ = demo_pair()
    same = Character.from_mesh("copy", a.mesh, a.landmarks)
    frames = animation_frames(DEMO / "source_test_anim.glb", a.mesh)[::15]
    near = NearestPoint(a, same).predict(frames)
    np.testing.assert_allclose(near, frames, atol=1e-4)
    rbf = LandmarkRBF(a, same).predict(frames)
    np.testing.assert_allclose(rbf[:, a.landmarks], frames[:, a.landmarks], atol=1e-4)
