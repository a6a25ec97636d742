"""A principal GMM for a history L the model was not shipped with, trained and cached.

The paper's "Audio-visual model training" paragraph: the model's own auxiliary GMM converts
every training frame (eq. 3), the previous visual state y^p_t is the mean of the last L
auxiliary estimates (eq. 11), and EM fits the principal GMM on [x_t; y^p_t; y_t] (eq. 6-8).
Everything else of the model (shape model, standardisation, auxiliary GMM) is reused as is, so
the new principal GMM plugs into ``ProposedConverter`` beside the shipped ones.

EM runs one iteration at a time (scikit-learn's warm start), so training reports progress per
iteration and can be cancelled between iterations. The result is cached in the user data
directory under a fingerprint of the model, so the next switch to the same L is instant.

``ensure_history_in_child`` runs the training in a child process (multiprocessing, spawn), at a
lower CPU priority, reporting progress over a pipe; the cache file is the hand-off. A GUI needs
this: scikit-learn's EM holds the GIL for long stretches (a thread training beside the event
loop blocked it for up to 1.2 s), and a child can be cancelled at any moment by terminating it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing
import os
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.conversion import principal_inputs
from lipsync_studio.core.gmm import EMSettings, JointGMM
from lipsync_studio.core.model import AudioVisualModel, make_segments
from lipsync_studio.errors import CorpusError, LipsyncError, ModelFileError, ParameterError

logger = logging.getLogger(__name__)

CACHE_FORMAT = "lipsync-studio.principal-gmm"
CACHE_VERSION = 1

CHILD_NICE = 10
"""How much lower the training child's CPU priority is (POSIX nice), so the app stays smooth."""
POLL_SECONDS = 0.1
"""How often the parent checks ``should_stop`` while the child trains."""

RetrainProgress = Callable[[str, int, int], None]
"""progress(stage, done, total): stage is "reading corpus", "auxiliary estimates" or "EM"."""


class RetrainCancelled(LipsyncError):
    """Training of a principal GMM was cancelled by the user."""


def model_fingerprint(model: AudioVisualModel) -> str:
    """A short hash of what a principal GMM depends on: standardisation and auxiliary GMM."""
    if model.proposed is None:
        raise ParameterError("this model has no proposed method, so it has no L to train")
    h = hashlib.sha256()
    aux = model.proposed.auxiliary_gmm
    for array in (
        model.x_norm.mean,
        model.x_norm.scale,
        model.x_clip[0],
        model.x_clip[1],
        model.y_norm.mean,
        model.y_norm.scale,
        aux.weights_,
        aux.means_,
        aux.covariances_,
    ):
        h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def cache_path(model: AudioVisualModel, history: int, cache_dir: Path | None = None) -> Path:
    """Where the principal GMM for ``history`` of this model is cached."""
    from lipsync_studio.resources import user_data_dir

    folder = cache_dir if cache_dir is not None else user_data_dir() / "principal_gmms"
    return folder / f"{model_fingerprint(model)}_L{history}.npz"


def corpus_root(model: AudioVisualModel) -> Path:
    """The folder of the model's training corpus, found from ``model.meta["corpus"]``.

    Looked for as an absolute path, ``$LIPSYNC_DATA/<corpus>`` or ``$LIPSYNC_DATA/*/<corpus>``
    (the bundled model records ``"utts"``, found as ``$LIPSYNC_DATA/grid_s1/utts``); the first
    folder holding the ``.npz`` tracks of every utterance the model lists (``train_utterances``,
    else ``held_out``) wins, so another speaker's ``utts`` is never taken for it.

    Raises
    ------
    CorpusError
        when the model does not name its corpus or the folder cannot be found.
    """
    from lipsync_studio.resources import shared_data_dir

    name = str(model.meta.get("corpus", "") or "")
    data = shared_data_dir()
    if not name:
        raise CorpusError(
            "this model does not record its training corpus, so no new L can be trained for it; "
            "pick a shipped L, or retrain the model with `lipsync train CORPUS ... --histories L`"
        )
    candidates = [Path(name), data / name, *sorted(data.glob(f"*/{name}"))]
    # A bare folder name such as "utts" can match several corpora (one per speaker); only a
    # folder holding the utterances the model lists (trained on or held out) is its corpus.
    listed = [str(n) for n in (model.meta.get("train_utterances") or model.meta.get("held_out") or [])]
    rejected = []
    for path in candidates:
        if not (path.is_absolute() and path.is_dir() and any(path.glob("*.npz"))):
            continue
        if all((path / f"{n}.npz").is_file() for n in listed):
            return path
        rejected.append(str(path))
    if rejected:
        raise CorpusError(
            f"no folder named {name!r} under {data} holds this model's utterances (looked in "
            f"{', '.join(rejected)}); set LIPSYNC_DATA to the data folder it was trained from, or "
            "pick a shipped L"
        )
    raise CorpusError(
        f"the model's training corpus {name!r} was not found under {data}; set LIPSYNC_DATA to the "
        "folder holding it, or pick a shipped L"
    )


