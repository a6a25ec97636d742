"""Videos to corpus utterances: one ``<utt>.wav`` and ``<utt>.npz`` per video, in parallel.

The npz holds what ``data.corpus`` reads (``landmarks`` (T, 68, 2) in pixels, ``fps``,
``frame_size``) and the tracker's record: ``det_hits`` and ``det_frames`` (each detection run
and whether it found the face), ``frame_times`` (each decoded frame's presentation time, s) and
``source`` (what was tracked, with which settings), by which a second run skips it. A video's
files are written together or not at all.
"""

from __future__ import annotations

import io
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lipsync_studio.config import REDETECT
from lipsync_studio.errors import LipsyncError, TrackingError, VideoFileError
from lipsync_studio.io.atomic import all_or_nothing, atomic_write, atomic_write_bytes
from lipsync_studio.io.video import VideoReader, probe_video, read_audio_track
from lipsync_studio.pipeline.tracking.sheet import write_contact_sheet
from lipsync_studio.pipeline.tracking.tracker import FaceTrack, FaceTracker

logger = logging.getLogger(__name__)

TRACKER_VERSION = 1
"""Raised when the tracker's output changes, so older outputs are tracked again."""
IRREGULAR_STEP = 0.25
"""A frame step further than this share of a frame from 1/fps makes the video variable-rate."""

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class TrackSummary:
    """What tracking one video gave (or why it failed).

    Attributes
    ----------
    video : Path
    name : utterance name (the video's stem)
    status : "tracked", "skipped" (up to date) or "failed"
    frames : visual frames written
    tracked_share : share of them with points
    jitter : median frame-to-frame movement of a point, px
    error : the reason, when failed
    """

    video: Path
    name: str
    status: str
    frames: int = 0
    tracked_share: float = 0.0
    jitter: float = float("nan")
    error: LipsyncError | None = field(default=None, compare=False)

    def line(self) -> str:
        """One line for the per-file summary."""
        if self.status == "failed":
            return f"skipped: {self.error}"
        state = "up to date" if self.status == "skipped" else "tracked"
        return (
            f"{self.video.name}: {state}, {self.frames} frames, {100 * self.tracked_share:.1f} % tracked, "
            f"median jitter {self.jitter:.2f} px"
        )


def source_signature(video: Path, *, redetect: int) -> str:
    """What an output was made from: the video's path, size and time, and the tracker settings."""
    st = video.stat()
    return f"{video.resolve()}|{st.st_size}|{st.st_mtime_ns}|redetect={redetect}|tracker={TRACKER_VERSION}"


def _summary_of(npz: Path) -> tuple[str, int, float, float] | None:
    """(source, frames, tracked share, jitter) of an existing output, or None if unreadable."""
    try:
        with np.load(npz, allow_pickle=False) as data:
            source = str(data["source"])
            track = FaceTrack(data["landmarks"], data["det_hits"], data["det_frames"])
    except Exception:
        return None
    frames = len(track.landmarks)
    return source, frames, float(track.tracked.mean()) if frames else 0.0, track.jitter()


def to_constant_rate(times: np.ndarray, landmarks: np.ndarray, fps: float) -> np.ndarray:
    """Resample a track at irregular frame times onto frames k / fps, k = 0, 1, ...

    A resampled frame is interpolated linearly between the two decoded frames around it, and
    is NaN when either of them is NaN or it lies outside the decoded frames.

    Parameters
    ----------
    times : np.ndarray [shape=(T,)], increasing presentation times, s
    landmarks : np.ndarray [shape=(T, 68, 2)]
    fps : the output rate

    Returns
    -------
    np.ndarray [shape=(K, 68, 2), float32], K = round(times[-1] * fps) + 1
    """
    grid = np.arange(int(round(times[-1] * fps)) + 1) / fps
    flat = landmarks.reshape(len(landmarks), -1).astype(np.float64)
    right = np.clip(np.searchsorted(times, grid, side="left"), 1, len(times) - 1)
    left = right - 1
    span = np.maximum(times[right] - times[left], 1e-9)
    w = np.clip((grid - times[left]) / span, 0.0, 1.0)[:, None]
    out = (1.0 - w) * flat[left] + w * flat[right]
    # 0 * NaN is NaN: a grid time on a decoded frame takes that frame alone.
    on_left, on_right = np.abs(grid - times[left]) < 1e-6, np.abs(grid - times[right]) < 1e-6
    out[on_left] = flat[left[on_left]]
    out[on_right] = flat[right[on_right]]
    outside = (grid < times[0] - 1e-6) | (grid > times[-1] + 1e-6)
    out[outside] = np.nan
    return out.reshape(len(grid), *landmarks.shape[1:]).astype(np.float32)


def _is_regular(times: np.ndarray, fps: float) -> bool:
    if len(times) < 2:
        return True
    steps = np.diff(times)
    starts_at_zero = abs(times[0]) <= IRREGULAR_STEP / fps
    return starts_at_zero and bool(np.all(np.abs(steps - 1.0 / fps) <= IRREGULAR_STEP / fps))


def _wav_bytes(samples: np.ndarray, rate: int) -> bytes:
    import soundfile as sf

    buf = io.BytesIO()
    sf.write(buf, samples, rate, format="WAV", subtype="PCM_16")
    return buf.getvalue()


