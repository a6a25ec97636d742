"""A new speaker from videos: track, train, evaluate on held-out utterances, and keep the model.

The paper's system starts from a recording: 68 points tracked in every video frame, then PCA
and GMM training. ``build_speaker`` runs that whole chain on a user's videos:

1. tracking (``pipeline.tracking``), one video at a time; a video that cannot be tracked is
   skipped with its reason, and the rest go on;
2. a hold-out of ``hold_out`` of the utterances (at least one), kept out of training;
3. training every method (``core.training.train_model``) on the others;
4. evaluation on the held-out ones (``core.evaluation.evaluate_model``): RMSE (eq. 15) of each
   method beside the training-mean baseline;
5. the model saved as ``<data>/models/<name>.npz`` with its corpus in ``<data>/speakers/<name>``
   (its ``meta["corpus"]``, so a new L can be trained for it later).

The corpus is tracked into a staging folder that becomes the speaker's only once the model is
written; a failure or a cancel removes it (``discard_partial``), so nothing half-made is left.

``build_speaker_in_child`` runs the same in a child process (spawn) reporting over a pipe, as
``pipeline.retrain`` does for one L: tracking and EM hold the GIL for long stretches, and a
child can be cancelled at any moment by terminating it.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lipsync_studio.config import REDETECT, TrainConfig
from lipsync_studio.errors import CorpusError, ParameterError, SpeakerCancelled
from lipsync_studio.pipeline.child_job import raise_child_error, run_in_child

logger = logging.getLogger(__name__)

STAGES: tuple[str, ...] = ("tracking", "reading corpus", "EM", "evaluating", "saving")
"""The stages ``progress`` reports, in order."""
HOLD_OUT = 0.1
"""Share of the utterances kept out of training and evaluated on."""
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 _.-]{0,63}$")

SpeakerProgress = Callable[[str, int, int], None]
"""progress(stage, done, total), stage one of ``STAGES``."""


@dataclass(frozen=True)
class SpeakerResult:
    """What ``build_speaker`` made.

    Attributes
    ----------
    name : the speaker's name
    model_path : the saved model
    corpus_dir : its tracked corpus
    table : method (and ``core.evaluation.TRAINING_MEAN``) -> metrics on the held-out utterances
    held_out : utterances evaluated on, not trained on
    trained_on : utterances trained on
    skipped : one line per video that could not be tracked, naming it and why
    seconds : wall time of the whole flow
    """

    name: str
    model_path: Path
    corpus_dir: Path
    table: dict[str, dict[str, float | None]]
    held_out: list[str]
    trained_on: list[str]
    skipped: list[str] = field(default_factory=list)
    seconds: float = 0.0


def data_root(data_dir: Path | None = None) -> Path:
    """The folder holding ``models/`` and ``speakers/`` (default: the user data folder)."""
    from lipsync_studio.resources import user_data_dir

    return Path(data_dir) if data_dir is not None else user_data_dir()


def models_dir(data_dir: Path | None = None) -> Path:
    """Where the user's own models are kept."""
    return data_root(data_dir) / "models"


def user_models(data_dir: Path | None = None) -> list[Path]:
    """The user's own models, newest first."""
    folder = models_dir(data_dir)
    if not folder.is_dir():
        return []
    return sorted(folder.glob("*.npz"), key=lambda p: p.stat().st_mtime, reverse=True)


def clean_name(name: str) -> str:
    """``name`` stripped, if it can name a speaker's file.

    Raises
    ------
    ParameterError
        naming what is wrong with it.
    """
    name = name.strip()
    if not name:
        raise ParameterError("give the new speaker a name")
    if not _NAME.match(name):
        raise ParameterError(
            f"{name!r} cannot name a speaker: use letters, digits, spaces, '_', '-' or '.', "
            "starting with a letter or digit, at most 64 characters"
        )
    return name


def check_name(name: str, *, data_dir: Path | None = None) -> str:
    """``name`` stripped, if it can name a new speaker (``clean_name``) not taken yet.

    Raises
    ------
    ParameterError
        naming what is wrong with it.
    """
    name = clean_name(name)
    model = models_dir(data_dir) / f"{name}.npz"
    if model.exists() or _corpus_dir(name, data_dir).exists():
        raise ParameterError(f"a speaker named {name!r} exists already ({model}); choose another name")
    return name


def _corpus_dir(name: str, data_dir: Path | None) -> Path:
    return data_root(data_dir) / "speakers" / name


