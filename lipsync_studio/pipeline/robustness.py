"""The perturbed-corpus benchmark: a model's accuracy when the voice or the channel changes.

Changing a recording's voice or channel (``core.perturb``) leaves its timing alone, so the
utterance's tracked visual track is still the truth. ``evaluate_perturbed`` reads held-out
utterances once, and for each test condition changes their audio, recomputes the MFCCs, and
evaluates every method beside the training-mean baseline (``core.evaluation.evaluate_model``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.evaluation import TRAINING_MEAN, evaluate_model, rmse
from lipsync_studio.core.features import MFCCExtractor
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.perturb import BABBLE, CLEAN, Condition, benchmark_conditions, utterance_rng
from lipsync_studio.core.timing import mfcc_frame_times
from lipsync_studio.core.training import Segment, make_segments
from lipsync_studio.core.vtln import own_warp_mfcc
from lipsync_studio.data.corpus import Utterance, read_corpus
from lipsync_studio.errors import CorpusError, ParameterError
from lipsync_studio.io.audio import load_audio

OUTLIER_SD = 3.0
"""A predicted PCA coefficient this many training standard deviations from the mean is an outlier."""

BABBLE_CORPUS = ("facegood", "utts")
"""Where, under the shared data folder, the babble condition's other speech is (Mandarin, one
speaker who is not in GRID)."""


def held_out_names(model: AudioVisualModel, *, limit: int | None = None) -> list[str]:
    """The utterances the model was not trained on (``model.meta["held_out"]``), the first ``limit``."""
    names = [str(n) for n in model.meta.get("held_out", []) or []]
    if not names:
        raise ParameterError(
            "this model lists no held-out utterances; name the utterances to evaluate, or train "
            "the model with `lipsync train ... --hold-out`"
        )
    return names[:limit] if limit else names


def babble_talkers(*, sample_rate: int, root: Path | None = None) -> list[np.ndarray]:
    """Recordings of other speech for the babble condition, at ``sample_rate``, [shape=(m,)] each.

    Parameters
    ----------
    root : folder of WAVs (default: ``$LIPSYNC_DATA/facegood/utts``)
    """
    from lipsync_studio.resources import shared_data_dir

    folder = root if root is not None else shared_data_dir().joinpath(*BABBLE_CORPUS)
    paths = sorted(folder.glob("*.wav")) if folder.is_dir() else []
    if not paths:
        raise CorpusError(
            f"{folder}: no WAVs of other speech for the {BABBLE} condition; set LIPSYNC_DATA to the "
            f"folder holding {'/'.join(BABBLE_CORPUS)}, or leave {BABBLE} out of the conditions"
        )
    return [load_audio(p, sample_rate).samples.astype(np.float64) for p in paths]


def _segments_with_starts(
    utterances: Sequence[Utterance], model: AudioVisualModel
) -> tuple[list[Segment], list[np.ndarray]]:
    """``make_segments`` of the utterances, and each segment's frame times in its utterance.

    ``make_segments`` keeps runs of MFCC rows; a frame-number column carried through it says
    which rows each segment holds, and is dropped again.
    """
    numbered = [
        dataclasses.replace(u, mfcc=np.column_stack([u.mfcc, np.arange(len(u.mfcc), dtype=np.float64)]))
        for u in utterances
    ]
    segments = make_segments(numbered, model.visual_model, model.feature_config)
    times = []
    for s in segments:
        frames = s.x[:, -1].astype(np.int64)
        times.append(mfcc_frame_times(int(frames[-1]) + 1, model.feature_config)[frames])
        s.x = np.ascontiguousarray(s.x[:, :-1])
    return segments, times


def _evaluate_condition(
    model: AudioVisualModel,
    utterances: Sequence[Utterance],
    audio: Sequence[np.ndarray],
    condition: Condition,
    methods: Sequence[str],
    history: int | None,
    skip_seconds: float,
    vtln: str,
) -> dict[str, Any]:
    """One condition's rows: ``evaluate_model`` metrics, RMSE after ``skip_seconds``, outlier share."""
    cfg = model.feature_config
    extractor = MFCCExtractor(cfg)
    own_warp = vtln == "auto" and not model.meta.get("voice")
    changed = []
    for u, samples in zip(utterances, audio, strict=True):
        rng = utterance_rng(condition, u.name)
        heard = condition.apply(samples, sample_rate=cfg.sample_rate, rng=rng)
        mfcc = own_warp_mfcc(model, heard)[0] if own_warp else extractor(heard)
        if mfcc.shape != u.mfcc.shape:
            raise ParameterError(f"{condition.name} changed the frame count of {u.name}")
        changed.append(dataclasses.replace(u, mfcc=mfcc))
    segments, times = _segments_with_starts(changed, model)
    predictions = {m: [model.convert(s.x, m, history) for s in segments] for m in methods}
    table = evaluate_model(model, segments, methods, history=history, predictions=predictions)
    late = [t >= skip_seconds for t in times]
    truth_late = np.vstack([s.y[k] for s, k in zip(segments, late, strict=True)])
    rows: dict[str, Any] = {}
    for method in methods:
        preds = predictions[method]
        z = np.vstack(preds) - model.y_norm.mean
        row: dict[str, Any] = dict(table[method])
        row["outlier_share"] = float(np.mean(np.any(np.abs(z / model.y_norm.scale) > OUTLIER_SD, axis=1)))
        if skip_seconds > 0:
            pred_late = np.vstack([p[k] for p, k in zip(preds, late, strict=True)])
            row["rmse_after_skip"] = rmse(pred_late, truth_late)
        rows[method] = row
    baseline: dict[str, Any] = dict(table[TRAINING_MEAN])
    if skip_seconds > 0:
        baseline["rmse_after_skip"] = rmse(np.broadcast_to(model.y_norm.mean, truth_late.shape), truth_late)
    return {
        "description": condition.description,
        "seed": condition.seed,
        "methods": rows,
        "baseline": baseline,
        "frames": int(sum(len(s.y) for s in segments)),
        "frames_after_skip": int(len(truth_late)),
    }


