"""Evaluating a model on a corpus of any speaker: what ``lipsync evaluate`` and the cross-speaker
benchmark report.

On the model's own speaker every measure of ``core.evaluation`` means something, RMSE of the
PCA coefficients (eq. 15) first. On another speaker the PCA coefficients of her tracked face are
not comparable with the model's (faces differ in shape), so only the measures that do not depend
on the face's shape are reported there: the lip-gap r, pooled and per utterance, and the mouth's
motion error about each utterance's own mean, each beside the volume-driven mouth and the
training mean.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.evaluation import TRAINING_MEAN, VOLUME_MOUTH, evaluate_model
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.shape_model import ShapeModel, interocular_distance
from lipsync_studio.core.training import Segment, make_segments
from lipsync_studio.core.vtln import own_warp_mfcc
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.errors import CorpusError
from lipsync_studio.io.audio import load_audio

SHAPE_FREE = ("lip_gap_r", "lip_gap_r_median", "motion_error_iod_pct")
"""The measures that do not depend on the face's shape (landmarks models)."""
OWN_SPEAKER = ("rmse", "mouth_rmse_iod_pct", "smoothness_ratio", "corr")
"""The measures that compare PCA coefficients or absolute shapes: the model's own speaker only."""


SPLIT_KEY = "s4-split-"
SCORED_CLIPS = 10
"""A new speaker's clips are put in a fixed order by a hash of ``SPLIT_KEY`` and their names;
the first ``SCORED_CLIPS`` are scored and never adapted on, trained on or tuned on."""


def hashed_split(names: Sequence[str], first: int = SCORED_CLIPS) -> tuple[list[str], list[str]]:
    """``names`` in the fixed hashed order, cut after ``first``: (scored, the rest)."""
    order = sorted(names, key=lambda n: hashlib.sha1((SPLIT_KEY + n).encode()).hexdigest())
    return order[:first], order[first:]


SAME_FACE_IOD_PCT = 2.0
"""Two mean faces closer than this (RMS point distance over the inter-ocular distance, in
percent) are one person's: the same speaker's sessions differ by a few tenths, two people by
several (GRID s1 against s4: 4.9)."""


def nearest_face(model: AudioVisualModel, segments: Sequence[Segment]) -> tuple[np.ndarray, float] | None:
    """The face the model knows (its own, a calibration's, those it was trained on) nearest the
    mean face of ``segments``, and how far it lies: RMS point distance over the inter-ocular
    distance, in percent (None for a features model)."""
    visual = model.visual_model
    if not isinstance(visual, ShapeModel):
        return None
    shapes = np.concatenate([s.shapes for s in segments if s.shapes is not None])
    face = shapes.mean(axis=0)
    iod = float(interocular_distance(face[None])[0])
    known = [visual.face_, *visual.faces_]
    gaps = [float(np.sqrt(np.mean(np.sum((face - f) ** 2, axis=-1)))) for f in known]
    k = int(np.argmin(gaps))
    return known[k], 100.0 * gaps[k] / iod


def evaluate_corpus(
    model: AudioVisualModel,
    corpus_dir: str | Path,
    methods: Sequence[str],
    *,
    names: Sequence[str] | None = None,
    history: int | None = None,
    vtln: str = "auto",
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Each method of ``model`` on the corpus at ``corpus_dir``, beside the baselines.

    Each utterance is heard as ``lipsync convert`` hears a file: with ``vtln`` "auto" and no
    calibration, through its own vocal-tract warp (``core.vtln.own_warp_mfcc``).

    Returns
    -------
    dict with
        ``utterances``, ``frames`` : what was scored
        ``own_speaker`` : whether the corpus's face is one the model knows (nearer than
            ``SAME_FACE_IOD_PCT``, ``nearest_face``), whose coefficients are then taken about
            it; when not, the own-speaker measures are None
        ``methods`` : method -> measures (``core.evaluation.evaluate_predictions``)
        ``baselines`` : ``TRAINING_MEAN`` and (landmarks models) ``VOLUME_MOUTH`` -> measures
        ``per_utterance`` : [{"utterance": name, method or baseline: lip-gap r}, ...]
        ``vtln_warps`` : the warp each utterance was heard through, when they found their own
        ``below_volume`` : the methods whose pooled lip-gap r does not beat the volume-driven
            mouth's (landmarks models)
    """
    corpus = read_corpus(
        corpus_dir, names=list(names) if names is not None else None,
        feature_config=model.feature_config, progress=progress,
    )  # fmt: skip
    if corpus.kind != model.kind:
        raise CorpusError(
            f"{corpus_dir} is a {corpus.kind} corpus but the model was trained on a {model.kind} corpus"
        )
    utterances = list(corpus.utterances)
    warps: list[float] = []
    if vtln == "auto" and not model.meta.get("voice"):
        for i, u in enumerate(utterances):
            mfcc, warp = own_warp_mfcc(
                model, load_audio(u.audio_path, model.feature_config.sample_rate).samples
            )
            utterances[i] = replace(u, mfcc=mfcc)
            warps.append(warp)
    segments = make_segments(utterances, model.visual_model, model.feature_config)
    if not segments:
        raise CorpusError(f"{corpus_dir}: no frame has both audio and a tracked face")
    nearest = nearest_face(model, segments)
    distance = None if nearest is None else nearest[1]
    own = distance is None or distance < SAME_FACE_IOD_PCT
    if nearest is not None and own:
        # A speaker the model was trained on beside its own: their coefficients about their face.
        faces = {u.speaker: nearest[0] for u in utterances}
        segments = make_segments(utterances, model.visual_model, model.feature_config, faces=faces)
    table = evaluate_model(model, segments, methods, history=history, volume=model.kind == "landmarks")
    for row in table.values():
        each = row.pop("lip_gap_r_each")
        row["_each"] = each
        if not own and model.kind == "landmarks":
            for key in OWN_SPEAKER:
                row[key] = None
    per_utterance = []
    for i, s in enumerate(segments):
        entry: dict[str, Any] = {"utterance": s.utterance, "frames": len(s.y)}
        for name, row in table.items():
            if row["_each"] is not None:
                entry[name] = row["_each"][i]
        per_utterance.append(entry)
    for row in table.values():
        del row["_each"]
    baselines = {k: table[k] for k in (VOLUME_MOUTH, TRAINING_MEAN) if k in table}
    below: list[str] = []
    if VOLUME_MOUTH in table:
        floor = table[VOLUME_MOUTH]["lip_gap_r"]
        below = [m for m in methods if floor is not None and (table[m]["lip_gap_r"] or 0.0) <= floor]
    return {
        "corpus": str(corpus_dir),
        "utterances": len({s.utterance for s in segments}),
        "frames": int(sum(len(s.y) for s in segments)),
        "own_speaker": own,
        "face_distance_iod_pct": distance,
        "vtln_warps": warps,
        "methods": {m: table[m] for m in methods},
        "baselines": baselines,
        "per_utterance": per_utterance,
        "below_volume": below,
    }
