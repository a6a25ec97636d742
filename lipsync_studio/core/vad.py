"""Silence from the audio itself: an energy voice-activity detector on MFCC c0.

Training takes the speaker's neutral from silent frames (``core.training.neutral_from_silence``).
GRID's word alignments mark them (``sil``); a user's own recordings have no alignments, so
this detector marks them instead. It works on a whole utterance at once (not causally, unlike
the rest gate, ``core.rest_gate``), in four steps:

1. Frame level in dB of mean log mel power from c0 (``core.rest_gate.frame_level_db``).
2. The noise floor: the lower envelope of the level whose slope is at most
   ``floor_slope_db_per_s`` either way, f_t = min_s (level_s + slope |t - s|). Like the rest
   gate's floor it settles on pauses and follows a slowly changing room, but it looks both ways,
   so speech from the first frame has a floor too.
3. Speech where the level is more than ``speech_db`` above the floor.
4. Clean-up: speech bursts shorter than ``min_speech_s`` (clicks) become silence, pauses
   shorter than ``min_silence_s`` (stop closures, pauses between words) become speech, and speech
   is widened by ``hangover_s`` on each side, because the lips move before the voice starts and
   after it ends.
"""

from __future__ import annotations

import numpy as np

from lipsync_studio.config import VADConfig
from lipsync_studio.core.rest_gate import frame_level_db
from lipsync_studio.core.timing import contiguous_runs
from lipsync_studio.errors import ParameterError


def noise_floor_db(level_db: np.ndarray, *, slope_db_per_frame: float) -> np.ndarray:
    """The lower envelope f_t = min_s (level_s + slope |t - s|), [shape=(T,)] -> [shape=(T,)].

    Two running minima: forward, min over s <= t of level_s - slope s, plus slope t; and the
    same backward.
    """
    level = np.asarray(level_db, dtype=np.float64)
    if level.size == 0:
        return level
    drift = slope_db_per_frame * np.arange(level.size)
    forward = np.minimum.accumulate(level - drift) + drift
    backward = (np.minimum.accumulate((level + drift)[::-1]))[::-1] - drift
    return np.asarray(np.minimum(forward, backward))


def _drop_short_runs(speech: np.ndarray, *, min_speech: int, min_silence: int) -> np.ndarray:
    """Speech runs shorter than ``min_speech`` frames become silence; then pauses shorter than
    ``min_silence`` frames with speech on both sides become speech (leading and trailing
    silence is kept whatever its length)."""
    out = speech.copy()
    for start, stop in contiguous_runs(speech):
        if stop - start < min_speech:
            out[start:stop] = False
    for start, stop in contiguous_runs(~out):
        if stop - start < min_silence and start > 0 and stop < len(out):
            out[start:stop] = True
    return out


def silent_frames(
    mfcc: np.ndarray,
    *,
    n_mels: int,
    frame_rate: float,
    config: VADConfig | None = None,
) -> np.ndarray:
    """Silent frames of one utterance, from its MFCCs.

    Parameters
    ----------
    mfcc : np.ndarray [shape=(T, n_mfcc)], raw MFCCs (c0 first), as ``MFCCExtractor`` makes them
    n_mels : mel bands behind c0 (``FeatureConfig.n_mels``)
    frame_rate : MFCC frames per second
    config : the detector's thresholds (default ``VADConfig()``)

    Returns
    -------
    np.ndarray [shape=(T,), bool], True where there is no voice
    """
    cfg = config or VADConfig()
    mfcc = np.asarray(mfcc, dtype=np.float64)
    if mfcc.ndim != 2 or mfcc.shape[1] < 1:
        raise ParameterError(f"mfcc must be (T, n_mfcc) with c0 first, got {mfcc.shape}")
    if not (np.isfinite(frame_rate) and frame_rate > 0):
        raise ParameterError(f"frame_rate must be positive, got {frame_rate}")
    if mfcc.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    level = frame_level_db(mfcc[:, 0], n_mels)
    floor = noise_floor_db(level, slope_db_per_frame=cfg.floor_slope_db_per_s / frame_rate)
    speech = level > floor + cfg.speech_db
    speech = _drop_short_runs(
        speech,
        min_speech=int(round(cfg.min_speech_s * frame_rate)),
        min_silence=int(round(cfg.min_silence_s * frame_rate)),
    )
    pad = int(round(cfg.hangover_s * frame_rate))
    if pad and speech.any():
        kernel = np.ones(2 * pad + 1)
        speech = np.convolve(speech.astype(np.float64), kernel, mode="same") > 0.5
    return np.asarray(~speech)
