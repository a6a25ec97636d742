"""Exporters without external readers: JSON, CSV, names, resampling, atomic writes, FBX bytes."""

from __future__ import annotations

import errno
import json
import struct
import tempfile
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from readers.heads import SMALL_NAMES, small_head

from lipsync_studio.config import EXPORT_FPS
from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError, ParameterError
from lipsync_studio.io import atomic as atomic_mod
from lipsync_studio.io.export import (
    ARKIT_52,
    NameMap,
    prepare_exports,
    read_csv,
    read_track,
    resample_track,
    retarget,
    to_arkit,
    write_csv,
    write_exports,
    write_track,
)
from lipsync_studio.io.export.csv_arkit import CSV_COLUMNS, timecodes
from lipsync_studio.io.export.fbx import KTIME_PER_SECOND, encode_fbx, ktimes, time_mode
from lipsync_studio.io.export.gltf import build_gltf
from lipsync_studio.io.export.json_track import track_schema, validate_document
from lipsync_studio.io.export.name_map import arkit_name, read_name_map


def smooth_track(
    names: tuple[str, ...], n_frames: int, fps: float, rng: np.random.Generator
) -> WeightTrack:
    """Weights of sinusoids with random phases and rates, in [0, 1]."""
    t = np.arange(n_frames)[:, None] / fps
    rate = rng.uniform(0.3, 2.0, size=len(names))
    phase = rng.uniform(0, 2 * np.pi, size=len(names))
    w = 0.5 + 0.5 * np.sin(2 * np.pi * rate * t + phase)
    pca = rng.normal(size=(n_frames, 10))
    return WeightTrack(
        fps=fps,
        names=names,
        weights=w,
        pca=pca,
        audio={"path": "speech.wav", "sample_rate": 16000, "seconds": n_frames / fps},
        model={"name": "test"},
        head={"name": "small"},
        params={"method": "proposed", "beta": 10.0, "r": 0.2, "history": 11, "max_iter": 30},
    )


# ------------------------------------------------------------------------------ resampling


@pytest.mark.parametrize("fps", EXPORT_FPS)
def test_resample_reproduces_a_linear_ramp(fps: float) -> None:
    n = 250
    ramp = np.arange(n, dtype=np.float64)[:, None] / (n - 1) * np.array([[1.0, 0.5]])
    track = WeightTrack(fps=100.0, names=("a", "b"), weights=ramp)
    out = resample_track(track, fps)
    assert out.fps == fps
    assert out.n_frames == round(n * fps / 100.0)
    t = np.arange(out.n_frames) / fps
    expected = np.minimum(t * 100.0, n - 1) / (n - 1)
    np.testing.assert_allclose(out.weights[:, 0], expected, atol=1e-12)
    np.testing.assert_allclose(out.weights[:, 1], expected * 0.5, atol=1e-12)


def test_resample_gives_as_many_frames_as_converting_at_that_rate() -> None:
    """A 2.978 s clip has 298 frames at 100 fps; at 24 fps a conversion gives round(2.978 * 24)
    = 71 frames (round(298 * 0.24) would be 72), and so must the resampled track."""
    from lipsync_studio.core.timing import frame_times

    track = WeightTrack(fps=100.0, names=("a",), weights=np.zeros((298, 1)), audio={"seconds": 2.978})
    for fps in EXPORT_FPS:
        assert resample_track(track, fps).n_frames == len(frame_times(2.978, fps))
    assert resample_track(track, 24.0).n_frames == 71


def test_resample_rejects_other_rates() -> None:
    track = WeightTrack(fps=100.0, names=("a",), weights=np.zeros((10, 1)))
    with pytest.raises(ParameterError, match="24, 25, 30, 50, 60, 100"):
        prepare_exports(track, None, fps=29.0)


# ------------------------------------------------------------------------------ JSON track


def test_json_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    track = smooth_track(SMALL_NAMES, 123, 100.0, rng)
    path = write_track(track, tmp_path / "t.json")
    back = read_track(path)
    assert back.names == track.names and back.fps == track.fps
    np.testing.assert_allclose(back.weights, track.weights, atol=5e-7)
    assert back.pca is not None
    np.testing.assert_array_equal(back.pca, track.pca)
    assert back.params == track.params and back.audio == track.audio


def test_written_json_passes_the_full_schema(tmp_path: Path, rng: np.random.Generator) -> None:
    jsonschema.Draft202012Validator.check_schema(track_schema())
    path = write_track(smooth_track(SMALL_NAMES, 20, 30.0, rng), tmp_path / "t.json")
    doc = json.loads(path.read_text())
    jsonschema.Draft202012Validator(track_schema()).validate(doc)
    assert doc["format"] == "lipsync-studio.weights" and doc["version"] == 1


