"""Objective evaluation of conversion (paper section 4.2, extended).

- RMSE of the PCA coefficients (eq. 15), over all frames: meaningful for the model's own speaker,
  whose face the PCA was fitted to.
- Mouth RMSE: the reconstructed mouth landmarks (points 48-67) against the tracked aligned
  shapes, in percent of the inter-ocular distance (points 36, 45).
- Smoothness ratio: mean squared frame-to-frame change of the prediction over that of the truth.
- Correlation: Pearson r per PCA dimension over all frames, averaged over dimensions.

Measures that do not depend on the face's shape, for any speaker (landmarks models):

- Lip-gap r: the inner-lip gap (``core.shape_model.inner_lip_gap``) of the shape reconstructed
  from the prediction against the gap of the speaker's own tracked landmarks; each utterance's
  series is taken about its own mean, and one Pearson r is computed over all frames (pooled),
  and one per utterance (their median is reported too).
- Motion error: the mouth's points (48-67) about each utterance's own mean position, predicted
  against tracked, RMS over the inter-ocular distance, in percent.

Beside the methods, two baselines: the training mean (a mouth that never moves) and the
volume-driven mouth (``volume_mouth``: a mouth that opens with the loudness c0, as lip-flap
plug-ins drive one). ``evaluate_model`` runs all of them for each method of a model over held-out
segments; ``lipsync evaluate`` and the cross-validation sweep both call it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.shape_model import MOUTH, ShapeModel, inner_lip_gap, interocular_distance
from lipsync_studio.core.training import Segment
from lipsync_studio.errors import ParameterError


def rmse(pred: np.ndarray, truth: np.ndarray) -> float:
    """Eq. 15: sqrt(mean_t ||y_hat_t - y_t||^2), for [shape=(T, K)] arrays."""
    return float(np.sqrt(np.mean(np.sum((pred - truth) ** 2, axis=1))))


def mouth_rmse_iod_pct(pred_shapes: np.ndarray, true_shapes: np.ndarray) -> float:
    """RMS point error of landmarks 48-67 over the inter-ocular distance, in percent.

    Parameters
    ----------
    pred_shapes, true_shapes : np.ndarray [shape=(T, 68, 2)], aligned frame
    """
    err = np.linalg.norm(pred_shapes[:, MOUTH] - true_shapes[:, MOUTH], axis=-1)
    iod = interocular_distance(true_shapes)[:, None]
    return float(100.0 * np.sqrt(np.mean((err / iod) ** 2)))


def smoothness_ratio(preds: Sequence[np.ndarray], truths: Sequence[np.ndarray]) -> float:
    """Mean ||dy_hat||^2 over mean ||dy||^2, differences taken within each utterance."""
    num = np.concatenate([np.sum(np.diff(p, axis=0) ** 2, axis=1) for p in preds])
    den = np.concatenate([np.sum(np.diff(t, axis=0) ** 2, axis=1) for t in truths])
    return float(num.mean() / den.mean())


def mean_correlation(pred: np.ndarray, truth: np.ndarray) -> float:
    """Pearson r per dimension over all frames, averaged over dimensions (0 for a constant one)."""
    p = pred - pred.mean(axis=0)
    t = truth - truth.mean(axis=0)
    # A constant column's mean need not round back to the constant, which would leave a
    # correlation of rounding noise; it has none.
    varies = (np.ptp(pred, axis=0) > 0) & (np.ptp(truth, axis=0) > 0)
    denom = np.sqrt((p**2).sum(axis=0) * (t**2).sum(axis=0))
    ok = varies & (denom > 0)
    r = np.where(ok, (p * t).sum(axis=0) / np.where(ok, denom, 1.0), 0.0)
    return float(r.mean())


def _centred(series: Sequence[np.ndarray]) -> np.ndarray:
    """The series concatenated, each about its own mean, [shape=(sum T_i,)].

    A constant series is all zeros: its mean need not round back to the constant.
    """
    parts = []
    for a in series:
        a = np.asarray(a, dtype=np.float64)
        parts.append(a - np.mean(a) if a.size and np.ptp(a) > 0 else np.zeros_like(a))
    return np.concatenate(parts) if parts else np.zeros(0)


def _pearson(p: np.ndarray, t: np.ndarray) -> float | None:
    """Pearson r of two centred series, or None when either does not vary."""
    denom = float(np.sqrt((p @ p) * (t @ t)))
    if denom == 0.0:
        return None
    return float(p @ t) / denom


def pooled_correlation(preds: Sequence[np.ndarray], truths: Sequence[np.ndarray]) -> float | None:
    """One Pearson r over all frames, each utterance's series taken about its own mean.

    Parameters
    ----------
    preds, truths : per-utterance series [shape=(T_i,)], paired

    Returns
    -------
    float, or None when the prediction (or the truth) never moves within an utterance
    """
    return _pearson(_centred(preds), _centred(truths))


def utterance_correlations(preds: Sequence[np.ndarray], truths: Sequence[np.ndarray]) -> list[float | None]:
    """Pearson r of each utterance's series, [len = number of utterances] (None where constant)."""
    return [_pearson(_centred([p]), _centred([t])) for p, t in zip(preds, truths, strict=True)]


