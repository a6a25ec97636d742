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

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.evaluation import TRAINING_MEAN, VOLUME_MOUTH, evaluate_model
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.shape_model import ShapeModel, interocular_distance
from lipsync_studio.core.training import Segment, make_segments
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.errors import CorpusError

SHAPE_FREE = ("lip_gap_r", "lip_gap_r_median", "motion_error_iod_pct")
"""The measures that do not depend on the face's shape (landmarks models)."""
OWN_SPEAKER = ("rmse", "mouth_rmse_iod_pct", "smoothness_ratio", "corr")
"""The measures that compare PCA coefficients or absolute shapes: the model's own speaker only."""


SAME_FACE_IOD_PCT = 2.0
"""Two mean faces closer than this (RMS point distance over the inter-ocular distance, in
percent) are one person's: the same speaker's sessions differ by a few tenths, two people by
several (GRID s1 against s4: 4.9)."""


def face_distance_iod_pct(model: AudioVisualModel, segments: Sequence[Segment]) -> float | None:
    """How far the mean face of ``segments`` lies from the nearest face the model knows (those it
    was trained on, and a calibration's), RMS point distance over the inter-ocular distance, in
    percent (None for a features model)."""
    visual = model.visual_model
    if not isinstance(visual, ShapeModel):
        return None
    shapes = np.concatenate([s.shapes for s in segments if s.shapes is not None])
    face = shapes.mean(axis=0)
    iod = float(interocular_distance(face[None])[0])
    known = [visual.face_, *visual.faces_]
    gaps = [np.sqrt(np.mean(np.sum((face - f) ** 2, axis=-1))) for f in known]
    return float(100.0 * min(gaps) / iod)


def evaluate_corpus(
    model: AudioVisualModel,
    corpus_dir: str | Path,
    methods: Sequence[str],
    *,
    names: Sequence[str] | None = None,
    history: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Each method of ``model`` on the corpus at ``corpus_dir``, beside the baselines.

    Returns
    -------
    dict with
        ``utterances``, ``frames`` : what was scored
        ``own_speaker`` : whether the corpus's face is one the model knows (nearer than
            ``SAME_FACE_IOD_PCT``, ``face_distance_iod_pct``); when not, the own-speaker
            measures are None
        ``methods`` : method -> measures (``core.evaluation.evaluate_predictions``)
        ``baselines`` : ``TRAINING_MEAN`` and (landmarks models) ``VOLUME_MOUTH`` -> measures
        ``per_utterance`` : [{"utterance": name, method or baseline: lip-gap r}, ...]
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
    segments = make_segments(corpus.utterances, model.visual_model, model.feature_config)
    if not segments:
        raise CorpusError(f"{corpus_dir}: no frame has both audio and a tracked face")
    table = evaluate_model(model, segments, methods, history=history, volume=model.kind == "landmarks")
    distance = face_distance_iod_pct(model, segments)
    own = distance is None or distance < SAME_FACE_IOD_PCT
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
        "methods": {m: table[m] for m in methods},
        "baselines": baselines,
        "per_utterance": per_utterance,
        "below_volume": below,
    }