def _staging_dir(name: str, data_dir: Path | None) -> Path:
    return data_root(data_dir) / "speakers" / f".{name}.partial"


def discard_partial(name: str, *, data_dir: Path | None = None) -> None:
    """Remove what an unfinished ``build_speaker`` of ``name`` left (its staging corpus)."""
    shutil.rmtree(_staging_dir(name, data_dir), ignore_errors=True)


def split_held_out(names: Sequence[str], *, hold_out: float, random_state: int) -> list[str]:
    """The utterances kept out of training: ``hold_out`` of them, at least one, shuffled by
    ``random_state``; at least one is left to train on.

    Raises
    ------
    CorpusError
        with fewer than two utterances.
    """
    import numpy as np

    if not 0.0 < hold_out < 1.0:
        raise ParameterError(f"the held-out share must be in (0, 1), got {hold_out}")
    if len(names) < 2:
        raise CorpusError(
            f"only {len(names)} video could be tracked; a speaker needs at least two "
            "(one to train on, one to evaluate on), and a few minutes of speech to be good"
        )
    order = sorted(names)
    np.random.default_rng(random_state).shuffle(order)
    count = min(max(1, int(round(hold_out * len(order)))), len(order) - 1)
    return sorted(order[:count])


def _stop_check(should_stop: Callable[[], bool] | None) -> None:
    if should_stop is not None and should_stop():
        raise SpeakerCancelled("making the new speaker was cancelled")