def up_to_date(video: Path, out_dir: Path, *, redetect: int, report: bool) -> TrackSummary | None:
    """The summary of ``video``'s outputs in ``out_dir`` when they were made from this very file
    with these settings, else None.

    Raises
    ------
    VideoFileError
        when ``video`` does not exist.
    """
    if not video.is_file():
        raise VideoFileError(f"{video}: no such video file")
    npz, wav, sheet = (out_dir / f"{video.stem}{suffix}" for suffix in (".npz", ".wav", ".png"))
    if not (npz.is_file() and wav.is_file() and (sheet.is_file() or not report)):
        return None
    previous = _summary_of(npz)
    if previous is None or previous[0] != source_signature(video, redetect=redetect):
        return None
    _, frames, share, jitter = previous
    return TrackSummary(video, video.stem, "skipped", frames, share, jitter)


def track_video(
    video: Path, out_dir: Path, *, redetect: int = REDETECT, report: bool = False, force: bool = False
) -> TrackSummary:
    """Track one video into ``out_dir/<stem>.wav`` and ``.npz`` (and ``.png`` with ``report``).

    A ``<stem>.align`` beside the video is copied beside the outputs. Outputs whose ``source``
    matches this video and these settings are left alone (status "skipped") unless ``force``.

    Raises
    ------
    VideoFileError
        for a file that is not a readable video, is cut short, or has no frames or no audio.
    TrackingError
        when no face is found in any frame, or the tracking extra is missing.
    """
    name = video.stem
    npz, wav, sheet = (out_dir / f"{name}{suffix}" for suffix in (".npz", ".wav", ".png"))
    align = video.with_suffix(".align")
    if not force:
        done = up_to_date(video, out_dir, redetect=redetect, report=report)
        if done is not None:
            return done
    signature = source_signature(video, redetect=redetect)
    info = probe_video(video)
    if info.audio_rate is None:
        read_audio_track(info)  # says why, before the long part
    reader = VideoReader(info)
    track = FaceTracker(redetect=redetect).track(reader)
    times = reader.timestamps
    if not track.tracked.any():
        raise TrackingError(
            f"{video}: no face found in any of its {len(track.landmarks)} frames; "
            "film the speaker facing the camera, face well lit and unhidden"
        )
    samples, rate = read_audio_track(info)
    fps = info.fps if info.fps > 0 else 1.0 / float(np.median(np.diff(times)))
    landmarks = track.landmarks.astype(np.float32)
    if not _is_regular(times, fps):
        logger.info("%s: variable frame rate; resampled to %.3f fps by frame times", video, fps)
        landmarks = to_constant_rate(times, landmarks, fps)
    arrays: dict[str, np.ndarray] = {
        "landmarks": landmarks,
        "fps": np.array(fps, dtype=np.float32),
        "frame_size": np.array(info.frame_size, dtype=np.int64),
        "det_hits": track.det_hits,
        "det_frames": track.det_frames,
        "frame_times": times,
        "source": np.array(signature),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    with all_or_nothing():
        atomic_write_bytes(wav, _wav_bytes(samples, rate))
        if align.is_file():
            atomic_write_bytes(out_dir / align.name, align.read_bytes())
        if report:
            write_contact_sheet(info, track.landmarks, sheet)
        atomic_write(npz, lambda fh: np.savez(fh, **arrays))  # type: ignore[arg-type]
    written = FaceTrack(landmarks, track.det_hits, track.det_frames)
    return TrackSummary(
        video, name, "tracked", len(landmarks), float(written.tracked.mean()), written.jitter()
    )


def _job(video: Path, out_dir: Path, redetect: int, report: bool, force: bool) -> TrackSummary:
    try:
        return track_video(video, out_dir, redetect=redetect, report=report, force=force)
    except LipsyncError as exc:
        return TrackSummary(video, video.stem, "failed", error=exc)


def track_many(
    videos: list[Path],
    out_dir: Path,
    *,
    jobs: int = 1,
    redetect: int = REDETECT,
    report: bool = False,
    force: bool = False,
    progress: Progress | None = None,
) -> list[TrackSummary]:
    """Track ``videos`` into the corpus folder ``out_dir`` (created), ``jobs`` at a time.

    A video that fails is reported in its summary (status "failed", with the reason) and leaves
    no output; the others go on. Returns the summaries in the order of ``videos``.

    Raises
    ------
    VideoFileError
        when two videos would make the same utterance name.
    TrackingError
        when the tracking extra is missing (before any work starts).
    """
    from lipsync_studio.pipeline.tracking.tracker import check_available

    check_available()
    seen: dict[str, Path] = {}
    for video in videos:
        if video.stem in seen:
            raise VideoFileError(
                f"{video} and {seen[video.stem]} would both be utterance {video.stem}; rename one"
            )
        seen[video.stem] = video
    results: dict[Path, TrackSummary] = {}
    total = len(videos)
    todo: list[Path] = []
    for video in videos:
        try:
            done = None if force else up_to_date(video, out_dir, redetect=redetect, report=report)
        except LipsyncError as exc:
            done = TrackSummary(video, video.stem, "failed", error=exc)
        if done is None:
            todo.append(video)
        else:
            results[video] = done
    if progress:
        progress(len(results), total)
    if jobs == 1 or len(todo) <= 1:
        for video in todo:
            results[video] = _job(video, out_dir, redetect, report, True)
            if progress:
                progress(len(results), total)
    else:
        from joblib import Parallel, delayed

        workers = min(jobs if jobs > 0 else (os.cpu_count() or 1), len(todo))
        run = Parallel(n_jobs=workers, return_as="generator_unordered")
        for summary in run(delayed(_job)(v, out_dir, redetect, report, True) for v in todo):
            results[summary.video] = summary
            if progress:
                progress(len(results), total)
    return [results[v] for v in videos]
