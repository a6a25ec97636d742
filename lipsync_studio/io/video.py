"""Video files through the ffmpeg that ``imageio-ffmpeg`` ships: metadata, frames with their
real timestamps, and the audio track.

Frames are decoded with ``-fps_mode passthrough`` so ffmpeg neither drops nor duplicates any to
reach a constant rate, and each frame's presentation time comes from the ``showinfo`` filter on
the same decode; a variable-frame-rate phone video keeps its true timing. The audio track is
mixed to mono at its own rate and padded with silence at the start when it begins after the
video, so sample 0 and frame time 0 are the same instant.
"""

from __future__ import annotations

import logging
import re
import subprocess
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lipsync_studio.errors import VideoFileError

logger = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".mkv", ".webm", ".avi", ".mpg", ".mpeg")
"""Suffixes a folder is searched for; any file ffmpeg reads may be named explicitly."""

MIN_DECODED_SHARE = 0.8
"""Frames decoded up to less than this share of the header's duration mean a cut-off file (the
duration is the longest stream's, and audio may run on a little after the last frame)."""

_PTS = re.compile(r"\bn:\s*(\d+)\s+pts:\s*(-?\d+)\s+pts_time:\s*(-?[0-9.eE+-]+)")
_DURATION = re.compile(r"Duration:\s*(\d+):(\d+):(\d+(?:\.\d+)?)")
_SIZE = re.compile(r"\b(\d{2,5})x(\d{2,5})\b")
_FPS = re.compile(r"([0-9.]+)k?\s+fps\b")
_TBR = re.compile(r"([0-9.]+)k?\s+tbr\b")
_HZ = re.compile(r"(\d+)\s+Hz\b")
_ROTATION = re.compile(r"rotation of\s+(-?[0-9.]+)\s+degrees")


def ffmpeg_exe() -> str:
    """The ffmpeg binary of ``imageio-ffmpeg``."""
    import imageio_ffmpeg

    return str(imageio_ffmpeg.get_ffmpeg_exe())


@dataclass(frozen=True)
class VideoInfo:
    """What a video's header says.

    Attributes
    ----------
    path : Path
    frame_size : (width, height) of the decoded frames in pixels, after any rotation
    fps : the container's frame rate (the average rate of a variable-rate video)
    duration : seconds, or 0.0 when the header does not say
    audio_rate : sample rate of the first audio track, or None when there is none
    """

    path: Path
    frame_size: tuple[int, int]
    fps: float
    duration: float
    audio_rate: int | None