def _doc(tmp_path: Path, rng: np.random.Generator) -> dict:
    path = write_track(smooth_track(SMALL_NAMES, 10, 100.0, rng), tmp_path / "t.json")
    doc: dict = json.loads(path.read_text())
    return doc


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.__setitem__("format", "other"), "not a weight track"),
        (lambda d: d.__setitem__("version", 2), "version 2 is not supported"),
        (lambda d: d["weights"][1].__setitem__(2, 1.5), "weights/1/2"),
        (lambda d: d["weights"][7].__setitem__(1, 1.5), "frame 7, mouthSmile_L"),
        (lambda d: d["weights"][4].pop(), "weights frame 4 has 6 values, expected 7"),
        (lambda d: d.__setitem__("names", d["names"][:-1] + [d["names"][0]]), "names"),
        (lambda d: d.__setitem__("fps", -1), "fps"),
        (lambda d: d.__setitem__("pca", d["pca"][:-1]), "pca has 9 frames but weights has 10"),
        (lambda d: d["params"].__setitem__("method", "magic"), "params/method"),
    ],
)
def test_invalid_tracks_are_refused_with_the_fault(
    tmp_path: Path, rng: np.random.Generator, edit, message: str
) -> None:
    doc = _doc(tmp_path, rng)
    edit(doc)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(ExportError, match=message) as info:
        read_track(bad)
    assert "bad.json" in str(info.value)


def test_unreadable_tracks_name_the_file(tmp_path: Path, rng: np.random.Generator) -> None:
    with pytest.raises(ExportError, match="does not exist"):
        read_track(tmp_path / "missing.json")
    path = write_track(smooth_track(SMALL_NAMES, 10, 100.0, rng), tmp_path / "t.json")
    cut = tmp_path / "cut.json"
    cut.write_text(path.read_text()[:-40])
    with pytest.raises(ExportError, match="cut.json is not valid JSON.*truncated"):
        read_track(cut)
    with pytest.raises(ExportError, match="must be a JSON object"):
        validate_document([1, 2], "x.json")


def test_nan_weights_are_not_written(tmp_path: Path) -> None:
    w = np.full((4, 2), 0.5)
    w[2, 1] = np.nan
    with pytest.raises(ExportError, match="frame 2, b is nan"):
        write_track(WeightTrack(fps=30.0, names=("a", "b"), weights=w), tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()


# ------------------------------------------------------------------------------ names


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("mouthSmile_L", "mouthSmileLeft"),
        ("eyeBlink_R", "eyeBlinkRight"),
        ("browInnerUp_L", "browInnerUp"),
        ("cheekPuff_R", "cheekPuff"),
        ("jawOpen", "jawOpen"),
        ("EyeBlinkLeft", "eyeBlinkLeft"),
        ("TongueOut", "tongueOut"),
        ("browInnerUp", "browInnerUp"),
        ("neckTwist", None),
    ],
)
def test_arkit_names(name: str, expected: str | None) -> None:
    assert arkit_name(name) == expected


def test_ict_names_cover_arkit_52_but_tongue(ict_head: Head) -> None:
    mapped = {arkit_name(n) for n in ict_head.blendshape_names}
    assert None not in mapped
    assert mapped == set(ARKIT_52) - {"tongueOut"}


def test_to_arkit_merges_sides_by_mean_and_zeros_the_absent() -> None:
    names = ("browInnerUp_L", "browInnerUp_R", "mouthSmile_L", "jawOpen")
    w = np.array([[0.2, 0.6, 0.3, 0.9], [1.0, 0.0, 0.1, 0.0]])
    arkit = to_arkit(WeightTrack(fps=30.0, names=names, weights=w))
    col = {n: i for i, n in enumerate(ARKIT_52)}
    np.testing.assert_allclose(arkit[:, col["browInnerUp"]], [0.4, 0.5])
    np.testing.assert_allclose(arkit[:, col["mouthSmileLeft"]], [0.3, 0.1])
    np.testing.assert_allclose(arkit[:, col["jawOpen"]], [0.9, 0.0])
    assert np.all(arkit[:, col["tongueOut"]] == 0) and np.all(arkit[:, col["mouthSmileRight"]] == 0)