def training_names(model: AudioVisualModel, root: Path) -> list[str]:
    """The utterances the model was trained on: listed in the model, or the corpus minus held-out."""
    listed = model.meta.get("train_utterances")
    if listed:
        return [str(n) for n in listed]
    held_out = set(model.meta.get("held_out", []) or [])
    return sorted(p.stem for p in root.glob("*.wav") if p.stem not in held_out)


def _check(should_stop: Callable[[], bool] | None) -> None:
    if should_stop is not None and should_stop():
        raise RetrainCancelled("training was cancelled")


def fit_em_stepwise(
    x: np.ndarray,
    y: np.ndarray,
    n_components: int,
    em: EMSettings,
    *,
    progress: RetrainProgress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> JointGMM:
    """EM for a joint GMM on [x; y] (eq. 1-2), one iteration per call, with the settings of
    ``JointGMM.fit`` (every ``em.subsample``-th frame, k-means++ start, ``em.seed``).

    Parameters
    ----------
    x : np.ndarray [shape=(T, Dx)], y : np.ndarray [shape=(T, Dy)]
    """
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture

    z = np.hstack([x, y])[:: em.subsample]
    if not np.all(np.isfinite(z)):
        raise ParameterError("training frames hold NaN or inf values")
    if z.shape[0] < 2 * n_components:
        raise ParameterError(f"{z.shape[0]} training frames are too few for {n_components} mixtures")
    gm = GaussianMixture(
        n_components=n_components,
        covariance_type="full",
        reg_covar=em.reg_covar,
        max_iter=1,
        tol=em.tol,
        init_params="k-means++",
        random_state=em.seed,
        warm_start=True,
    )
    start = time.perf_counter()
    previous = -np.inf
    converged = False
    iterations = 0
    for iterations in range(1, em.max_iter + 1):
        _check(should_stop)
        with warnings.catch_warnings():
            # One iteration per call never "converges" by itself; convergence is judged here.
            warnings.simplefilter("ignore", ConvergenceWarning)
            gm.fit(z)
        if progress:
            progress("EM", iterations, em.max_iter)
        if abs(gm.lower_bound_ - previous) < em.tol:
            converged = True
            break
        previous = gm.lower_bound_
    gmm = JointGMM.from_params(gm.weights_, gm.means_, gm.covariances_, x.shape[1])
    gmm.em = em
    gmm.fit_seconds_ = time.perf_counter() - start
    gmm.n_iter_ = iterations
    gmm.converged_ = converged
    gmm.n_train_frames_ = int(z.shape[0])
    return gmm


def train_principal_for_history(
    model: AudioVisualModel,
    history: int,
    *,
    root: Path | None = None,
    names: list[str] | None = None,
    progress: RetrainProgress | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> JointGMM:
    """Train the principal GMM of L = ``history`` on the model's training corpus.

    Parameters
    ----------
    model : a model with the proposed method (its auxiliary GMM and standardisation are used)
    history : L >= 1
    root : corpus folder (default: ``corpus_root(model)``)
    names : utterances to train on (default: ``training_names(model, root)``)
    progress : progress(stage, done, total)
    should_stop : polled between utterances and EM iterations; True cancels

    Raises
    ------
    RetrainCancelled, CorpusError, ParameterError
    """
    from lipsync_studio.data.corpus import read_corpus

    if history < 1:
        raise ParameterError(f"L must be at least 1, got {history}")
    if model.proposed is None:
        raise ParameterError("this model has no proposed method, so it has no L to train")
    root = root if root is not None else corpus_root(model)
    names = names if names is not None else training_names(model, root)
    if not names:
        raise CorpusError(f"{root}: no training utterances left to train L={history} on")

    def reading(done: int, total: int) -> None:
        _check(should_stop)
        if progress:
            progress("reading corpus", done, total)

    corpus = read_corpus(root, feature_config=model.feature_config, names=names, progress=reading)
    if corpus.kind != model.kind:
        raise CorpusError(f"{root}: a {corpus.kind} corpus cannot train this {model.kind} model")
    segments = make_segments(corpus.utterances, model.visual_model, model.feature_config)
    xs, ys = [], []
    aux = model.proposed.auxiliary_gmm
    for i, s in enumerate(segments):
        _check(should_stop)
        x = model.standardise_x(s.x)
        xs.append(principal_inputs(x, aux, history))
        ys.append(model.y_norm(s.y))
        if progress:
            progress("auxiliary estimates", i + 1, len(segments))
    meta = model.meta
    shipped = next(iter(model.proposed.principal_gmms.values()))
    em = EMSettings(
        reg_covar=float(meta.get("reg_covar", 1e-3)),
        max_iter=int(meta.get("max_iter", 100)),
        subsample=int(meta.get("em_subsample", 4)),
        seed=int(meta.get("seed", 0)),
    )
    gmm = fit_em_stepwise(
        np.vstack(xs), np.vstack(ys), shipped.n_components, em, progress=progress, should_stop=should_stop
    )
    logger.info(
        "trained principal GMM for L=%d on %d utterances in %.1f s (%d EM iterations)",
        history,
        len(corpus.utterances),
        gmm.fit_seconds_,
        gmm.n_iter_,
    )
    return gmm


def save_principal(gmm: JointGMM, path: Path, *, history: int, fingerprint: str) -> Path:
    """Write a principal GMM cache file (plain arrays, no pickle), atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    header = {
        "format": CACHE_FORMAT,
        "version": CACHE_VERSION,
        "history": history,
        "fingerprint": fingerprint,
        "n_iter": gmm.n_iter_,
        "converged": gmm.converged_,
    }
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "wb") as f:
        arrays: dict[str, np.ndarray] = {"header": np.array(json.dumps(header)), **gmm.params()}
        np.savez(f, **arrays)  # type: ignore[arg-type]
    tmp.replace(path)
    return path


def load_principal(path: Path, *, history: int, fingerprint: str) -> JointGMM:
    """Read a cache file written by ``save_principal`` for this model and L."""
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            params = {k: data[k] for k in ("weights", "means", "covariances", "dx")}
    except (OSError, KeyError, ValueError) as exc:
        raise ModelFileError(f"{path}: unreadable principal GMM cache ({exc}); delete it") from exc
    if (header.get("format"), header.get("version")) != (CACHE_FORMAT, CACHE_VERSION) or (
        header.get("history") != history or header.get("fingerprint") != fingerprint
    ):
        raise ModelFileError(f"{path}: this cache belongs to another model or L; delete it")
    return JointGMM.from_params(params["weights"], params["means"], params["covariances"], int(params["dx"]))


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
    """The principal GMM for L = ``history``: the model's, the cached one, or a newly trained one.

    The GMM is added to ``model.proposed.principal_gmms``.

    Returns
    -------
    (gmm, trained) : trained is True when EM ran now
    """
    if model.proposed is None:
        raise ParameterError("this model has no proposed method, so it has no L to train")
    if history in model.proposed.principal_gmms:
        return model.proposed.principal_gmms[history], False
    fingerprint = model_fingerprint(model)
    path = cache_path(model, history, cache_dir)
    if path.is_file():
        try:
            gmm = load_principal(path, history=history, fingerprint=fingerprint)
            model.proposed.principal_gmms[history] = gmm
            logger.info("loaded principal GMM for L=%d from %s", history, path)
            return gmm, False
        except ModelFileError as exc:
            logger.warning("%s; training again", exc)
    gmm = train_principal_for_history(
        model, history, root=root, names=names, progress=progress, should_stop=should_stop
    )
    save_principal(gmm, path, history=history, fingerprint=fingerprint)
    model.proposed.principal_gmms[history] = gmm
    return gmm, True


def cached_histories(model: AudioVisualModel, cache_dir: Path | None = None) -> tuple[int, ...]:
    """Values of L with a cache file for this model (trained earlier)."""
    if model.proposed is None:
        return ()
    folder = cache_path(model, 1, cache_dir).parent
    prefix = f"{model_fingerprint(model)}_L"
    out = []
    for p in folder.glob(f"{prefix}*.npz"):
        tail = p.stem[len(prefix) :]
        if tail.isdigit():
            out.append(int(tail))
    return tuple(sorted(out))


# -- training in a child process ---------------------------------------------------------------
_ERRORS: dict[str, type[LipsyncError]] = {
    cls.__name__: cls for cls in (CorpusError, ModelFileError, ParameterError, RetrainCancelled)
}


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
    file it writes is keyed by the model's fingerprint and is loaded into ``model`` here).
    Cancelling (``should_stop`` turning True, polled every ``POLL_SECONDS``) terminates the
    child at once and raises ``RetrainCancelled``; errors in the child are raised here as the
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
    root = root if root is not None else corpus_root(model)
    folder = cache_path(model, history, cache_dir).parent
    spec = {
        "model": str(model_path),
        "history": int(history),
        "cache_dir": str(folder),
        "root": str(root) if root is not None else None,
        "names": list(names) if names is not None else None,
    }
    # Spawn, not fork: a forked copy of a GUI process (Qt, GL, threads) is unsafe, and spawn
    # also works in the frozen app (its entry point calls multiprocessing.freeze_support()).
    context = multiprocessing.get_context("spawn")
    receiver, sender = context.Pipe(duplex=False)
    child = context.Process(
        target=_train_in_child, args=(spec, sender), name=f"lipsync-retrain-L{history}"
    )
    child.start()
    sender.close()
    outcome: dict[str, Any] = {}
    try:
        while True:
            if should_stop is not None and should_stop():
                raise RetrainCancelled(f"training L={history} was cancelled")
            if not receiver.poll(POLL_SECONDS):
                if not child.is_alive() and not receiver.poll(0):
                    break
                continue
            try:
                message = receiver.recv()
            except EOFError:
                break
            if "stage" in message:
                if progress:
                    progress(str(message["stage"]), int(message["done"]), int(message["total"]))
            else:
                outcome = message
                break
    finally:
        if outcome:
            child.join(10)  # it has reported; let it exit by itself
        if child.is_alive():
            child.terminate()
        child.join(10)
        if child.is_alive():
            child.kill()
            child.join()
        receiver.close()
    if "error" in outcome:
        cls = _ERRORS.get(str(outcome.get("kind")), LipsyncError)
        raise cls(str(outcome["error"]))
    if not outcome.get("done"):
        raise LipsyncError(
            f"training L={history} stopped unexpectedly (exit status {child.exitcode}); "
            "see the log file and the app's standard error"
        )
    if not cache_path(model, history, cache_dir).is_file():
        raise ModelFileError(
            f"{model_path}: the file no longer matches the model in memory (it changed on disk?); "
            "open it again, then train L again"
        )
    gmm, _ = ensure_history(model, history, cache_dir=cache_dir)
    return gmm, bool(outcome.get("trained"))


def _train_in_child(spec: dict[str, Any], sender: Any) -> None:
    """The training process: train and cache as ``spec`` says, reporting through ``sender``."""
    logging.basicConfig(level=logging.WARNING)
    if hasattr(os, "nice"):
        try:
            os.nice(CHILD_NICE)
        except OSError:
            logger.info("could not lower the training process's priority")
    from lipsync_studio.io.model_file import load_model

    try:
        model = load_model(spec["model"])
        _, trained = ensure_history(
            model,
            int(spec["history"]),
            cache_dir=Path(spec["cache_dir"]),
            root=Path(spec["root"]) if spec.get("root") else None,
            names=spec.get("names"),
            progress=lambda stage, done, total: sender.send({"stage": stage, "done": done, "total": total}),
        )
    except LipsyncError as exc:
        sender.send({"error": str(exc), "kind": type(exc).__name__})
        return
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which raises it
        logger.exception("training failed")
        sender.send({"error": f"training failed: {exc!r}", "kind": "LipsyncError"})
        return
    sender.send({"done": True, "trained": trained})
