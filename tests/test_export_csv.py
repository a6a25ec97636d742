"""The ARKit CSV: its layout and timecodes, round trips through it, and the Live Link Face take
reader's timecode forms and refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from export_helpers import smooth_track
from readers.heads import SMALL_NAMES

from lipsync_studio.errors import ExportError
from lipsync_studio.io.export import ARKIT_52, read_csv, read_track, to_arkit, write_csv, write_exports
from lipsync_studio.io.export.csv_arkit import CSV_COLUMNS, timecodes


def test_csv_layout(tmp_path: Path, rng: np.random.Generator) -> None:
    track = smooth_track(SMALL_NAMES, 40, 30.0, rng)
    lines = write_csv(track, tmp_path / "t.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[:2] == ["Timecode", "BlendShapeCount"]
    assert header[2:] == list(CSV_COLUMNS) and len(CSV_COLUMNS) == 52
    assert header[2:9] == [
        "EyeBlinkLeft",
        "EyeLookDownLeft",
        "EyeLookInLeft",
        "EyeLookOutLeft",
        "EyeLookUpLeft",
        "EyeSquintLeft",
        "EyeWideLeft",
    ]
    assert header[-1] == "TongueOut"
    assert len(lines) == 41
    row31 = lines[32].split(",")
    assert row31[0] == "00:00:01:01.000" and row31[1] == "52"
    col = header.index("MouthSmileRight")
    assert float(row31[col]) == pytest.approx(
        track.weights[31, SMALL_NAMES.index("mouthSmile_R")], abs=1e-6
    )
    assert float(row31[header.index("TongueOut")]) == 0.0


def test_timecodes_roll_over_hours() -> None:
    codes = timecodes(3600 * 25 + 2, 25.0)
    assert codes[0] == "00:00:00:00.000" and codes[24] == "00:00:00:24.000"
    assert codes[25] == "00:00:01:00.000" and codes[3600 * 25 + 1] == "01:00:00:01.000"


@pytest.mark.parametrize("fps", [24.0, 30.0, 60.0])
def test_csv_round_trip(tmp_path: Path, rng: np.random.Generator, fps: float) -> None:
    track = smooth_track(SMALL_NAMES, 400, 100.0, rng)
    written = write_exports(track, None, json=tmp_path / "t.json", csv=tmp_path / "t.csv", fps=fps)
    assert [p.name for p in written] == ["t.json", "t.csv"]
    from_json = read_track(tmp_path / "t.json")
    back = read_csv(tmp_path / "t.csv")
    assert back.fps == fps and back.names == ARKIT_52
    assert back.n_frames == from_json.n_frames == round(400 * fps / 100)
    np.testing.assert_allclose(back.weights, to_arkit(from_json), atol=1e-6)


def test_csv_reader_accepts_live_link_face_extras(tmp_path: Path) -> None:
    header = "Timecode,BlendShapeCount," + ",".join(CSV_COLUMNS) + ",HeadYaw,HeadPitch"
    row = ["0.5"] * 52 + ["10.0", "-3.0"]
    text = header + "\n" + "\n".join(f"14:03:52:{f:02d}.000,61," + ",".join(row) for f in range(3))
    path = tmp_path / "llf.csv"
    path.write_text(text + "\n")
    with pytest.raises(ExportError, match="shorter than a second"):
        read_csv(path)
    back = read_csv(path, fps=60.0)
    assert back.n_frames == 3 and np.allclose(back.weights, 0.5)


def _take_csv(
    path: Path, codes: list[str], weights: np.ndarray, *, columns: tuple[str, ...] = CSV_COLUMNS
) -> Path:
    """A Live Link Face CSV with these timecodes and weights (N, 52), and two pose columns."""
    lines = ["Timecode,BlendShapeCount," + ",".join(columns) + ",HeadYaw,HeadPitch"]
    for code, row in zip(codes, weights, strict=True):
        lines.append(",".join([code, "61", *(f"{v:.6f}" for v in row[: len(columns)]), "1.5", "-2.0"]))
    path.write_text("\n".join(lines) + "\n")
    return path


def _clock(seconds: float) -> tuple[int, int, float]:
    """Hours, minutes and seconds of a time of day (wrapped at midnight)."""
    seconds %= 86400.0
    return int(seconds // 3600), int(seconds // 60 % 60), seconds % 60


def _frame_code(seconds: float, rate: int) -> str:
    """HH:MM:SS:FF.mmm, as Live Link Face writes it: FF at the timecode rate, .mmm of a frame."""
    h, m, s = _clock(seconds)
    frames = round((s % 1.0) * rate * 1000) / 1000
    return f"{h:02d}:{m:02d}:{int(s):02d}:{int(frames):02d}.{round((frames % 1) * 1000):03d}"


def _seconds_code(seconds: float) -> str:
    h, m, s = _clock(seconds)
    return f"{h:02d}:{m:02d}:{s:06.3f}"


@pytest.mark.parametrize("form", ["frames", "seconds"])
def test_take_reader_reads_both_timecode_forms_across_midnight(tmp_path: Path, form: str) -> None:
    """Rows 60 a second (a 30 fps timecode, so every other row at .500 of a frame) from two
    seconds before midnight, one row dropped: the times come back to the timecodes' thousandths
    (of a frame, or of a second), the weights to the file's six decimals."""
    from lipsync_studio.io.export.csv_arkit import read_take

    start = 86400.0 - 2.0
    times = np.delete(np.arange(240) / 60.0, 100)
    weights = 0.5 + 0.4 * np.sin(np.outer(times, np.linspace(0.5, 3.0, 52)))
    codes = [_frame_code(start + t, 30) if form == "frames" else _seconds_code(start + t) for t in times]
    assert codes[0].startswith("23:59:58") and codes[-1].startswith("00:00:01")
    take = read_take(_take_csv(tmp_path / "take.csv", codes, weights))
    assert take.rate == (30.0 if form == "frames" else None)
    np.testing.assert_allclose(take.times, times, rtol=0, atol=5e-4 if form == "seconds" else 1 / 60000)
    np.testing.assert_allclose(take.weights, weights, atol=5e-7)
    track = read_csv(tmp_path / "take.csv")
    # at the rows' rate, onto frames k / 60: the dropped row is interpolated from its neighbours
    assert track.fps == 60.0 and track.n_frames == 240
    np.testing.assert_allclose(track.weights[100], 0.5 * (weights[99] + weights[100]), atol=2e-3)