def test_retarget_between_split_and_single_brows() -> None:
    ict_style = WeightTrack(
        fps=30.0,
        names=("browInnerUp_L", "browInnerUp_R", "jawOpen"),
        weights=np.array([[0.2, 0.4, 0.7]]),
    )
    single = retarget(ict_style, ("browInnerUp", "jawOpen", "eyeBlink_L"))
    np.testing.assert_allclose(single.weights, [[0.3, 0.7, 0.0]])
    back = retarget(single, ("browInnerUp_L", "browInnerUp_R", "jawOpen"))
    np.testing.assert_allclose(back.weights, [[0.3, 0.3, 0.7]])


def test_name_map_file_renames_and_merges(tmp_path: Path) -> None:
    path = tmp_path / "map.json"
    path.write_text(
        json.dumps(
            {
                "channels": {
                    "JawDrop": "jawOpen",
                    "Brows": ["browInnerUp_L", "browInnerUp_R"],
                    "Smile_L": "mouthSmileLeft",
                }
            }
        )
    )
    nm = read_name_map(path)
    assert nm.targets == ("JawDrop", "Brows", "Smile_L")
    track = WeightTrack(
        fps=30.0, names=SMALL_NAMES, weights=np.array([[0.9, 0.5, 0.1, 0.2, 0.6, 0.0, 0.0]])
    )
    out, head = prepare_exports(track, small_head(), name_map=nm)
    assert out.names == nm.targets
    np.testing.assert_allclose(out.weights, [[0.9, 0.4, 0.5]])
    assert head is not None and head.blendshape_names == nm.targets
    base = small_head()
    np.testing.assert_allclose(head.deltas[1], base.deltas[3] + base.deltas[4])


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("[1]", "must be a JSON object"),
        ("{}", "empty"),
        ('{"a": 3}', "must map to a channel name"),
        ("{", "not valid JSON"),
    ],
)
def test_bad_name_maps(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "map.json"
    path.write_text(content)
    with pytest.raises(ExportError, match=message):
        read_name_map(path)


def test_name_map_matching_nothing_is_refused() -> None:
    track = WeightTrack(fps=30.0, names=("jawOpen",), weights=np.zeros((2, 1)))
    with pytest.raises(ExportError, match="none of its source channels"):
        prepare_exports(track, None, name_map=NameMap.from_mapping({"X": "noSuchChannel"}))


# ------------------------------------------------------------------------------ CSV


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


# ------------------------------------------------------------------------------ atomic writes


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".part"))