def evaluate_perturbed(
    model: AudioVisualModel,
    corpus_root: str | Path,
    names: Sequence[str] | None = None,
    conditions: Sequence[str] | None = None,
    *,
    methods: Sequence[str],
    history: int | None = None,
    skip_seconds: float = 0.0,
    vtln: str = "auto",
    n_jobs: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Every method's accuracy on copies of held-out utterances with changed audio, each copy
    heard as ``lipsync convert`` hears a file (with ``vtln`` "auto" and no calibration, through
    its own vocal-tract warp, ``core.vtln.own_warp_mfcc``).

    Parameters
    ----------
    model : the model to evaluate
    corpus_root : the corpus folder of ``<utt>.wav`` + ``<utt>.npz`` the utterances are in
    names : the utterances (default: ``held_out_names(model)``)
    conditions : names from ``core.perturb.CONDITIONS`` (default: all); ``clean`` always runs
    methods : names from ``config.METHODS`` that the model has
    history : L for the proposed method (default: the model's)
    skip_seconds : also give the RMSE over the frames from this time on in each utterance
        (a normalising front end needs time to find the level), as ``rmse_after_skip``
    vtln : "auto" or "off" (``config.ConvertConfig.vtln``)
    n_jobs : conditions evaluated at once (joblib processes)
    progress : progress(done, total) as conditions finish

    Returns
    -------
    dict with ``conditions``: name -> {``description``, ``seed``, ``methods``: method ->
    ``evaluate_model`` metrics plus ``ratio`` (RMSE over the clean RMSE), ``outlier_share``
    (frames with some coefficient past ``OUTLIER_SD`` training SDs) and, with
    ``skip_seconds``, ``rmse_after_skip`` and ``ratio_after_skip``; ``baseline``: the
    training-mean row}; and ``baseline_ratio``: method -> the baseline RMSE over the method's
    clean RMSE (a method whose ratio under a condition exceeds it is worse than not listening).
    """
    if skip_seconds < 0:
        raise ParameterError(f"skip_seconds must be at least 0, got {skip_seconds}")
    if n_jobs < 1:
        raise ParameterError(f"n_jobs must be at least 1, got {n_jobs}")
    names = list(names) if names is not None else held_out_names(model)
    cfg = model.feature_config
    corpus = read_corpus(corpus_root, names=names, feature_config=cfg)
    if corpus.kind != model.kind:
        raise CorpusError(
            f"{corpus_root} is a {corpus.kind} corpus but the model was trained on a {model.kind} corpus"
        )
    wanted = list(conditions) if conditions is not None else None
    talkers = babble_talkers(sample_rate=cfg.sample_rate) if wanted is None or BABBLE in wanted else []
    chosen = benchmark_conditions(wanted, babble_talkers=talkers)
    audio = [load_audio(u.audio_path, cfg.sample_rate).samples.astype(np.float64) for u in corpus.utterances]
    args = (corpus.utterances, audio)
    results: dict[str, dict[str, Any]] = {}
    if n_jobs == 1:
        from lipsync_studio.pipeline.pipeline import one_blas_thread

        # joblib's workers get one BLAS thread each too.
        with one_blas_thread():
            for k, condition in enumerate(chosen):
                results[condition.name] = _evaluate_condition(
                    model, *args, condition, methods, history, skip_seconds, vtln
                )
                if progress:
                    progress(k + 1, len(chosen))
    else:
        from joblib import Parallel, delayed

        pool = Parallel(n_jobs=n_jobs, return_as="generator")
        jobs = (
            delayed(_evaluate_condition)(model, *args, c, methods, history, skip_seconds, vtln)
            for c in chosen
        )
        for k, (condition, result) in enumerate(zip(chosen, pool(jobs), strict=True)):
            results[condition.name] = result
            if progress:
                progress(k + 1, len(chosen))
    clean = results[CLEAN]["methods"]
    for result in results.values():
        for method, row in result["methods"].items():
            row["ratio"] = row["rmse"] / clean[method]["rmse"]
            if skip_seconds > 0:
                row["ratio_after_skip"] = row["rmse_after_skip"] / clean[method]["rmse_after_skip"]
    baseline_rmse = results[CLEAN]["baseline"]["rmse"]
    return {
        "corpus": str(corpus_root),
        "utterances": len(corpus.utterances),
        "names": [u.name for u in corpus.utterances],
        "frames": results[CLEAN]["frames"],
        "methods": list(methods),
        "history": history or model.history,
        "skip_seconds": skip_seconds,
        "conditions": results,
        "baseline_ratio": {m: baseline_rmse / clean[m]["rmse"] for m in methods},
    }
