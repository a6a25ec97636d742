"""A model adapted to a new speaker from about 1-5 minutes of their video, kept as a voice file.

``adapt_from_videos`` is the chain `lipsync adapt --video` and the app's File > New speaker >
Adapt share: the speaker's tracked corpus (``tracking.corpus.speaker_corpus``: a corpus folder
as it is, videos tracked into the user cache), read, then the audio and visual sides of every
GMM adapted (``calibration.calibrate_from_corpus``).

``adapt_speaker_in_child`` runs that chain in a child process (``child_job``), as the app's
other long jobs do: tracking and the adaptation hold the GIL for long stretches, and Cancel
terminates the child at once. The parent writes the calibration as ``<data>/voices/<name>.npz``
(never over another voice) and reads it back, so what the app makes active is what the file
gives; a cancelled or failed run writes nothing there.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lipsync_studio.core.adapt import REGRESSION_RELEVANCE
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.errors import AdaptCancelled, ParameterError
from lipsync_studio.pipeline.child_job import raise_child_error, run_in_child
from lipsync_studio.pipeline.new_speaker import clean_name, data_root
from lipsync_studio.pipeline.tracking.corpus import TrackVideos
from lipsync_studio.pipeline.tracking.videos import TrackSummary

STAGES: tuple[str, ...] = ("tracking", "reading corpus", "adapting", "saving")
"""The stages ``progress`` reports, in order."""

Progress = Callable[[str, int, int], None]
"""progress(stage, done, total), stage one of ``STAGES``."""


@dataclass(frozen=True)
class AdaptResult:
    """What ``adapt_speaker_in_child`` made.

    Attributes
    ----------
    name : the speaker's name, the voice file's stem
    voice_path : the voice file written
    adapted : the model calibrated as the voice file gives it (``io.voice_file.load_voice``)
    corpus_dir : the tracked corpus it was adapted on
    skipped : one line per video that could not be tracked, naming it and why
    seconds : wall time of the whole run
    """

    name: str
    voice_path: Path
    adapted: AudioVisualModel
    corpus_dir: Path
    skipped: list[str] = field(default_factory=list)
    seconds: float = 0.0


def voices_dir(data_dir: Path | None = None) -> Path:
    """Where the voices the app adapts are kept (beside ``models/`` and ``speakers/``)."""
    return data_root(data_dir) / "voices"


def check_voice_name(name: str, *, data_dir: Path | None = None) -> str:
    """``name`` stripped, if it can name a new voice file (``new_speaker.clean_name``) that does
    not exist yet.

    Raises
    ------
    ParameterError
        naming what is wrong with it, or the voice that has the name already.
    """
    name = clean_name(name)
    path = voices_dir(data_dir) / f"{name}.npz"
    if path.exists():
        raise ParameterError(
            f"a voice named {name!r} exists already ({path}); choose another name, or open it "
            "with Voice > Load voice"
        )
    return name


def default_name(inputs: Sequence[Path]) -> str:
    """A speaker's name from what was given: the folder's name, one video's name, or the name of
    the folder the videos share ("" when they share none)."""
    paths = [Path(p) for p in inputs]
    if len(paths) == 1:
        return paths[0].name if paths[0].is_dir() else paths[0].stem
    parents = {p.parent for p in paths}
    return parents.pop().name if len(parents) == 1 else ""


def adapt_from_videos(
    model: AudioVisualModel,
    inputs: Sequence[Path],
    *,
    cache: Path | None = None,
    track: TrackVideos | None = None,
    speaker: str | None = None,
    relevance: float = REGRESSION_RELEVANCE,
    progress: Progress | None = None,
) -> AudioVisualModel:
    """``model`` adapted to the speaker of ``inputs``: voice and face (eq. 3-11's GMMs, MAP).

    Parameters
    ----------
    model : the loaded model as trained (a landmarks model)
    inputs : videos of the speaker, folders of them, or a corpus folder tracked already
    cache : where the videos are tracked (default: the user cache, as `lipsync train` does)
    track : how the videos are tracked (``tracking.corpus.TrackVideos``; default quietly)
    speaker : the speaker's name, kept in the calibration's description
    relevance : the MAP relevance of each mixture's regression
    progress : progress(stage, done, total) for "reading corpus" and "adapting" (tracking is
        reported by ``track``; for a corpus folder, tracked before, as "tracking" done)

    Raises
    ------
    TrackingError
        when no video could be tracked (each reason given), or dlib is missing (the command
        that installs it given).
    ParameterError
        with too little speech (less than ``core.adapt.MIN_SECONDS``).
    VideoFileError, CorpusError
        naming the file and what to do.
    """
    from lipsync_studio.data.corpus import read_corpus
    from lipsync_studio.pipeline.calibration import calibrate_from_corpus
    from lipsync_studio.pipeline.tracking.corpus import speaker_corpus, track_quietly

    paths = [Path(p) for p in inputs]
    tracked: list[int] = []

    def tracking(videos: list[Path], out: Path) -> list[TrackSummary]:
        tracked.append(len(videos))
        return (track or track_quietly)(videos, out)

    corpus_dir = speaker_corpus(paths, cache=cache, track=tracking)

    def stage(name: str) -> Callable[[int, int], None] | None:
        return None if progress is None else (lambda done, total: progress(name, done, total))

    corpus = read_corpus(corpus_dir, feature_config=model.feature_config, progress=stage("reading corpus"))
    if progress and not tracked:
        # A corpus folder given as it is: its videos were tracked before.
        progress("tracking", len(corpus.utterances), len(corpus.utterances))
    info: dict[str, Any] = {"videos": len(corpus.utterances), "source": ", ".join(map(str, paths))}
    if speaker:
        info["speaker"] = speaker
    return calibrate_from_corpus(model, corpus, relevance=relevance, info=info, progress=stage("adapting"))


def adapt_speaker_in_child(
    model: AudioVisualModel,
    inputs: Sequence[Path],
    name: str,
    *,
    data_dir: Path | None = None,
    cache: Path | None = None,
    relevance: float = REGRESSION_RELEVANCE,
    progress: Progress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> AdaptResult:
    """``adapt_from_videos`` done by a child process, the result kept as a voice file.

    The child tracks (one video at a time), reads and adapts; this process only waits on its
    pipe, then writes ``<data>/voices/<name>.npz`` and reads it back. Cancelling
    (``should_stop`` turning True, polled every ``child_job.POLL_SECONDS``) terminates the child
    at once and raises ``AdaptCancelled``, with no voice file written; errors in the child are
    raised here as the same ``LipsyncError`` subclass with its message.

    Raises
    ------
    ParameterError
        for a name that cannot name a voice file or names one that exists (before any work).
    """
    from lipsync_studio.io.voice_file import load_voice, save_voice

    start = time.perf_counter()
    name = check_voice_name(name, data_dir=data_dir)
    spec: dict[str, Any] = {
        "model": model,
        "inputs": [str(p) for p in inputs],
        "name": name,
        "cache": str(cache) if cache is not None else None,
        "relevance": float(relevance),
    }

    def cancelled() -> AdaptCancelled:
        return AdaptCancelled(f"adapting to {name!r} was cancelled; no voice was kept")

    outcome = run_in_child(
        _adapt_job,
        spec,
        name="lipsync-adapt",
        what=f"adapting to {name!r}",
        progress=progress,
        should_stop=should_stop,
        cancelled=cancelled,
    )
    raise_child_error(outcome)
    if should_stop is not None and should_stop():
        raise cancelled()
    if progress:
        progress("saving", 0, 1)
    # Checked again: another voice may have taken the name while the child worked.
    path = voices_dir(data_dir) / f"{check_voice_name(name, data_dir=data_dir)}.npz"
    save_voice(path, outcome["adapted"], base=model)
    adapted = load_voice(path, model)
    if progress:
        progress("saving", 1, 1)
    return AdaptResult(
        name=name,
        voice_path=path,
        adapted=adapted,
        corpus_dir=Path(str(adapted.meta["voice"].get("corpus", ""))),
        skipped=list(outcome["skipped"]),
        seconds=time.perf_counter() - start,
    )


def _adapt_job(spec: dict[str, Any], progress: Progress) -> dict[str, Any]:
    """The child's job (``child_job.run_in_child``): ``adapt_from_videos`` as ``spec`` says."""
    from lipsync_studio.pipeline.tracking.corpus import track_one_by_one

    skipped: list[str] = []

    def track(videos: list[Path], out: Path) -> list[TrackSummary]:
        summaries = track_one_by_one(videos, out, progress=progress)
        skipped.extend(str(s.error) for s in summaries if s.error is not None)
        return summaries

    adapted = adapt_from_videos(
        spec["model"],
        [Path(p) for p in spec["inputs"]],
        cache=Path(spec["cache"]) if spec["cache"] else None,
        track=track,
        speaker=spec["name"],
        relevance=float(spec["relevance"]),
        progress=progress,
    )
    return {"adapted": adapted, "skipped": skipped}