def test_full_disk_leaves_no_partial_file(
    tmp_path: Path, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    dest = tmp_path / "t.fbx"
    dest.write_bytes(b"previous export")

    def half_then_full(fh, data) -> None:
        fh.write(bytes(data[: len(data) // 2]))
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic_mod, "_write_all", half_then_full)
    track = smooth_track(SMALL_NAMES, 30, 30.0, rng)
    with pytest.raises(ExportError, match="t.fbx.*disk is full"):
        write_exports(track, small_head(), fbx=dest)
    assert dest.read_bytes() == b"previous export"
    assert _leftovers(tmp_path) == []
    with pytest.raises(ExportError, match="disk is full"):
        write_exports(track, None, csv=tmp_path / "t.csv")
    assert not (tmp_path / "t.csv").exists() and _leftovers(tmp_path) == []


def test_unwritable_or_missing_folder(
    tmp_path: Path, rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    track = smooth_track(SMALL_NAMES, 5, 30.0, rng)
    with pytest.raises(ExportError, match="folder .* does not exist"):
        write_exports(track, None, json=tmp_path / "no" / "t.json")

    def refuse(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied")

    # Tests run as root, where chmod cannot make a folder read-only: refuse the temp file.
    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(ExportError, match="t.json.*not writable"):
        write_exports(track, None, json=tmp_path / "t.json")
    assert not (tmp_path / "t.json").exists()


# ------------------------------------------------------------------------------ FBX bytes


def test_fbx_time_units() -> None:
    assert KTIME_PER_SECOND == 46186158000
    assert ktimes(4, 30.0).tolist() == [0, 1539538600, 3079077200, 4618615800]
    assert ktimes(2, 24.0)[1] * 24 == KTIME_PER_SECOND
    assert time_mode(30.0) == 6 and time_mode(24.0) == 11 and time_mode(25.0) == 10
    assert time_mode(100.0) == 2 and time_mode(60.0) == 3 and time_mode(50.0) == 4


def test_fbx_header_footer_and_record_chain(rng: np.random.Generator) -> None:
    head = small_head()
    data = encode_fbx(smooth_track(SMALL_NAMES, 12, 30.0, rng), head)
    assert data[:23] == b"Kaydara FBX Binary  \x00\x1a\x00"
    assert struct.unpack("<I", data[23:27])[0] == 7400
    assert data[-16:] == bytes.fromhex("f85a8c6adef5d97eece90ce3758f290b")
    assert struct.unpack("<I", data[-140:-136])[0] == 7400
    # Walk the top-level records by their end offsets to the 13-byte null record.
    pos, names = 27, []
    while True:
        end, n_props, props_len, name_len = struct.unpack("<IIIB", data[pos : pos + 13])
        if end == 0:
            break
        names.append(data[pos + 13 : pos + 13 + name_len].decode())
        assert end > pos
        pos = end
    assert names[:2] == ["FBXHeaderExtension", "FileId"]
    assert {"GlobalSettings", "Definitions", "Objects", "Connections", "Takes"} <= set(names)
    after_id = pos + 13 + 16 + 4
    pad = (16 - after_id % 16) or 16
    assert len(data) == after_id + pad + 4 + 120 + 16


def _fbx_records(data: bytes, pos: int = 27, end: int | None = None, path: str = ""):
    """(path, props start, props end) of every record below ``pos``, walked by end offsets."""
    end = len(data) if end is None else end
    while pos < end:
        rec_end, _, props_len, name_len = struct.unpack("<IIIB", data[pos : pos + 13])
        if rec_end == 0:
            return
        name = f"{path}/{data[pos + 13 : pos + 13 + name_len].decode()}"
        props = pos + 13 + name_len
        yield name, props, props + props_len
        yield from _fbx_records(data, props + props_len, rec_end, name)
        pos = rec_end


def test_fbx_bytes_depend_on_the_creation_time_only_in_its_fields(rng: np.random.Generator) -> None:
    from datetime import datetime

    head, track = small_head(), smooth_track(SMALL_NAMES, 12, 30.0, rng)
    when = datetime(2024, 5, 6, 7, 8, 9, 123000)
    first = encode_fbx(track, head, creation_time=when)
    assert encode_fbx(track, head, creation_time=when) == first
    later = encode_fbx(track, head, creation_time=datetime(2025, 12, 31, 23, 59, 58, 7000))
    assert len(later) == len(first)
    stamp = {
        name.rsplit("/", 1)[1]: (start, stop)
        for name, start, stop in _fbx_records(later)
        if name.startswith("/FBXHeaderExtension/CreationTimeStamp/")
    }
    fields = ("Year", "Month", "Day", "Hour", "Minute", "Second", "Millisecond")
    # Each field is one int32 property: type code I, then the value.
    assert [struct.unpack("<ci", later[slice(*stamp[f])]) for f in fields] == [
        (b"I", v) for v in (2025, 12, 31, 23, 59, 58, 7)
    ]
    changed = np.flatnonzero(np.frombuffer(first, np.uint8) != np.frombuffer(later, np.uint8))
    in_fields = np.zeros(len(first), dtype=bool)
    for f in fields:
        in_fields[slice(*stamp[f])] = True
    assert changed.size > 0 and in_fields[changed].all()


def test_fbx_and_gltf_need_the_head_channels(rng: np.random.Generator, tmp_path: Path) -> None:
    track = smooth_track(("jawOpen", "other"), 5, 30.0, rng)
    with pytest.raises(ExportError, match="give a head"):
        write_exports(track, None, fbx=tmp_path / "t.fbx")
    with pytest.raises(ExportError, match="retarget"):
        encode_fbx(track, small_head())
    with pytest.raises(ExportError, match="glTF export: .* retarget"):
        build_gltf(track, small_head())
    out, head = prepare_exports(track, small_head())
    assert out.names == SMALL_NAMES
    np.testing.assert_allclose(out.weights[:, 0], track.weights[:, 0])
    assert np.all(out.weights[:, 1:] == 0)
    assert out.head["name"] == "small"


def test_export_command_reexports_json_and_csv(tmp_path: Path, rng: np.random.Generator) -> None:
    from lipsync_studio.cli import main

    src = write_track(smooth_track(SMALL_NAMES, 200, 100.0, rng), tmp_path / "in.json")
    rc = main(
        [
            "export",
            str(src),
            "--json",
            str(tmp_path / "out.json"),
            "--csv",
            str(tmp_path / "out.csv"),
            "--fps",
            "25",
        ]
    )
    assert rc == 0
    out = read_track(tmp_path / "out.json")
    assert out.fps == 25.0 and out.n_frames == 50
    expected = resample_track(read_track(src), 25.0)
    np.testing.assert_allclose(out.weights, expected.weights, atol=1e-6)
    assert read_csv(tmp_path / "out.csv").n_frames == 50
    assert main(["export", str(tmp_path / "nope.json"), "--json", str(tmp_path / "x.json")]) == 2
    assert main(["export", str(src)]) == 2
