"""Live Link Face CSV: the shared recordings and small inline files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from faceret_train.core.errors import FaceretError
from faceret_train.core.livelink import load_livelink_csv, parse_livelink_csv

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
LIVELINK = SHARED / "data" / "livelinkface"
ROTATIONS = [f"{p}{a}" for p in ("Head", "LeftEye", "RightEye") for a in ("Yaw", "Pitch", "Roll")]


def need_shared() -> None:
    if not LIVELINK.is_dir():
        pytest.skip("shared data (../shared) is absent")


HEADER = "Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,TongueOut," + ",".join(ROTATIONS)


def row(tc: str, count: int, *values: float) -> str:
    return ",".join([tc, str(count), *(f"{v}" for v in values)])


def test_inline_csv() -> None:
    text = "\n".join(
        [
            HEADER,
            row("01:00:00:00.000", 61, 0.5, 1.02, -0.01, *[0.3] * 9),
            "01:00:00:02.000,0",  # tracking lost: skipped
            row("01:00:00:04.000", 61, 0.0, 0.25, 0.75, *[0.1] * 9),
            row("01:00:00:06.000", 61, 1.0, 0.5, 0.0, *[0.1] * 9),
            row("01:00:00:08.000", 61, 0.2, 0.2, 0.2, *[0.0] * 9),
            "",
        ]
    )
    anim = parse_livelink_csv(text, "take.csv")
    assert anim.name == "take"
    assert anim.curve_names == ["EyeBlinkLeft", "JawOpen", "TongueOut"]
    assert anim.weights is not None and anim.weights.dtype == np.float32
    np.testing.assert_allclose(
        anim.weights, [[0.5, 1, 0], [0, 0.25, 0.75], [1, 0.5, 0], [0.2, 0.2, 0.2]]
    )
    # steps of 4, 2, 2 frames on a 60-frame base: median dt = 1/30 s
    assert anim.fps == 30.0


def test_timecode() -> None:
    # HH:MM:SS:FF.fff on a 60-frame base (';' as a drop-frame separator): two rows 30 frames
    # apart are half a second apart, so the take runs at 2 fps
    for first, second in (
        ("00:00:01:30.000", "00:00:02:00.000"),
        ("12:24:24:19.960", "12:24:24:49.960"),
        ("00:00:00:07", "00:00:00:37"),
        ("00:00:01;30.0", "00:00:02;00.0"),
    ):
        text = "\n".join([HEADER, row(first, 61, *[0] * 12), row(second, 61, *[0] * 12)])
        assert parse_livelink_csv(text, "t.csv").fps == 2.0, first
    for bad in ("00:00:01", "aa:00:00:00.0", "00:00:00:-1", "-1:00:00:00", "00:00:00:1_0"):
        with pytest.raises(FaceretError, match=r"^t\.csv:2: "):
            parse_livelink_csv("\n".join([HEADER, row(bad, 61, *[0] * 12)]), "t.csv")


def test_fps_rule() -> None:
    def fps(*frames: float) -> float:
        rows = [row(f"00:00:00:{f:06.3f}", 61, 0, 0, 0, *[0] * 9) for f in frames]
        return parse_livelink_csv("\n".join([HEADER, *rows]), "r.csv").fps

    assert fps(0, 2, 6) == 15.0  # intervals 2 and 4 frames: the upper median, 4/60 s
    assert fps(0, 1, 1, 2) == 60.0  # a repeated timecode is not an interval
    assert fps(0, 0) == 30.0  # no interval at all: 30
    assert fps(0, 59) == 1.0  # 60/59 rounds to 1
    assert fps(0, 0.05) == 1000.0  # clamped


def test_fps_across_midnight_and_single_frame() -> None:
    lines = [HEADER] + [
        row(tc, 61, 0, 0, 0, *[0] * 9)
        for tc in ("23:59:59:58.000", "23:59:59:59.000", "00:00:00:00.000")
    ]
    assert parse_livelink_csv("\n".join(lines), "m.csv").fps == 60.0
    assert parse_livelink_csv("\n".join(lines[:2]), "one.csv").fps == 30.0


@pytest.mark.parametrize(
    ("text", "line", "words"),
    [
        ("a,b,c\n1,2,3\n", 1, "Timecode"),
        ("Timecode,BlendShapeCount," + ",".join(ROTATIONS) + "\n", 1, "no blendshape columns"),
        (HEADER + "\n" + row("00:00:00:00.0", 61, 0.1, 0.2) + "\n", 2, "fields"),
        (
            HEADER + "\nxx:00:00:00.0,61," + ",".join(["0"] * 12) + "\n",
            2,
            "timecode 'xx:00:00:00.0' is not HH:MM:SS:FF.fff",
        ),
        (HEADER + "\n00:00:00:00.0,many," + ",".join(["0"] * 12) + "\n", 2, "BlendShapeCount"),
        (
            HEADER + "\n" + row("00:00:00:00.0", 61, *[0.0] * 12) + "\n"
            "00:00:00:01.0,61,0.1,zero," + ",".join(["0"] * 10) + "\n",
            3,
            "JawOpen value 'zero' is not a finite number",
        ),
        (
            HEADER + "\n00:00:00:00.0,61,0.1,nan," + ",".join(["0"] * 10) + "\n",
            2,
            "'nan' is not a finite",
        ),
        (HEADER + "\n00:00:00:00.0,61,0.1,0,1e39," + ",".join(["0"] * 9) + "\n", 2, "TongueOut"),
        (HEADER + "\n00:00:00:00.0\n", 2, "fields"),
    ],
)
def test_bad_input_names_file_and_line(text: str, line: int, words: str) -> None:
    with pytest.raises(FaceretError) as err:
        parse_livelink_csv(text, "bad.csv")
    assert str(err.value).startswith(f"bad.csv:{line}: ")
    assert words in str(err.value)


def test_empty_file() -> None:
    with pytest.raises(FaceretError, match=r"^bad\.csv: the file is empty$"):
        parse_livelink_csv("", "bad.csv")


def test_only_tracking_losses() -> None:
    with pytest.raises(FaceretError, match="lost.csv: no tracked frames"):
        parse_livelink_csv(HEADER + "\n00:00:00:00.000,0\n", "lost.csv")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FaceretError, match="gone.csv"):
        load_livelink_csv(tmp_path / "gone.csv")


ARKIT_FIRST = "EyeBlinkLeft"
ARKIT_LAST = "TongueOut"


@pytest.mark.parametrize(
    ("rel", "frames", "fps"),
    [
        ("alexdjulin/facial.csv", 1913, 30.0),
        ("alexdjulin/S88-001.csv", 1939 - 277, 30.0),
        ("alexdjulin/apfel.csv", 1926 - 35, 30.0),
        ("jmtechart/MySlate_3_Jason_Millers_iPhone.csv", 328, 60.0),
    ],
)
def test_shared_recordings(rel: str, frames: int, fps: float) -> None:
    need_shared()
    anim = load_livelink_csv(LIVELINK / rel)
    assert anim.fps == fps
    assert anim.frame_count == frames
    names = anim.curve_names
    assert names is not None and len(names) == 52
    assert names[0] == ARKIT_FIRST and names[-1] == ARKIT_LAST
    assert not set(names) & set(ROTATIONS)
    assert all(n[0].isupper() for n in names)
    w = anim.weights
    assert w is not None and w.shape == (frames, 52)
    assert w.min() >= 0.0 and w.max() <= 1.0


def test_shared_total_frames_and_clamping() -> None:
    need_shared()
    files = sorted((LIVELINK / "alexdjulin").glob("*.csv"))
    anims = [load_livelink_csv(f) for f in files]
    assert sum(a.frame_count for a in anims) == 15333
    assert {a.fps for a in anims} == {30.0}
    # some raw values exceed 1.0 slightly; after clamping some sit exactly at 1
    assert any(a.weights is not None and (a.weights == 1.0).any() for a in anims)
