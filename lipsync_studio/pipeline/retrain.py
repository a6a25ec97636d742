"""A principal GMM for a history L the model was not shipped with: trained, cached, and run.

The training itself is ``core.training.train_principal`` on the model's own training corpus
(found by ``data.model_corpus``): the model's auxiliary GMM converts every training frame
(eq. 3), the previous visual state y^p_t is the mean of the last L auxiliary estimates
(eq. 11), and EM fits the principal GMM on [x_t; y^p_t; y_t] (eq. 6-8). This module runs that
job: it looks in the user's cache first (keyed by a fingerprint of the model, so the next
switch to the same L is instant), reports progress per EM iteration, and can be cancelled.

Nothing here changes the model: each function returns the GMM, and the caller installs it
(``ProposedConverter.add_principal``) on the thread that owns the model.

``ensure_history_in_child`` runs the training in a child process (multiprocessing, spawn), at a
lower CPU priority, reporting progress over a pipe; the cache file is the hand-off. A GUI needs
this: scikit-learn's EM holds the GIL for long stretches (a thread training beside the event
loop blocked it for up to 1.2 s), and a child can be cancelled at any moment by terminating it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.training import train_principal
from lipsync_studio.errors import ModelFileError, ParameterError, RetrainCancelled
from lipsync_studio.pipeline.child_job import raise_child_error, run_in_child

logger = logging.getLogger(__name__)

CACHE_FORMAT = "lipsync-studio.principal-gmm"
CACHE_VERSION = 1


RetrainProgress = Callable[[str, int, int], None]
"""progress(stage, done, total): stage is "reading corpus" or "EM"."""


def cache_path(model: AudioVisualModel, history: int, cache_dir: Path | None = None) -> Path:
    """Where the principal GMM for ``history`` of this model is cached."""
    from lipsync_studio.resources import user_data_dir

    if model.proposed is None:
        raise ParameterError("this model has no proposed method, so it has no L to train")
    folder = cache_dir if cache_dir is not None else user_data_dir() / "principal_gmms"
    return folder / f"{model.fingerprint()}_L{history}.npz"


def _cache_header(model: AudioVisualModel, history: int) -> dict[str, Any]:
    return {
        "format": CACHE_FORMAT,
        "version": CACHE_VERSION,
        "history": int(history),
        "fingerprint": model.fingerprint(),
    }


def _raise_if_cancelled(should_stop: Callable[[], bool] | None) -> None:
    if should_stop is not None and should_stop():
        raise RetrainCancelled("training was cancelled")


def train_history(
    model: AudioVisualModel,
    history: int,
    *,
    root: Path | None = None,
    names: list[str] | None = None,
    progress: RetrainProgress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> JointGMM:
    """Read the model's training corpus and train the principal GMM of L = ``history``.

    Parameters
    ----------
    model : a model with the proposed method (its auxiliary GMM and standardisation are used)
    history : L >= 1
    root : corpus folder (default: ``data.model_corpus.corpus_root(model)``)
    names : utterances to train on (default: the model's training utterances)
    progress : progress(stage, done, total)
    should_stop : polled between utterances and EM iterations; True cancels

    Raises
    ------
    RetrainCancelled, CorpusError, ParameterError
    """
    from lipsync_studio.data.model_corpus import training_segments

    if history < 1:
        raise ParameterError(f"L must be at least 1, got {history}")
    if model.proposed is None:
        raise ParameterError("this model has no proposed method, so it has no L to train")

    def reading(done: int, total: int) -> None:
        _raise_if_cancelled(should_stop)
        if progress:
            progress("reading corpus", done, total)

    def iteration(done: int, total: int) -> None:
        _raise_if_cancelled(should_stop)
        if progress:
            progress("EM", done, total)

    segments = training_segments(model, root=root, names=names, progress=reading)
    gmm = train_principal(model, segments, history, on_iteration=iteration)
    logger.info(
        "trained principal GMM for L=%d on %d segments in %.1f s (%d EM iterations)",
        history,
        len(segments),
        gmm.fit_seconds_,
        gmm.n_iter_,
    )
    return gmm


def load_cached(model: AudioVisualModel, history: int, cache_dir: Path | None = None) -> JointGMM:
    """The cached principal GMM of L = ``history`` for this model (``ModelFileError`` if none)."""
    from lipsync_studio.io.gmm_file import load_gmm

    return load_gmm(cache_path(model, history, cache_dir), expect=_cache_header(model, history))


def ensure_history(
    model: AudioVisualModel,
    history: int,
    *,
    cache_dir: Path | None = None,
    root: Path | None = None,
    names: list[str] | None = None,
    progress: RetrainProgress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[JointGMM, bool]:
    """The principal GMM for L = ``history``: the model's, the cached one, or a newly trained
    one (then cached). The model is not changed.

    Returns
    -------
    (gmm, trained) : trained is True when EM ran now
    """
    from lipsync_studio.io.gmm_file import save_gmm

    if model.proposed is None:
        raise ParameterError("this model has no proposed method, so it has no L to train")
    if history in model.proposed.principal_gmms:
        return model.proposed.principal_gmms[history], False
    path = cache_path(model, history, cache_dir)
    if path.is_file():
        try:
            gmm = load_cached(model, history, cache_dir)
            logger.info("loaded principal GMM for L=%d from %s", history, path)
            return gmm, False
        except ModelFileError as exc:
            logger.warning("%s; training again", exc)
    gmm = train_history(model, history, root=root, names=names, progress=progress, should_stop=should_stop)
    save_gmm(path, gmm, header=_cache_header(model, history))
    return gmm, True


def cached_histories(model: AudioVisualModel, cache_dir: Path | None = None) -> tuple[int, ...]:
    """Values of L with a cache file for this model (trained earlier)."""
    if model.proposed is None:
        return ()
    folder = cache_path(model, 1, cache_dir).parent
    prefix = f"{model.fingerprint()}_L"
    out = []
    for p in folder.glob(f"{prefix}*.npz"):
        tail = p.stem[len(prefix) :]
        if tail.isdigit():
            out.append(int(tail))
    return tuple(sorted(out))


def load_cached_histories(model: AudioVisualModel, cache_dir: Path | None = None) -> dict[int, JointGMM]:
    """Every cached principal GMM of this model, by L; a bad cache file is logged and skipped."""
    out: dict[int, JointGMM] = {}
    for history in cached_histories(model, cache_dir):
        if model.proposed is not None and history in model.proposed.principal_gmms:
            continue
        try:
            out[history] = load_cached(model, history, cache_dir)
        except ModelFileError as exc:
            logger.warning("%s", exc)
    return out


# -- training in a child process ---------------------------------------------------------------
def ensure_history_in_child(
    model_path: str | Path,
    model: AudioVisualModel,
    history: int,
    *,
    cache_dir: Path | None = None,
    root: Path | None = None,
    names: list[str] | None = None,
    progress: RetrainProgress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> tuple[JointGMM, bool]:
    """``ensure_history``, with any training done by a child process on ``model_path``.

    ``model`` must be the model read from ``model_path`` (the child reads the file; the cache
    file it writes is keyed by the model's fingerprint and is read back here; ``model`` is
    not changed).
    Cancelling (``should_stop`` turning True, polled every ``child_job.POLL_SECONDS``) terminates
    the child at once and raises ``RetrainCancelled``; errors in the child are raised here as the
    same ``LipsyncError`` subclass with its message.

    Returns
    -------
    (gmm, trained) : trained is True when EM ran now
    """
    if model.proposed is None:
        raise ParameterError("this model has no proposed method, so it has no L to train")
    if history in model.proposed.principal_gmms or cache_path(model, history, cache_dir).is_file():
        return ensure_history(model, history, cache_dir=cache_dir)
    if history < 1:
        raise ParameterError(f"L must be at least 1, got {history}")
    if not Path(model_path).is_file():
        raise ModelFileError(f"{model_path}: the model file is gone, so L={history} cannot be trained")
    # Say at once when there is nothing to train on, rather than after starting a process.
    from lipsync_studio.data.model_corpus import corpus_root

    root = root if root is not None else corpus_root(model)
    folder = cache_path(model, history, cache_dir).parent
    spec = {
        "model": str(model_path),
        "history": int(history),
        "cache_dir": str(folder),
        "root": str(root) if root is not None else None,
        "names": list(names) if names is not None else None,
    }
    outcome = run_in_child(
        _train_job,
        spec,
        name=f"lipsync-retrain-L{history}",
        what=f"training L={history}",
        progress=progress,
        should_stop=should_stop,
        cancelled=lambda: RetrainCancelled(f"training L={history} was cancelled"),
    )
    raise_child_error(outcome)
    if not cache_path(model, history, cache_dir).is_file():
        raise ModelFileError(
            f"{model_path}: the file no longer matches the model in memory (it changed on disk?); "
            "open it again, then train L again"
        )
    gmm, _ = ensure_history(model, history, cache_dir=cache_dir)
    return gmm, bool(outcome.get("trained"))


def _train_job(spec: dict[str, Any], progress: RetrainProgress) -> dict[str, Any]:
    """The child's job (``child_job.run_in_child``): train and cache as ``spec`` says."""
    from lipsync_studio.io.model_file import load_model

    model = load_model(spec["model"])
    _, trained = ensure_history(
        model,
        int(spec["history"]),
        cache_dir=Path(spec["cache_dir"]),
        root=Path(spec["root"]) if spec.get("root") else None,
        names=spec.get("names"),
        progress=progress,
    )
    return {"done": True, "trained": trained}
