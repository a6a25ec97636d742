"""Videos as a corpus: where a tracked corpus is kept, bringing it up to date (tracking the videos
that changed, dropping those taken out), and the speaker's corpus that `lipsync adapt --video`
and the app's File > New speaker > Adapt both start from (``speaker_corpus``)."""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Callable
from pathlib import Path

from lipsync_studio.errors import ParameterError, TrackingError
from lipsync_studio.pipeline.tracking.videos import TrackSummary

logger = logging.getLogger(__name__)

TrackVideos = Callable[[list[Path], Path], list[TrackSummary]]
"""track(videos, corpus_dir) -> a summary per video (tracked, up to date, or failed and why)."""
Progress = Callable[[str, int, int], None]
"""progress(stage, done, total)."""

CORPUS_SUFFIXES = (".wav", ".npz", ".png", ".align")


def is_video_folder(path: Path) -> bool:
    """True for a folder of videos with no corpus (``.npz``) in it."""
    from lipsync_studio.io.video import VIDEO_SUFFIXES

    if not path.is_dir() or any(path.glob("*.npz")):
        return False
    return any(p.suffix.lower() in VIDEO_SUFFIXES for p in path.iterdir())


def _cache_folder(name: str, key: str) -> Path:
    import platformdirs

    digest = hashlib.sha1(key.encode("utf-8")).hexdigest()[:10]
    cache = Path(platformdirs.user_cache_dir("lipsync-studio", appauthor=False))
    return cache / "tracked" / f"{name}-{digest}"


def tracked_corpus_dir(videos: Path) -> Path:
    """Where the corpus tracked from the folder ``videos`` is kept: the user cache, one folder
    per video folder (its name and a hash of its full path)."""
    return _cache_folder(videos.name, str(videos.resolve()))


def tracked_videos_dir(videos: list[Path]) -> Path:
    """Where a set of videos given one by one is tracked: the user cache, keyed by their paths."""
    return _cache_folder("adapt", "\n".join(sorted(str(v.resolve()) for v in videos)))


def prune_corpus(corpus_dir: Path, videos: list[Path]) -> None:
    """Remove the utterances of ``corpus_dir`` that none of ``videos`` makes, so the corpus
    mirrors its videos (a video taken out of the folder leaves the corpus too)."""
    stems = {v.stem for v in videos}
    for old in corpus_dir.iterdir():
        if old.suffix in CORPUS_SUFFIXES and old.stem not in stems:
            old.unlink()


def track_one_by_one(
    videos: list[Path],
    out: Path,
    *,
    progress: Progress | None = None,
    should_stop: Callable[[], None] | None = None,
    **options: object,
) -> list[TrackSummary]:
    """Track ``videos`` into ``out`` one at a time (a video is the unit of progress and of
    stopping), reporting ``progress("tracking", done, total)``; a video that fails is logged and
    summarised with its reason, and the rest go on.

    Parameters
    ----------
    should_stop : called before each video; raises to stop
    options : ``track_many``'s (``redetect``, ``report``, ``force``)
    """
    from lipsync_studio.pipeline.tracking.videos import track_many

    summaries: list[TrackSummary] = []
    if progress:
        progress("tracking", 0, len(videos))
    for i, video in enumerate(videos):
        if should_stop is not None:
            should_stop()
        summaries += track_many([video], out, jobs=1, **options)  # type: ignore[arg-type]
        if summaries[-1].error is not None:
            logger.warning("%s", summaries[-1].error)
        if progress:
            progress("tracking", i + 1, len(videos))
    return summaries


def require_tracked(summaries: list[TrackSummary], what: str) -> None:
    """Raise ``TrackingError`` naming every reason when none of ``summaries`` was tracked."""
    if summaries and all(s.status == "failed" for s in summaries):
        reasons = "; ".join(str(s.error) for s in summaries)
        raise TrackingError(f"{what}: none of the videos could be tracked: {reasons}")


def track_quietly(videos: list[Path], out: Path) -> list[TrackSummary]:
    """The default ``TrackVideos``: two at a time, no output."""
    from lipsync_studio.pipeline.tracking.videos import track_many

    return track_many(videos, out, jobs=2)


def corpus_from_videos(path: Path, *, cache: Path | None = None, track: TrackVideos | None = None) -> Path:
    """The corpus for ``path``: ``path`` itself, or for a folder of videos the corpus tracked
    from them (in ``cache``, or :func:`tracked_corpus_dir`), tracking what is not up to date.

    Parameters
    ----------
    path : a corpus folder, or a folder of videos
    cache : where the videos' corpus is kept
    track : tracks the videos into the corpus folder (the CLI's shows a progress bar and a line
        per video; by default they are tracked silently)

    Raises
    ------
    TrackingError
        when no video of the folder could be tracked (with each reason), or the tracking extra
        is missing.
    """
    from lipsync_studio.io.video import find_videos

    if not is_video_folder(path):
        return path
    out = cache if cache is not None else tracked_corpus_dir(path)
    videos = find_videos([path])
    require_tracked((track or track_quietly)(videos, out), str(path))
    prune_corpus(out, videos)
    return out


def speaker_corpus(
    inputs: list[Path], *, cache: Path | None = None, track: TrackVideos | None = None
) -> Path:
    """The tracked corpus of one speaker's ``inputs``: a corpus folder as it is, one folder of
    videos tracked into its cache as `lipsync train` does, or videos (and folders of them)
    tracked together into ``cache`` (default :func:`tracked_videos_dir`).

    Raises
    ------
    ParameterError
        when ``inputs`` hold no video.
    VideoFileError
        when a path does not exist, or a folder holds neither videos nor a corpus.
    TrackingError
        when none of the videos could be tracked (with each reason), or the tracking extra is
        missing (with the command that installs it).
    """
    from lipsync_studio.io.video import find_videos

    if len(inputs) == 1 and inputs[0].is_dir():
        if is_video_folder(inputs[0]) or any(inputs[0].glob("*.npz")):
            return corpus_from_videos(inputs[0], cache=cache, track=track)
    videos = find_videos(inputs)
    if not videos:
        raise ParameterError(f"no videos in {', '.join(map(str, inputs))}; give videos of the speaker")
    out = cache if cache is not None else tracked_videos_dir(videos)
    require_tracked((track or track_quietly)(videos, out), ", ".join(map(str, inputs)))
    return out
