"""`lipsync track VIDEO_OR_FOLDER... -o CORPUS_DIR [--jobs N] [--redetect 5] [--report]`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from lipsync_studio.config import REDETECT, TRACK_JOBS
from lipsync_studio.errors import ParameterError

if TYPE_CHECKING:
    from lipsync_studio.pipeline.tracking import TrackSummary
    from lipsync_studio.pipeline.tracking.corpus import TrackVideos


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "track",
        help="track 68 facial points in videos and write a corpus (needs lipsync-studio[tracking])",
    )
    p.add_argument("videos", nargs="+", type=Path, help="video files, or folders of them")
    p.add_argument("-o", "--output", required=True, type=Path, help="corpus folder to write (created)")
    p.add_argument(
        "--jobs",
        type=int,
        default=TRACK_JOBS,
        help=f"videos tracked at once (0: one per core; default {TRACK_JOBS})",
    )
    p.add_argument(
        "--redetect",
        type=int,
        default=REDETECT,
        help=f"run the face detector every N frames, track in between (default {REDETECT})",
    )
    p.add_argument(
        "--report", action="store_true", help="also write <utt>.png, a contact sheet of the points"
    )
    p.add_argument("--force", action="store_true", help="track again even where the outputs are up to date")
    p.set_defaults(run=run)


def track_videos(
    videos: list[Path],
    output: Path,
    *,
    jobs: int = TRACK_JOBS,
    redetect: int = REDETECT,
    report: bool = False,
    force: bool = False,
    command: str = "track",
) -> list[TrackSummary]:
    """Track ``videos`` into ``output`` with a progress bar and a per-file summary on stderr.

    A single video that fails raises its error; in a batch it is reported and skipped.

    Returns
    -------
    list of TrackSummary, one per video: tracked, up to date, or failed and why
    """
    from lipsync_studio.commands.common import progress_bar
    from lipsync_studio.pipeline.tracking import FaceTracker, track_many

    if jobs < 0:
        raise ParameterError(f"--jobs must be 0 (one per core) or more, got {jobs}")
    FaceTracker(redetect=redetect)
    if len(videos) == 1:
        # One video: no bar, and its failure is the command's one-line error.
        summaries = track_many(videos, output, redetect=redetect, report=report, force=force)
        if summaries[0].error is not None:
            raise summaries[0].error
    else:
        with progress_bar("tracking", "video") as update:
            summaries = track_many(
                videos, output, jobs=jobs, redetect=redetect, report=report, force=force, progress=update
            )
    for summary in summaries:
        print(f"lipsync {command}: {summary.line()}", file=sys.stderr)
    failed = sum(s.status == "failed" for s in summaries)
    unchanged = sum(s.status == "skipped" for s in summaries)
    note = f" ({unchanged} up to date from an earlier run)" if unchanged else ""
    print(
        f"lipsync {command}: {len(summaries) - failed} of {len(summaries)} videos in "
        f"{output.resolve()}{note}",
        file=sys.stderr,
    )
    return summaries


def corpus_from_videos(
    path: Path, *, cache: Path | None = None, jobs: int = TRACK_JOBS, command: str = "train"
) -> Path:
    """``pipeline.tracking.corpus_from_videos`` with the command's progress bar and lines."""
    from lipsync_studio.pipeline.tracking.corpus import corpus_from_videos as from_videos
    from lipsync_studio.pipeline.tracking.corpus import is_video_folder, tracked_corpus_dir

    if is_video_folder(path):
        out = cache if cache is not None else tracked_corpus_dir(path)
        print(f"lipsync {command}: {path} holds videos; tracking them into {out}", file=sys.stderr)

    return from_videos(path, cache=cache, track=command_tracker(jobs=jobs, command=command))


def command_tracker(*, jobs: int, command: str) -> TrackVideos:
    """``track_videos`` as a ``pipeline.tracking.corpus.TrackVideos``: a bar and a line per video."""

    def track(videos: list[Path], out: Path) -> list[TrackSummary]:
        return track_videos(videos, out, jobs=jobs, command=command)

    return track


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.io.video import find_videos

    videos = find_videos(list(args.videos))
    summaries = track_videos(
        videos, args.output, jobs=args.jobs, redetect=args.redetect, report=args.report, force=args.force
    )
    failed = sum(s.status == "failed" for s in summaries)
    done = len(summaries) - failed
    if failed:
        return 2 if done == 0 else 1
    return 0