def _last_line(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    return lines[-1] if lines else "no message"


def probe_video(path: str | Path) -> VideoInfo:
    """Read a video's header with ffmpeg.

    Raises
    ------
    VideoFileError
        when the file is missing, is not a video ffmpeg can read, or has no video stream.
    """
    path = Path(path)
    if not path.is_file():
        raise VideoFileError(f"{path}: no such video file")
    proc = subprocess.run(
        [ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(path)],
        capture_output=True,
        text=True,
        errors="replace",
    )
    text = proc.stderr
    with path.open("rb") as fh:
        head = fh.read(12)
    if "moov atom not found" in text and head[4:8] == b"ftyp":
        raise VideoFileError(
            f"{path}: truncated or unfinished: its index (moov atom) is missing; copy the file again "
            "or let the recorder finish writing it"
        )
    if "Stream #" not in text:
        reason = "it is empty" if path.stat().st_size == 0 else "Invalid data" in text and "unknown format"
        raise VideoFileError(
            f"{path}: not a video ffmpeg can read ({reason or 'no streams'}); "
            "check that the file is complete and really a video"
        )
    video_lines = [ln for ln in text.splitlines() if "Stream #" in ln and "Video:" in ln]
    audio_lines = [ln for ln in text.splitlines() if "Stream #" in ln and "Audio:" in ln]
    if not video_lines:
        raise VideoFileError(f"{path}: holds no video stream (audio only?); give a video of the face")
    line = video_lines[0].split("Video:", 1)[1]
    size = _SIZE.search(line)
    if size is None:
        raise VideoFileError(f"{path}: ffmpeg reports no frame size for its video stream")
    width, height = int(size.group(1)), int(size.group(2))
    rotation = _ROTATION.search(text)
    if rotation is not None and round(abs(float(rotation.group(1)))) % 180 == 90:
        # ffmpeg turns phone videos upright while decoding, so the frames come out transposed.
        width, height = height, width
    rate = _FPS.search(line) or _TBR.search(line)
    fps = float(rate.group(1)) if rate else 0.0
    duration = _DURATION.search(text)
    seconds = (
        int(duration.group(1)) * 3600 + int(duration.group(2)) * 60 + float(duration.group(3))
        if duration
        else 0.0
    )
    audio_rate = None
    if audio_lines:
        hz = _HZ.search(audio_lines[0])
        audio_rate = int(hz.group(1)) if hz else None
    return VideoInfo(path=path, frame_size=(width, height), fps=fps, duration=seconds, audio_rate=audio_rate)


class VideoReader:
    """Decode every frame of a video as RGB, in presentation order.

    Iterate for frames, each ``np.ndarray [shape=(height, width, 3), uint8]``; after the last
    one, :attr:`timestamps` holds each frame's presentation time in seconds. A decode that
    failed, was cut short or gave no frame raises ``VideoFileError`` at the end of the
    iteration, so a caller never keeps a partial result by mistake.

    Parameters
    ----------
    info : the video's header, from :func:`probe_video`
    """

    def __init__(self, info: VideoInfo) -> None:
        self.info = info
        self.timestamps = np.zeros(0)
        self.frames_read = 0

    def __iter__(self) -> Iterator[np.ndarray]:
        width, height = self.info.frame_size
        frame_bytes = width * height * 3
        cmd = [
            ffmpeg_exe(), "-hide_banner", "-nostdin", "-loglevel", "info", "-i", str(self.info.path),
            "-map", "0:v:0", "-vf", "showinfo", "-fps_mode", "passthrough",
            "-f", "rawvideo", "-pix_fmt", "rgb24", "-",
        ]  # fmt: skip
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        assert proc.stdout is not None and proc.stderr is not None
        stderr_lines: list[str] = []
        stderr = proc.stderr

        def drain() -> None:
            for raw in stderr:
                stderr_lines.append(raw.decode("utf-8", "replace"))

        reader = threading.Thread(target=drain, daemon=True)
        reader.start()
        count = 0
        finished = False
        try:
            while True:
                buf = proc.stdout.read(frame_bytes)
                if len(buf) < frame_bytes:
                    break
                count += 1
                yield np.frombuffer(buf, dtype=np.uint8).reshape(height, width, 3)
            finished = True
        finally:
            if not finished:
                proc.kill()
            proc.stdout.close()
            proc.wait()
            reader.join(timeout=10)
        self.frames_read = count
        self._check(proc.returncode, "".join(stderr_lines), count)

    def _check(self, returncode: int, log: str, count: int) -> None:
        path = self.info.path
        times = np.array([float(m.group(3)) for m in _PTS.finditer(log)], dtype=np.float64)
        if count == 0:
            raise VideoFileError(f"{path}: holds no video frames; record again or give another file")
        if returncode != 0:
            raise VideoFileError(f"{path}: ffmpeg could not decode it ({_last_line(log)})")
        if len(times) != count:
            logger.warning(
                "%s: %d timestamps for %d frames; assuming a constant rate", path, len(times), count
            )
            fps = self.info.fps or 25.0
            times = np.arange(count) / fps
        # By time, not by count: a variable-rate video has fewer frames than duration * fps.
        step = 1.0 / self.info.fps if self.info.fps > 0 else 0.0
        decoded = float(times[-1]) + step
        if self.info.duration > 0 and decoded < MIN_DECODED_SHARE * self.info.duration:
            raise VideoFileError(
                f"{path}: truncated: ffmpeg decoded {count} frames, {decoded:.2f} s of the "
                f"{self.info.duration:.2f} s its header promises; copy the file again"
            )
        self.timestamps = times


def read_audio_track(info: VideoInfo) -> tuple[np.ndarray, int]:
    """The first audio track, mixed to mono at its own rate.

    Returns
    -------
    samples : np.ndarray [shape=(n,), int16]; sample 0 is at video time 0 (silence is put in
        front of a track that starts late)
    rate : int, samples per second

    Raises
    ------
    VideoFileError
        when the video has no audio track, or the track holds no samples.
    """
    path = info.path
    if info.audio_rate is None:
        raise VideoFileError(
            f"{path}: has no audio track; a training video needs its speech recorded with it"
        )
    cmd = [
        ffmpeg_exe(), "-hide_banner", "-nostdin", "-loglevel", "error", "-i", str(path),
        "-map", "0:a:0", "-vn", "-ac", "1", "-af", "aresample=async=1:first_pts=0",
        "-f", "s16le", "-acodec", "pcm_s16le", "-",
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True)
    if proc.returncode != 0:
        raise VideoFileError(
            f"{path}: ffmpeg could not decode its audio track "
            f"({_last_line(proc.stderr.decode('utf-8', 'replace'))})"
        )
    samples = np.frombuffer(proc.stdout, dtype="<i2").astype(np.int16)
    if samples.size == 0:
        raise VideoFileError(f"{path}: its audio track holds no samples")
    return samples, int(info.audio_rate)


def find_videos(paths: list[Path]) -> list[Path]:
    """Videos named, and the videos (by suffix) inside folders named, sorted within each folder.

    Raises
    ------
    VideoFileError
        when a path does not exist or a folder holds no video.
    """
    found: list[Path] = []
    for path in paths:
        if path.is_dir():
            inside = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
            if not inside:
                raise VideoFileError(
                    f"{path}: holds no video ({', '.join(VIDEO_SUFFIXES)}); give a folder of videos"
                )
            found.extend(inside)
        elif path.exists():
            found.append(path)
        else:
            raise VideoFileError(f"{path}: no such file or folder")
    return found
