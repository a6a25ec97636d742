"""Weight tracks without external readers: resampling, the JSON track and its schema, channel
names and name maps, atomic writes, and `lipsync export`."""

from __future__ import annotations

import errno
import json
import tempfile
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from export_helpers import smooth_track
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
    write_exports,
    write_track,
)
from lipsync_studio.io.export.json_track import track_schema, validate_document
from lipsync_studio.io.export.name_map import arkit_name, read_name_map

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