def motion_error_iod_pct(pred_shapes: Sequence[np.ndarray], true_shapes: Sequence[np.ndarray]) -> float:
    """RMS error of the mouth's motion about each utterance's own mean, over the inter-ocular
    distance, in percent.

    Points 48-67 of each utterance are taken about their mean over that utterance, in the
    prediction and in the truth; the error is the RMS point distance between the two motions
    over the truth's inter-ocular distance (points 36, 45), over every frame and point. A mouth
    that never moves scores the RMS of the truth's own motion.

    Parameters
    ----------
    pred_shapes, true_shapes : per-utterance shapes [shape=(T_i, 68, 2)], aligned frame
    """
    sq, n = 0.0, 0
    for pred, true in zip(pred_shapes, true_shapes, strict=True):
        p = pred[:, MOUTH] - pred[:, MOUTH].mean(axis=0)
        t = true[:, MOUTH] - true[:, MOUTH].mean(axis=0)
        err = np.linalg.norm(p - t, axis=-1) / interocular_distance(true)[:, None]
        sq += float(np.sum(err**2))
        n += err.size
    return float(100.0 * np.sqrt(sq / max(n, 1)))


def evaluate_predictions(
    preds: Sequence[np.ndarray],
    truths: Sequence[np.ndarray],
    pred_shapes: Sequence[np.ndarray] | None = None,
    true_shapes: Sequence[np.ndarray | None] | None = None,
) -> dict[str, Any]:
    """All metrics for one method over a set of utterances (lists of per-utterance arrays).

    The shape measures need both shape lists (landmarks corpora); they are None otherwise:
    ``mouth_rmse_iod_pct``, ``lip_gap_r`` (pooled), ``lip_gap_r_median``, ``lip_gap_r_each``
    (one per utterance) and ``motion_error_iod_pct``.
    """
    p, t = np.vstack(preds), np.vstack(truths)
    out: dict[str, Any] = {
        "rmse": rmse(p, t),
        "mouth_rmse_iod_pct": None,
        "smoothness_ratio": smoothness_ratio(preds, truths),
        "corr": mean_correlation(p, t),
        "lip_gap_r": None,
        "lip_gap_r_median": None,
        "lip_gap_r_each": None,
        "motion_error_iod_pct": None,
    }
    if pred_shapes is not None and true_shapes is not None:
        truth_list = [s for s in true_shapes if s is not None]
        if len(truth_list) == len(pred_shapes):
            out["mouth_rmse_iod_pct"] = mouth_rmse_iod_pct(np.vstack(pred_shapes), np.vstack(truth_list))
            pred_gaps = [inner_lip_gap(s) for s in pred_shapes]
            true_gaps = [inner_lip_gap(s) for s in truth_list]
            each = utterance_correlations(pred_gaps, true_gaps)
            known = [r for r in each if r is not None]
            out["lip_gap_r"] = pooled_correlation(pred_gaps, true_gaps)
            out["lip_gap_r_median"] = float(np.median(known)) if known else None
            out["lip_gap_r_each"] = each
            out["motion_error_iod_pct"] = motion_error_iod_pct(pred_shapes, truth_list)
    return out


