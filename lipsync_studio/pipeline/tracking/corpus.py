"""A folder of videos as a training corpus: where its tracked corpus is kept, and bringing that
corpus up to date (tracking the videos that changed, dropping those taken out)."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

from lipsync_studio.errors import TrackingError

TrackVideos = Callable[[list[Path], Path], int]
"""track(videos, corpus_dir) -> how many videos were tracked or already up to date."""

CORPUS_SUFFIXES = (".wav", ".npz", ".png", ".align")


def is_video_folder(path: Path) -> bool:
    """True for a folder of videos with no corpus (``.npz``) in it."""
    from lipsync_studio.io.video import VIDEO_SUFFIXES

    if not path.is_dir() or any(path.glob("*.npz")):
        return False
    return any(p.suffix.lower() in VIDEO_SUFFIXES for p in path.iterdir())


def tracked_corpus_dir(videos: Path) -> Path:
    """Where the corpus tracked from the folder ``videos`` is kept: the user cache, one folder
    per video folder (its name and a hash of its full path)."""
    import platformdirs

    key = hashlib.sha1(str(videos.resolve()).encode("utf-8")).hexdigest()[:10]
    return (
        Path(platformdirs.user_cache_dir("lipsync-studio", appauthor=False))
        / "tracked"
        / f"{videos.name}-{key}"
    )


def prune_corpus(corpus_dir: Path, videos: list[Path]) -> None:
    """Remove the utterances of ``corpus_dir`` that none of ``videos`` makes, so the corpus
    mirrors its videos (a video taken out of the folder leaves the corpus too)."""
    stems = {v.stem for v in videos}
    for old in corpus_dir.iterdir():
        if old.suffix in CORPUS_SUFFIXES and old.stem not in stems:
            old.unlink()


def _track_quietly(videos: list[Path], out: Path) -> int:
    from lipsync_studio.pipeline.tracking.videos import track_many

    return sum(s.status != "failed" for s in track_many(videos, out, jobs=2))


def corpus_from_videos(path: Path, *, cache: Path | None = None, track: TrackVideos | None = None) -> Path:
    """The corpus for ``path``: ``path`` itself, or for a folder of videos the corpus tracked
    from them (in ``cache``, or :func:`tracked_corpus_dir`), tracking what is not up to date.

    Parameters
    ----------
    path : a corpus folder, or a folder of videos
    cache : where the videos' corpus is kept
    track : tracks the videos into the corpus folder and returns how many it has (the CLI's
        shows a progress bar and a line per video; by default they are tracked silently)

    Raises
    ------
    TrackingError
        when no video of the folder could be tracked.
    """
    from lipsync_studio.io.video import find_videos

    if not is_video_folder(path):
        return path
    out = cache if cache is not None else tracked_corpus_dir(path)
    videos = find_videos([path])
    done = (track or _track_quietly)(videos, out)
    if done == 0:
        raise TrackingError(f"{path}: none of its videos could be tracked (reasons above)")
    prune_corpus(out, videos)
    return out
