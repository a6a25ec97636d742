"""Objective evaluation of conversion (paper section 4.2, extended).

- RMSE of the PCA coefficients (eq. 15), over all frames.
- Mouth RMSE: the reconstructed mouth landmarks (points 48-67) against the tracked aligned
  shapes, in percent of the inter-ocular distance (points 36, 45), comparable across shape models.
- Smoothness ratio: mean squared frame-to-frame change of the prediction over that of the truth.
- Correlation: Pearson r per PCA dimension over all frames, averaged over dimensions.

``evaluate_model`` runs them for each method of a model over held-out segments, beside the
training-mean baseline; ``lipsync evaluate`` and the cross-validation sweep both call it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.shape_model import MOUTH, interocular_distance
from lipsync_studio.core.training import Segment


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


def evaluate_predictions(
    preds: Sequence[np.ndarray],
    truths: Sequence[np.ndarray],
    pred_shapes: Sequence[np.ndarray] | None = None,
    true_shapes: Sequence[np.ndarray | None] | None = None,
) -> dict[str, float | None]:
    """All metrics for one method over a set of utterances (lists of per-utterance arrays).

    The mouth error needs both shape lists (landmarks corpora); it is None otherwise.
    """
    p, t = np.vstack(preds), np.vstack(truths)
    out: dict[str, float | None] = {
        "rmse": rmse(p, t),
        "mouth_rmse_iod_pct": None,
        "smoothness_ratio": smoothness_ratio(preds, truths),
        "corr": mean_correlation(p, t),
    }
    if pred_shapes is not None and true_shapes is not None:
        truth_list = [s for s in true_shapes if s is not None]
        if len(truth_list) == len(pred_shapes):
            out["mouth_rmse_iod_pct"] = mouth_rmse_iod_pct(np.vstack(pred_shapes), np.vstack(truth_list))
    return out


TRAINING_MEAN = "training mean"
"""The baseline row: every frame predicted as the training mean of y (a model that does not listen)."""


def evaluate_model(
    model: AudioVisualModel,
    segments: Sequence[Segment],
    methods: Sequence[str],
    *,
    history: int | None = None,
    baseline: bool = True,
    predictions: Mapping[str, Sequence[np.ndarray]] | None = None,
) -> dict[str, dict[str, float | None]]:
    """Every metric of each method over held-out segments, and of the training-mean baseline.

    Parameters
    ----------
    model : the model to evaluate
    segments : ``core.training.make_segments`` of utterances it was not trained on
    methods : names from ``config.METHODS`` that the model has
    history : L for the proposed method (default: the model's)
    baseline : add a ``TRAINING_MEAN`` row, whose RMSE (eq. 15) any model must beat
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
    out: dict[str, dict[str, float | None]] = {}
    for method, preds in rows.items():
        pred_shapes = [model.visual_model.inverse_transform(p) for p in preds] if shapes else None
        out[method] = evaluate_predictions(preds, truths, pred_shapes, shapes)
    return out
