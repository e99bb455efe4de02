"""Units read off a face's size, stored in the bundle, used by eval (never assumed)."""

from __future__ import annotations

import numpy as np
import pytest

from faceret_train.core.errors import FaceretError
from faceret_train.core.paths import REPO_ROOT
from faceret_train.core.units import face_height, infer_units, units_from_size
from faceret_train.data import load_character

DEMO = REPO_ROOT / "models" / "demo"


def test_the_demo_face_reads_as_centimetres_at_every_scale() -> None:
    ch = load_character("target", DEMO / "target_rig.glb", DEMO / "target_landmarks.json")
    height = face_height(ch.mesh.positions, ch.landmarks)
    assert 8.0 < height < 25.0  # a face, in cm
    assert infer_units(ch.mesh.positions, ch.landmarks) == "cm"
    assert infer_units(ch.mesh.positions * 0.01, ch.landmarks) == "m"
    assert infer_units(ch.mesh.positions * 10.0, ch.landmarks) == "mm"


@pytest.mark.parametrize(
    ("height", "unit"), [(0.12, "m"), (0.45, "m"), (3.0, "cm"), (40.0, "cm"), (130.0, "mm")]
)
def test_size_thresholds(height: float, unit: str) -> None:
    assert units_from_size(height) == unit


def test_a_face_of_no_size_is_refused() -> None:
    with pytest.raises(FaceretError, match="not a length"):
        units_from_size(0.0)
    with pytest.raises(FaceretError, match="not a length"):
        units_from_size(float("nan"))


def test_landmarks_only_the_first_68_count() -> None:
    p = np.zeros((100, 3))
    p[8] = (0, -1, 0)
    p[21], p[22] = (-1, 0.2, 0), (1, 0.2, 0)
    assert face_height(p, np.arange(88)) == pytest.approx(1.2)