def test_take_reader_reads_the_app_s_own_timecodes_without_sub_frames(tmp_path: Path) -> None:
    from lipsync_studio.io.export.csv_arkit import read_take

    codes = [f"00:00:{k // 25:02d}:{k % 25:02d}" for k in range(60)]
    take = read_take(_take_csv(tmp_path / "t.csv", codes, np.full((60, 52), 0.25)))
    assert take.rate == 25.0
    np.testing.assert_allclose(take.times, np.arange(60) / 25.0, atol=1e-12)


@pytest.mark.parametrize(
    ("codes", "message"),
    [
        (["00:00:00;00", "00:00:00;01"], "drop-frame"),
        (["00:00:00:00.000", "00:00:00.500"], "mix HH:MM:SS:FF and HH:MM:SS.mmm"),
        (["00:00:00.500", "00:00:00.500"], "line 3: its timecode does not come after"),
        (["12 seconds", "00:00:00.500"], "neither HH:MM:SS:FF"),
        (["00:00:00:00", "00:00:01:00"], "frame 40, which a 30 fps"),
    ],
)
def test_take_reader_refuses_bad_timecodes(tmp_path: Path, codes: list[str], message: str) -> None:
    from lipsync_studio.io.export.csv_arkit import read_take

    if "frame 40" in message:
        codes = [*codes, "00:00:01:40"]
    path = _take_csv(tmp_path / "t.csv", codes, np.zeros((len(codes), 52)))
    with pytest.raises(ExportError, match=message):
        read_take(path, fps=30.0 if "frame 40" in message else None)


def test_take_reader_needs_every_arkit_column_and_full_rows(tmp_path: Path) -> None:
    from lipsync_studio.io.export.csv_arkit import read_take

    codes = ["00:00:00.000", "00:00:00.010"]
    few = _take_csv(tmp_path / "few.csv", codes, np.zeros((2, 52)), columns=CSV_COLUMNS[:50])
    with pytest.raises(ExportError, match="2 of the 52 ARKit blendshape columns are missing"):
        read_take(few)
    short = _take_csv(tmp_path / "short.csv", codes, np.zeros((2, 52)))
    lines = short.read_text().splitlines()
    short.write_text("\n".join([*lines[:2], lines[2].rsplit(",", 3)[0]]) + "\n")
    with pytest.raises(ExportError, match="line 3: 53 fields, the header has 56"):
        read_take(short)
