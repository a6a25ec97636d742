"""`lipsync track`: 68-point tracking of videos into a corpus, and `lipsync train` on videos.

The shared GRID landmark tracks were made with this tracker, so tracking the 18 shared videos
again must give the same points; bad videos each give one line and exit 2 alone, or are skipped
with the reason in a batch, and leave nothing behind.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from shared_data import require_shared

from lipsync_studio.cli import main
from lipsync_studio.io.video import ffmpeg_exe
from lipsync_studio.pipeline.tracking import INSTALL_HINT, load_models, to_constant_rate

GRID_VIDEOS = 18


def _ffmpeg(*args: str) -> None:
    subprocess.run([ffmpeg_exe(), "-y", "-loglevel", "error", *args], check=True)


def _track(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, list[str]]:
    """Run `lipsync track ARGS` in this process: (exit code, stderr lines without bar redraws)."""
    code = main(["track", *args])
    err = capsys.readouterr().err
    lines = [
        ln for ln in err.replace("\r", "\n").splitlines() if ln.strip() and not ln.startswith("tracking:")
    ]
    return code, lines


@pytest.fixture(scope="module")
def grid_videos() -> Path:
    folder = require_shared("grid_s1", "video")
    assert len(list(folder.glob("*.mpg"))) == GRID_VIDEOS
    return folder


@pytest.fixture(scope="module")
def video_folder(grid_videos: Path, grid_utts: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shared videos, linked, each with a copy of its word alignment beside it."""
    folder = tmp_path_factory.mktemp("videos")
    for video in sorted(grid_videos.glob("*.mpg")):
        (folder / video.name).symlink_to(video)
        shutil.copyfile(grid_utts / f"{video.stem}.align", folder / f"{video.stem}.align")
    return folder


