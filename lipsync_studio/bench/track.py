"""Tracking speed for `lipsync bench --track`: frames per second in one process, at the GRID
resolution (360x288) and at 1280x720 (GRID videos scaled up by ffmpeg in a temporary folder)."""

from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from lipsync_studio.errors import LipsyncError

BENCH_VIDEOS = ("bbaf2n", "bbaf3s", "bbaf4p")
HD_FILTER = "scale=900:720,pad=1280:720:190:0"
"""GRID's 5:4 frame made 720 pixels tall and centred in 1280x720, so the face keeps its shape."""


def _frames_per_second(video: Path, out_dir: Path) -> tuple[float, float]:
    """(tracker alone on decoded frames, the whole of track_video) in frames per second."""
    from lipsync_studio.io.video import VideoReader, probe_video
    from lipsync_studio.pipeline.tracking import FaceTracker, track_video

    info = probe_video(video)
    frames = [f.copy() for f in VideoReader(info)]
    start = time.perf_counter()
    FaceTracker().track(frames)
    tracker = len(frames) / (time.perf_counter() - start)
    start = time.perf_counter()
    summary = track_video(video, out_dir, force=True)
    whole = summary.frames / (time.perf_counter() - start)
    return tracker, whole


def track_bench() -> dict[str, Any]:
    """``track_fps``: frames tracked per second per process, by frame size; ``track_video_fps``:
    the same for the whole of ``lipsync track`` on one file (decode, track, audio, write)."""
    from lipsync_studio.io.video import ffmpeg_exe
    from lipsync_studio.pipeline.tracking import load_models
    from lipsync_studio.resources import shared_data_dir

    load_models()
    folder = shared_data_dir() / "grid_s1" / "video"
    sources = [folder / f"{name}.mpg" for name in BENCH_VIDEOS]
    missing = [p for p in sources if not p.is_file()]
    if missing:
        raise LipsyncError(f"{missing[0]}: not found; set LIPSYNC_DATA to the folder holding grid_s1/")
    figures: dict[str, dict[str, float]] = {"track_fps": {}, "track_video_fps": {}}
    with tempfile.TemporaryDirectory(prefix="lipsync-track-bench-") as tmp:
        tmp_dir = Path(tmp)
        hd: list[Path] = []
        for src in sources:
            dest = tmp_dir / f"{src.stem}_720p.mp4"
            subprocess.run(
                [ffmpeg_exe(), "-y", "-loglevel", "error", "-i", str(src), "-vf", HD_FILTER,
                 "-c:v", "libx264", "-preset", "veryfast", "-crf", "18", "-c:a", "aac", str(dest)],
                check=True,
            )  # fmt: skip
            hd.append(dest)
        for label, videos in (("360x288", sources), ("1280x720", hd)):
            rates = [_frames_per_second(v, tmp_dir) for v in videos]
            figures["track_fps"][label] = round(len(rates) / sum(1.0 / r for r, _ in rates), 1)
            figures["track_video_fps"][label] = round(len(rates) / sum(1.0 / w for _, w in rates), 1)
    return dict(figures)