def build_speaker(
    videos: Sequence[Path],
    name: str,
    *,
    train_config: TrainConfig | None = None,
    hold_out: float = HOLD_OUT,
    redetect: int = REDETECT,
    data_dir: Path | None = None,
    progress: SpeakerProgress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> SpeakerResult:
    """Track ``videos``, train a model on most of them, evaluate it on the rest, and keep it.

    Parameters
    ----------
    videos : video files, or folders of them
    name : the speaker's name (``check_name``); the model is ``<data>/models/<name>.npz``
    train_config : the training settings (default: ``TrainConfig()``)
    hold_out : share of the utterances evaluated on and not trained on (at least one)
    redetect : run the face detector every this many frames
    data_dir : instead of the user data folder (tests)
    progress : progress(stage, done, total), stage one of ``STAGES``
    should_stop : polled between videos, utterances and EM fits; True cancels

    Raises
    ------
    SpeakerCancelled
        when ``should_stop`` turned True (nothing is left behind).
    VideoFileError, TrackingError
        when no video could be tracked (each reason given), or a path does not exist.
    CorpusError, ParameterError, ModelFileError
        naming the file and what to do.
    """
    from lipsync_studio.io.video import find_videos

    start = time.perf_counter()
    cfg = train_config or TrainConfig()
    name = check_name(name, data_dir=data_dir)
    found = find_videos([Path(v) for v in videos])
    staging = _staging_dir(name, data_dir)
    discard_partial(name, data_dir=data_dir)  # left by a run that was killed
    try:
        tracked, skipped = _track(found, staging, redetect, progress, should_stop)
        result = _train_and_keep(name, staging, tracked, cfg, hold_out, data_dir, progress, should_stop)
    except BaseException:
        discard_partial(name, data_dir=data_dir)
        raise
    return SpeakerResult(
        name=name,
        model_path=result[0],
        corpus_dir=result[1],
        table=result[2],
        held_out=result[3],
        trained_on=result[4],
        skipped=skipped,
        seconds=time.perf_counter() - start,
    )


def _track(
    videos: list[Path],
    out: Path,
    redetect: int,
    progress: SpeakerProgress | None,
    should_stop: Callable[[], bool] | None,
) -> tuple[list[str], list[str]]:
    """Track each video into ``out``; (utterances tracked, a line per video skipped)."""
    from lipsync_studio.pipeline.tracking.corpus import require_tracked, track_one_by_one

    summaries = track_one_by_one(
        videos, out, progress=progress, should_stop=lambda: _stop_check(should_stop), redetect=redetect
    )
    require_tracked(summaries, "making the new speaker")
    return [s.name for s in summaries if s.error is None], [str(s.error) for s in summaries if s.error]


def _train_and_keep(
    name: str,
    staging: Path,
    tracked: list[str],
    cfg: TrainConfig,
    hold_out: float,
    data_dir: Path | None,
    progress: SpeakerProgress | None,
    should_stop: Callable[[], bool] | None,
) -> tuple[Path, Path, dict[str, dict[str, float | None]], list[str], list[str]]:
    from lipsync_studio.core.evaluation import evaluate_model
    from lipsync_studio.core.training import make_segments, train_model
    from lipsync_studio.data.corpus import read_corpus
    from lipsync_studio.io.model_file import save_model

    held_out = split_held_out(tracked, hold_out=hold_out, random_state=cfg.random_state)
    train_names = [n for n in sorted(tracked) if n not in set(held_out)]

    def reading(done: int, total: int) -> None:
        _stop_check(should_stop)
        if progress:
            progress("reading corpus", done, total)

    corpus = read_corpus(staging, names=train_names + held_out, progress=reading)
    by_name = {u.name: u for u in corpus.utterances}
    missing = [n for n in held_out if n not in by_name]
    if missing:
        raise CorpusError(f"{staging / (missing[0] + '.npz')}: no frame of it has a face; film it again")
    train = [by_name[n] for n in train_names if n in by_name]
    if not train:
        raise CorpusError(f"{staging}: no training utterance has a tracked face")

    def fitting(stage: str, done: int, total: int) -> None:
        _stop_check(should_stop)
        if progress:
            progress("EM", done, total)

    corpus_dir = _corpus_dir(name, data_dir)
    model = train_model(
        train, corpus.kind, train_config=cfg, progress=fitting, corpus_name=str(corpus_dir), held_out=held_out
    )
    model.meta["report"] = corpus.report.summary()
    _stop_check(should_stop)
    if progress:
        progress("evaluating", 0, 1)
    segments = make_segments([by_name[n] for n in held_out], model.visual_model, model.feature_config)
    table = evaluate_model(model, segments, list(model.methods))
    model.meta["held_out_table"] = {m: {k: v for k, v in row.items()} for m, row in table.items()}
    if progress:
        progress("evaluating", 1, 1)
    _stop_check(should_stop)
    if progress:
        progress("saving", 0, 1)
    # The corpus becomes the speaker's first and the model is written last, so a model always
    # has its corpus; a model that cannot be written takes its corpus away again.
    corpus_dir.parent.mkdir(parents=True, exist_ok=True)
    os.replace(staging, corpus_dir)
    path = models_dir(data_dir) / f"{name}.npz"
    try:
        save_model(model, path)
    except BaseException:
        shutil.rmtree(corpus_dir, ignore_errors=True)
        raise
    if progress:
        progress("saving", 1, 1)
    return path, corpus_dir, table, held_out, train_names


# -- in a child process ------------------------------------------------------------------------
def build_speaker_in_child(
    videos: Sequence[Path],
    name: str,
    *,
    train_config: TrainConfig | None = None,
    hold_out: float = HOLD_OUT,
    redetect: int = REDETECT,
    data_dir: Path | None = None,
    progress: SpeakerProgress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> SpeakerResult:
    """``build_speaker`` done by a child process; this one only waits on its pipe.

    Cancelling (``should_stop`` turning True, polled every ``child_job.POLL_SECONDS``) terminates the
    child at once, removes what it had made, and raises ``SpeakerCancelled``; errors in the
    child are raised here as the same ``LipsyncError`` subclass with its message.
    """
    check_name(name, data_dir=data_dir)  # at once, rather than after starting a process
    folder = data_root(data_dir)
    spec: dict[str, Any] = {
        "videos": [str(v) for v in videos],
        "name": name,
        "train_config": train_config or TrainConfig(),
        "hold_out": hold_out,
        "redetect": redetect,
        "data_dir": str(folder),
    }
    outcome: dict[str, Any] = {}
    try:
        outcome = run_in_child(
            _build_job,
            spec,
            name="lipsync-new-speaker",
            what=f"making speaker {name!r}",
            progress=progress,
            should_stop=should_stop,
            cancelled=lambda: SpeakerCancelled(f"making speaker {name!r} was cancelled"),
        )
    finally:
        if "result" not in outcome:
            discard_partial(name, data_dir=folder)
    raise_child_error(outcome)
    result: SpeakerResult = outcome["result"]
    return result


def _build_job(spec: dict[str, Any], progress: SpeakerProgress) -> dict[str, Any]:
    """The child's job (``child_job.run_in_child``): ``build_speaker`` as ``spec`` says."""
    result = build_speaker(
        [Path(v) for v in spec["videos"]],
        spec["name"],
        train_config=spec["train_config"],
        hold_out=float(spec["hold_out"]),
        redetect=int(spec["redetect"]),
        data_dir=Path(spec["data_dir"]),
        progress=progress,
    )
    return {"result": result}
