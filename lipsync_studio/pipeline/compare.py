"""The compare set: one clip converted by each compared method, its truth, and their metrics.

Built in one place, :func:`convert_clip`, for the GUI (PCA and weights per method, the truth,
RMSE and smoothness, the waveform) and, through :func:`compare_tracks`, for ``lipsync render``
and the docs gallery (weight tracks with labels). The clip's MFCCs are computed once and every
method converts them; the truth is the corpus landmark track beside the audio, solved by the
same solver, so all tracks share one weight space.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from lipsync_studio.config import COMPARE_METHODS, ConvertConfig
from lipsync_studio.core.evaluation import rmse, smoothness_ratio
from lipsync_studio.core.timing import frame_times
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.io.audio import Audio, load_audio
from lipsync_studio.pipeline.pipeline import Conversion, Pipeline

TRUTH = "truth"
"""The key and label of the ground-truth track in a compare set."""

WAVEFORM_BINS = 2000
"""Min/max pairs drawn for a clip's waveform: one per pixel column of a 2000-pixel-wide plot."""


@dataclass
class ClipResult:
    """What the plots and the head show for one clip.

    Attributes
    ----------
    fps : float, of every track below
    pca : dict method -> np.ndarray [shape=(T, K)] ("truth" when a landmark track exists)
    weights : dict method -> np.ndarray [shape=(T, J)]
    metrics : dict method -> {"rmse": float, "smoothness_ratio": float} against truth
    waveform : (times [shape=(2B,)], values [shape=(2B,)]), the clip's min/max envelope for the
        waveform plot (``waveform_envelope``)
    """

    fps: float
    pca: dict[str, np.ndarray] = field(default_factory=dict)
    weights: dict[str, np.ndarray] = field(default_factory=dict)
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    waveform: tuple[np.ndarray, np.ndarray] = field(default_factory=lambda: (np.zeros(0), np.zeros(0)))

    @property
    def n_frames(self) -> int:
        return min((len(w) for w in self.weights.values()), default=0)

    @property
    def has_truth(self) -> bool:
        return TRUTH in self.pca


def waveform_envelope(
    samples: np.ndarray, rate: int, bins: int = WAVEFORM_BINS
) -> tuple[np.ndarray, np.ndarray]:
    """Min/max envelope of a clip for drawing: (times [shape=(2B,)], values [shape=(2B,)]).

    Made with the conversion, off the GUI thread: a minute of 16 kHz audio is a million
    samples, too many to reduce on the GUI thread within its frame budget.
    """
    n = len(samples)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    bins = max(1, min(bins, n))
    edges = np.linspace(0, n, bins + 1).astype(int)
    lo = np.minimum.reduceat(samples, edges[:-1])
    hi = np.maximum.reduceat(samples, edges[:-1])
    t = edges[:-1] / rate
    return np.repeat(t, 2), np.column_stack([lo, hi]).reshape(-1)


def clip_metrics(pca: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """RMSE (eq. 15) and smoothness ratio of every method's PCA track against the truth.

    Parameters
    ----------
    pca : dict method -> np.ndarray [shape=(T, K)]; no metrics without a "truth" entry
    """
    truth = pca.get(TRUTH)
    if truth is None:
        return {}
    return {
        m: {"rmse": rmse(p, truth), "smoothness_ratio": smoothness_ratio([p], [truth])}
        for m, p in pca.items()
        if m != TRUTH
    }


def compared_methods(pipeline: Pipeline, method: str) -> list[str]:
    """``method`` first, then each of ``COMPARE_METHODS`` the model has: the GUI's set.

    Converting the compared methods with every clip makes the GUI's Compare toggle instant.
    """
    return [method] + [m for m in COMPARE_METHODS if m != method and m in pipeline.model.methods]


def convert_clip(
    pipeline: Pipeline,
    audio: Audio,
    config: ConvertConfig,
    *,
    methods: Sequence[str] | None = None,
    truth: bool = True,
) -> ClipResult:
    """Convert a clip with each method, add the truth when there is one, and measure them.

    Parameters
    ----------
    pipeline : Pipeline
    audio : Audio, the clip; its ``path`` locates the corpus landmark track (``<utt>.npz``)
    config : ConvertConfig, the rate, L, solver and rest gate of every method
    methods : the methods to convert, in order; default ``compared_methods(pipeline,
        config.method)``, so the GUI's Compare toggle has both compared methods at hand
    truth : look for the truth beside the audio

    Returns
    -------
    ClipResult
        at ``config.fps``, the truth weights solved with ``config.solver``; metrics (eq. 15 and
        smoothness) of every method against the truth, empty without one.
    """
    chosen = list(methods) if methods is not None else compared_methods(pipeline, config.method)
    mfcc = pipeline.mfcc(audio, config)
    result = ClipResult(fps=config.fps)
    for method in chosen:
        conversion = pipeline.convert_mfcc(mfcc, audio.seconds, replace(config, method=method))
        result.pca[method] = conversion.pca
        result.weights[method] = conversion.weights
    if truth and audio.path:
        # The frames convert_mfcc gives every method, so the truth lines up with them.
        truth_pca = pipeline.truth_pca(audio.path, frame_times(audio.seconds, config.fps))
        if truth_pca is not None:
            result.pca[TRUTH] = truth_pca
            result.weights[TRUTH] = pipeline.weights(truth_pca, config.solver)
    result.metrics = clip_metrics(result.pca)
    result.waveform = waveform_envelope(audio.samples, audio.sample_rate)
    return result


def compare_tracks(
    pipeline: Pipeline,
    path: str | Path,
    *,
    fps: float,
    methods: Sequence[str] = COMPARE_METHODS,
    truth: bool = True,
    config: ConvertConfig | None = None,
) -> tuple[list[WeightTrack], list[str]]:
    """The compare set of an audio file as weight tracks at ``fps``, with their labels.

    Each method's track equals ``pipeline.convert_file(path, config)`` with that method and
    ``fps``; the truth (label "truth", last) is there when the corpus track is beside the audio.

    Parameters
    ----------
    pipeline : Pipeline
    path : the audio file
    fps : frames per second of every track
    methods : the methods, in order (labels are the method names)
    truth : add the truth when there is one
    config : L, solver and rest gate (its method and fps are replaced); default ConvertConfig()

    Returns
    -------
    (tracks, labels) : list[WeightTrack], list[str] of the same length
    """
    at_rate = replace(config or ConvertConfig(), fps=fps)
    audio = load_audio(path, pipeline.model.feature_config.sample_rate)
    result = convert_clip(pipeline, audio, at_rate, methods=methods, truth=truth)
    labels = list(result.pca)
    tracks = []
    for label in labels:
        conversion = Conversion(label, fps, result.pca[label], result.weights[label])
        if label == TRUTH:
            track = replace(pipeline.track(conversion, audio, at_rate), params={"method": TRUTH})
        else:
            track = pipeline.track(conversion, audio, replace(at_rate, method=label))
        tracks.append(track)
    return tracks, labels