def lip_gap_direction(model: AudioVisualModel) -> np.ndarray:
    """The direction in which the mouth opens fastest, in PCA coefficients, [shape=(K,)].

    With u = (y - mu_y) / s_y the training coefficients standardised (uncorrelated, unit
    variance), e is the unit gradient of the inner-lip gap in u at the training mean; the
    returned direction is s_y * e, one standard deviation of training motion along e.
    """
    if not isinstance(model.visual_model, ShapeModel):
        raise ParameterError("the lip gap needs a landmarks model")
    mean, scale = model.y_norm.mean, model.y_norm.scale
    k = len(mean)
    step = 0.05
    grad = np.empty(k)
    for j in range(k):
        offset = np.zeros(k)
        offset[j] = step * scale[j]
        shapes = model.visual_model.inverse_transform(np.stack([mean + offset, mean - offset]))
        gaps = inner_lip_gap(shapes)
        grad[j] = (gaps[0] - gaps[1]) / (2 * step)
    norm = float(np.linalg.norm(grad))
    if norm == 0.0:
        raise ParameterError("this model's shapes do not move the inner lips")
    return np.asarray(scale * grad / norm)


def volume_mouth(model: AudioVisualModel, segments: Sequence[Segment]) -> list[np.ndarray]:
    """The volume-driven mouth: PCA coefficients that open the mouth with the loudness c0.

    y_t = mu_y + d (c0_t - mean_u c0) / sd(c0), with d from ``lip_gap_direction``, the mean
    taken over each utterance u and sd the within-utterance standard deviation of c0 pooled
    over ``segments``: one standard deviation of loudness opens the mouth by one standard
    deviation of the training speaker's motion. This is the floor a method must beat: the raw
    loudness that cheap lip-flap plug-ins and most avatar apps drive a mouth with.

    Parameters
    ----------
    segments : each with raw MFCCs ``x`` [shape=(T_i, 13)], c0 first

    Returns
    -------
    list of np.ndarray [shape=(T_i, K)]
    """
    direction = lip_gap_direction(model)
    loudness = _centred([s.x[:, 0] for s in segments])
    sd = float(np.sqrt(np.mean(loudness**2))) if len(loudness) else 0.0
    sd = sd if sd > 0 else 1.0
    out = []
    for s in segments:
        c0 = s.x[:, 0] - np.mean(s.x[:, 0])
        out.append(model.y_norm.mean + np.outer(c0 / sd, direction))
    return out


TRAINING_MEAN = "training mean"
"""The baseline row: every frame predicted as the training mean of y (a model that does not listen)."""
VOLUME_MOUTH = "volume-driven mouth"
"""The baseline row of ``volume_mouth``: a mouth that opens with the loudness (landmarks models)."""


def evaluate_model(
    model: AudioVisualModel,
    segments: Sequence[Segment],
    methods: Sequence[str],
    *,
    history: int | None = None,
    baseline: bool = True,
    volume: bool = False,
    predictions: Mapping[str, Sequence[np.ndarray]] | None = None,
) -> dict[str, dict[str, Any]]:
    """Every metric of each method over held-out segments, and of the baselines.

    Parameters
    ----------
    model : the model to evaluate
    segments : ``core.training.make_segments`` of utterances it was not trained on
    methods : names from ``config.METHODS`` that the model has
    history : L for the proposed method (default: the model's)
    baseline : add a ``TRAINING_MEAN`` row, whose RMSE (eq. 15) any model must beat
    volume : add a ``VOLUME_MOUTH`` row (landmarks models), whose lip-gap r any model must beat
    predictions : per-segment predictions [shape=(T, K)] already made for some methods, so a
        caller that needs them too converts once (the others are converted here)

    Returns
    -------
    dict method -> ``evaluate_predictions`` of that method
    """
    truths = [s.y for s in segments]
    shapes = [s.shapes for s in segments] if model.kind == "landmarks" else None
    given = predictions or {}
    rows = {
        m: list(given[m]) if m in given else [model.convert(s.x, m, history) for s in segments]
        for m in methods
    }
    if baseline:
        rows[TRAINING_MEAN] = [np.broadcast_to(model.y_norm.mean, t.shape) for t in truths]
    if volume and shapes:
        rows[VOLUME_MOUTH] = volume_mouth(model, segments)
    out: dict[str, dict[str, Any]] = {}
    for method, preds in rows.items():
        pred_shapes = [model.visual_model.inverse_transform(p) for p in preds] if shapes else None
        out[method] = evaluate_predictions(preds, truths, pred_shapes, shapes)
    return out