@pytest.fixture(scope="module")
def tracked(video_folder: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """`lipsync track` on the 18 videos: (corpus folder, its stderr)."""
    out = tmp_path_factory.mktemp("tracked") / "corpus"
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "track", str(video_folder), "-o", str(out),
         "--jobs", "2"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return out, proc.stderr


@pytest.mark.slow
def test_track_reproduces_shared_landmark_tracks(tracked: tuple[Path, str], grid_utts: Path) -> None:
    out, stderr = tracked
    errors = []
    for npz in sorted(out.glob("*.npz")):
        ours, theirs = np.load(npz), np.load(grid_utts / npz.name)
        assert ours["landmarks"].shape == theirs["landmarks"].shape, npz.name
        assert float(ours["fps"]) == 25.0 and tuple(ours["frame_size"]) == (360, 288)
        # The same detector runs on the same frames and finds the face on each.
        np.testing.assert_array_equal(ours["det_hits"], theirs["det_hits"])
        np.testing.assert_array_equal(ours["det_frames"], np.arange(0, 75, 5))
        errors.append(np.linalg.norm(ours["landmarks"] - theirs["landmarks"], axis=-1).ravel())
        assert (out / f"{npz.stem}.wav").is_file() and (out / f"{npz.stem}.align").is_file()
    assert len(errors) == GRID_VIDEOS
    err = np.concatenate(errors)
    assert np.median(err) <= 0.5
    assert np.mean(err <= 1.0) >= 0.98, f"{100 * np.mean(err <= 1.0):.2f} % of points within 1 px"
    assert stderr.count("100.0 % tracked") == GRID_VIDEOS
    assert f"{GRID_VIDEOS} of {GRID_VIDEOS} videos" in stderr


@pytest.mark.slow
def test_second_run_skips_up_to_date_videos(
    tracked: tuple[Path, str], video_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, _ = tracked
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    code, lines = _track(capsys, str(video_folder), "-o", str(out))
    assert code == 0
    assert sum(": up to date, 75 frames" in ln for ln in lines) == GRID_VIDEOS
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    # Other settings are another tracking: the one video is done again, with its contact sheet.
    one = video_folder / "bbaf2n.mpg"
    code, lines = _track(capsys, str(one), "-o", str(out), "--redetect", "3", "--report")
    assert code == 0 and "tracked, 75 frames" in lines[0]
    with np.load(out / "bbaf2n.npz") as data:
        np.testing.assert_array_equal(data["det_frames"], np.arange(0, 75, 3))
    from PIL import Image

    with Image.open(out / "bbaf2n.png") as sheet:
        assert sheet.size == (4 * 320, 3 * 256)  # 12 frames of 360x288 at 320 px wide


@pytest.mark.slow
def test_train_on_videos_then_convert_held_out(
    tracked: tuple[Path, str], video_folder: Path, tmp_path: Path
) -> None:
    out, _ = tracked
    model = tmp_path / "speaker.npz"
    cli = [sys.executable, "-m", "lipsync_studio.cli"]
    proc = subprocess.run(
        [*cli, "train", str(video_folder), "--tracked", str(out), "-o", str(model), "--hold-out", "0.2",
         "--mixtures", "2", "--aux-mixtures", "2", "--history", "3", "--histories", "3",
         "--methods", "conventional,proposed", "--max-iter", "10", "--jobs", "1"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "holds videos" in proc.stderr and "up to date from an earlier run" in proc.stderr
    from lipsync_studio.io.model_file import load_model

    held_out = load_model(model).meta["held_out"]
    assert 2 <= len(held_out) <= 5
    track_json = tmp_path / "held_out.json"
    proc = subprocess.run(
        [*cli, "convert", str(out / f"{held_out[0]}.wav"), "-o", str(track_json), "--model", str(model)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(track_json.read_text())
    assert abs(len(doc["weights"]) / doc["fps"] - 2.98) < 0.1  # the whole 2.98 s utterance
    assert np.ptp(np.asarray(doc["weights"]), axis=0).max() > 0.05  # the face moves with the speech


BAD_REASONS = {
    "text.mp4": "not a video ffmpeg can read",
    "no_audio.mp4": "has no audio track",
    "no_face.mp4": "no face found in any of its 25 frames",
    "truncated.mp4": "truncated or unfinished",
    "cut_short.mp4": "truncated: ffmpeg decoded",
    "zero_frames.avi": "holds no video frames",
}


@pytest.fixture(scope="module")
def bad_videos(grid_videos: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Bad inputs made with ffmpeg, by what is wrong with them."""
    folder = tmp_path_factory.mktemp("bad")
    grid = str(grid_videos / "bbaf2n.mpg")
    h264 = ("-c:v", "libx264", "-preset", "ultrafast", "-pix_fmt", "yuv420p")
    made = {name: folder / name for name in BAD_REASONS}
    made["text.mp4"].write_text("these are words, not a video\n")
    _ffmpeg("-i", grid, "-an", *h264, str(made["no_audio.mp4"]))
    _ffmpeg("-f", "lavfi", "-i", "testsrc=size=320x240:rate=25:duration=1", "-f", "lavfi",
            "-i", "sine=frequency=220:duration=1", *h264, "-c:a", "aac",
            str(made["no_face.mp4"]))  # fmt: skip
    whole, whole_fast = folder / "whole.mp4", folder / "whole_fast.mp4"
    _ffmpeg("-i", grid, *h264, "-c:a", "aac", str(whole))
    _ffmpeg("-i", grid, *h264, "-c:a", "aac", "-movflags", "+faststart", str(whole_fast))
    # Cut in half: without its index at the end (a recorder stopped), and with it in front.
    made["truncated.mp4"].write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    made["cut_short.mp4"].write_bytes(whole_fast.read_bytes()[: whole_fast.stat().st_size // 2])
    whole.unlink()
    whole_fast.unlink()
    # ffmpeg fails to open an encoder that gets no frame, but the AVI header with both streams is written.
    subprocess.run(
        [ffmpeg_exe(), "-y", "-loglevel", "quiet", "-i", grid, "-frames:v", "0", "-c:v", "mjpeg",
         "-c:a", "aac", str(made["zero_frames.avi"])],
        check=False,
    )  # fmt: skip
    assert made["zero_frames.avi"].stat().st_size > 0
    return made


@pytest.mark.parametrize("name", sorted(BAD_REASONS))
def test_bad_video_alone_is_one_line_and_exit_2(
    name: str, bad_videos: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "corpus"
    code, lines = _track(capsys, str(bad_videos[name]), "-o", str(out))
    assert code == 2
    assert len(lines) == 1 and lines[0].startswith(f"lipsync track: error: {bad_videos[name]}: ")
    assert BAD_REASONS[name] in lines[0]
    assert not out.exists() or not any(out.iterdir())


def test_bad_videos_in_a_batch_are_skipped_with_the_reason(
    bad_videos: dict[str, Path], grid_videos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "corpus"
    good = grid_videos / "bbaf3s.mpg"
    code, lines = _track(capsys, *map(str, bad_videos.values()), str(good), "-o", str(out), "--jobs", "1")
    assert code == 1
    skipped = [ln for ln in lines if "skipped:" in ln]
    assert len(skipped) == len(BAD_REASONS)
    for name, reason in BAD_REASONS.items():
        assert any(name in ln and reason in ln for ln in skipped), name
    assert sorted(p.name for p in out.iterdir()) == ["bbaf3s.npz", "bbaf3s.wav"]


def test_without_the_tracking_extra_one_line_says_how_to_get_it(
    grid_videos: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "dlib", None)  # import dlib now raises ImportError
    load_models.cache_clear()
    try:
        code, lines = _track(capsys, str(grid_videos / "bbaf2n.mpg"), "-o", str(tmp_path / "c"))
    finally:
        load_models.cache_clear()
    assert code == 2 and lines == [f"lipsync track: error: {INSTALL_HINT}"]
    assert "pip install lipsync-studio[tracking]" in INSTALL_HINT


def test_variable_frame_rate_is_resampled_by_timestamps(
    grid_videos: Path, grid_utts: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The first 1.2 s with frames 10-12 and 20 dropped, the others keeping their times: the output
    still has a frame every 1/25 s, the kept ones where they were, the gaps interpolated."""
    vfr = tmp_path / "vfr.mkv"
    dropped = [10, 11, 12, 20]
    keep = "not(" + "+".join(f"eq(n,{n})" for n in dropped) + ")"
    _ffmpeg("-i", str(grid_videos / "bbaf2n.mpg"), "-t", "1.2", "-vf", f"select='{keep}'", "-fps_mode", "vfr",
            "-c:v", "ffv1", "-c:a", "copy", str(vfr))  # fmt: skip
    code, _ = _track(capsys, str(vfr), "-o", str(tmp_path / "c"))
    assert code == 0
    data = np.load(tmp_path / "c" / "vfr.npz")
    kept = np.setdiff1d(np.arange(30), dropped)
    np.testing.assert_allclose(data["frame_times"], kept / 25.0, atol=1e-3)
    ours, theirs = data["landmarks"], np.load(grid_utts / "bbaf2n.npz")["landmarks"]
    assert ours.shape == (30, 68, 2) and float(data["fps"]) == 25.0
    err = np.linalg.norm(ours[kept] - theirs[kept], axis=-1)
    assert np.median(err) <= 0.5
    np.testing.assert_allclose(ours[11], 0.5 * (ours[9] + ours[13]), atol=1e-4)
    np.testing.assert_allclose(ours[20], 0.5 * (ours[19] + ours[21]), atol=1e-4)


def test_large_frames_are_detected_downscaled_and_points_mapped_back(
    grid_videos: Path, grid_utts: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A GRID video's first second scaled 2.5 times to 900x720 and centred in 1280x720: the
    points, mapped back, land where they are in the original (to within its whole-pixel rounding)."""
    hd = tmp_path / "hd.mp4"
    _ffmpeg("-i", str(grid_videos / "bbaf4p.mpg"), "-t", "1", "-vf", "scale=900:720,pad=1280:720:190:0",
            "-c:v", "libx264", "-preset", "ultrafast", "-crf", "16", "-c:a", "aac", str(hd))  # fmt: skip
    code, _ = _track(capsys, str(hd), "-o", str(tmp_path / "c"))
    assert code == 0
    data = np.load(tmp_path / "c" / "hd.npz")
    assert tuple(data["frame_size"]) == (1280, 720)
    back = (data["landmarks"] - np.array([190.0, 0.0])) / 2.5
    assert back.shape == (25, 68, 2)
    err = np.linalg.norm(back - np.load(grid_utts / "bbaf4p.npz")["landmarks"][:25], axis=-1)
    assert np.median(err) <= 1.0 and np.mean(err <= 2.0) >= 0.95


def test_constant_rate_resampling_of_a_known_motion() -> None:
    times = np.array([0.0, 0.04, 0.12, 0.16, 0.28])
    track = np.zeros((5, 68, 2))
    track[..., 0] = (100.0 * times)[:, None]  # x moves 100 px/s
    track[3] = np.nan
    out = to_constant_rate(times, track, 25.0)
    assert out.shape == (8, 68, 2)
    np.testing.assert_allclose(
        out[[0, 1, 2, 3, 7], :, 0], np.array([[0.0, 4.0, 8.0, 12.0, 28.0]]).T.repeat(68, 1)
    )
    assert np.isnan(out[[4, 5, 6]]).all()  # on the NaN frame at 0.16 s, or beside it


def test_frames_without_a_face_are_nan_rows(
    grid_videos: Path, grid_utts: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A test card for 10 frames, 25 frames of a GRID video, then the card for 15 more: the card's
    frames are NaN rows, the detector runs on each of them, and the face is followed in between."""
    clip = tmp_path / "comes_and_goes.mp4"
    card = "testsrc=size=360x288:rate=25:duration={}"
    _ffmpeg("-f", "lavfi", "-i", card.format(0.4), "-i", str(grid_videos / "bbaf5a.mpg"),
            "-f", "lavfi", "-i", card.format(0.6), "-f", "lavfi", "-i", "sine=frequency=200:duration=2",
            "-filter_complex",
            "[1:v]trim=end_frame=25,setpts=PTS-STARTPTS,format=yuv420p[face];[0:v]format=yuv420p[a];"
            "[2:v]format=yuv420p[b];[a][face][b]concat=n=3:v=1:a=0[v]",
            "-map", "[v]", "-map", "3:a", "-c:v", "libx264", "-preset", "ultrafast", "-crf", "10",
            "-c:a", "aac", str(clip))  # fmt: skip
    code, lines = _track(capsys, str(clip), "-o", str(tmp_path / "c"))
    assert code == 0 and "50 frames, 50.0 % tracked" in lines[0]
    data = np.load(tmp_path / "c" / "comes_and_goes.npz")
    tracked = np.isfinite(data["landmarks"]).all(axis=(1, 2))
    np.testing.assert_array_equal(np.flatnonzero(tracked), np.arange(10, 35))
    assert np.isnan(data["landmarks"][~tracked]).all()
    np.testing.assert_array_equal(
        data["det_frames"], np.concatenate([np.arange(0, 11), np.arange(15, 35, 5), np.arange(35, 50)])
    )
    np.testing.assert_array_equal(data["det_hits"], np.r_[[0] * 10, [1] * 5, [0] * 15])
    # The face frames are where the same frames of the original put them.
    err = np.linalg.norm(
        data["landmarks"][10:35] - np.load(grid_utts / "bbaf5a.npz")["landmarks"][:25], axis=-1
    )
    assert np.median(err) <= 1.0
