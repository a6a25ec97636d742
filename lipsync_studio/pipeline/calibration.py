"""Voice calibrations: a model adapted to one speaker from their speech, or from their tracked video.

``calibrate_voice`` takes recordings of a voice (``lipsync adapt SPEECH...``, the app's Voice >
Calibrate): it chooses the speaker's vocal-tract-length warp and fits the audio side
(``core.adapt.calibrate_audio``). ``calibrate_from_corpus`` takes a tracked corpus of the speaker
(``lipsync adapt --video``, the app's File > New speaker > adapt): the same warp choice, then the
speaker's face and neutral from their track, and the audio and visual sides of every GMM
(``core.adapt.adapt_to_video``). Either gives a model that ``io.voice_file.save_voice`` writes as
a calibration of the model it came from.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from lipsync_studio.config import VTLN_WARPS
from lipsync_studio.core.adapt import (
    MIN_SECONDS,
    REGRESSION_RELEVANCE,
    RELEVANCE,
    adapt_to_video,
    calibrate_audio,
    choose_warp,
)
from lipsync_studio.core.features import MFCCExtractor
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.shape_model import ShapeModel
from lipsync_studio.core.training import make_segments, neutral_from_silence
from lipsync_studio.data.corpus import Corpus
from lipsync_studio.errors import CorpusError, ParameterError
from lipsync_studio.io.audio import load_audio

logger = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


def warped_mfccs(model: AudioVisualModel, signals: Sequence[np.ndarray]) -> dict[float, list[np.ndarray]]:
    """Raw MFCCs of ``signals`` (16 kHz, [shape=(n_i,)]) under every warp of ``VTLN_WARPS``."""
    out = {}
    for warp in VTLN_WARPS:
        extractor = MFCCExtractor(replace(model.feature_config, vtln_warp=warp))
        out[warp] = [extractor(np.asarray(y, dtype=np.float64)) for y in signals]
    return out


def with_warp(model: AudioVisualModel, warp: float) -> AudioVisualModel:
    """``model`` listening through the filterbank warped by ``warp``."""
    return replace(model, feature_config=replace(model.feature_config, vtln_warp=warp))


def calibrate_voice(
    model: AudioVisualModel, signals: Sequence[np.ndarray], *, relevance: float = RELEVANCE
) -> AudioVisualModel:
    """``model`` calibrated to the voice of ``signals``: recordings at the model's rate
    [shape=(n_i,)], 20 s or more adapting well.

    Raises
    ------
    ParameterError
        when there is less than ``core.adapt.MIN_SECONDS`` of speech.
    """
    rate = model.feature_config.sample_rate
    seconds = sum(len(y) for y in signals) / rate
    if seconds < MIN_SECONDS:
        raise ParameterError(
            f"{seconds:.1f} s of speech is too little to calibrate a voice; "
            f"give at least {MIN_SECONDS:g} s (20 s or more adapts better)"
        )
    by_warp = warped_mfccs(model, signals)
    warp = choose_warp(model, by_warp)
    logger.info("voice calibration: warp %.2f from %.1f s of speech", warp, seconds)
    return calibrate_audio(with_warp(model, warp), by_warp[warp], relevance=relevance)


def calibrate_from_corpus(
    model: AudioVisualModel,
    corpus: Corpus,
    *,
    relevance: float = REGRESSION_RELEVANCE,
    info: dict[str, Any] | None = None,
    progress: Progress | None = None,
) -> AudioVisualModel:
    """``model`` adapted to the speaker of a tracked landmarks corpus: voice and face.

    Parameters
    ----------
    corpus : the speaker's utterances (``data.corpus.read_corpus``), one speaker's
    info : added to the calibration's description (``meta["voice"]``), e.g. the videos' folder
    progress : called as progress(done, total) over the steps

    Raises
    ------
    CorpusError
        for a features corpus, or one whose frames never have both audio and a tracked face.
    """
    if corpus.kind != "landmarks" or not isinstance(model.visual_model, ShapeModel):
        raise CorpusError(
            f"{corpus.root}: adapting to a speaker needs their tracked landmarks and a landmarks model"
        )
    steps = 4
    rate = model.feature_config.sample_rate
    signals = [load_audio(u.audio_path, rate).samples for u in corpus.utterances]
    if progress:
        progress(1, steps)
    by_warp = warped_mfccs(model, signals)
    warp = choose_warp(model, by_warp)
    warped = with_warp(model, warp)
    utterances = [replace(u, mfcc=m) for u, m in zip(corpus.utterances, by_warp[warp], strict=True)]
    if progress:
        progress(2, steps)
    frames = np.concatenate([u.visual[u.valid] for u in utterances])
    face = model.visual_model.align(frames).mean(axis=0)
    speaker = utterances[0].speaker
    segments = make_segments(utterances, model.visual_model, warped.feature_config, faces={speaker: face})
    if not segments:
        raise CorpusError(f"{corpus.root}: no frame has both audio and a tracked face")
    neutral = neutral_from_silence(segments, model.visual_model.with_face(face))
    if progress:
        progress(3, steps)
    described = {
        "utterances": len({s.utterance for s in segments}),
        "corpus": str(corpus.root),
        **(info or {}),
    }
    adapted = adapt_to_video(
        warped,
        [s.x for s in segments],
        [s.y for s in segments],
        face=face,
        neutral=neutral,
        relevance=relevance,
        info=described,
    )
    if progress:
        progress(4, steps)
    logger.info(
        "adapted to %s: warp %.2f, %.1f s of %d utterances",
        corpus.root, warp, adapted.meta["voice"]["seconds"], described["utterances"],
    )  # fmt: skip
    return adapted
