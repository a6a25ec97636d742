"""The rest gate: the face returns to its neutral when there is no voice.

A GMM maps every input frame to some mouth shape, including silence, where it gives the
corpus's average silent posture (for GRID, lips slightly apart) or, for digital silence and
rooms unlike the corpus, an extrapolation. The gate is a causal voice-activity weight
g_t in [0, 1] from the frame level relative to a tracked noise floor; the pipeline moves the
converted PCA coefficients towards the neutral's, y_t <- y_n + g_t (y_t - y_n), before solving.

Frame level: the mean log mel power of the frame in dB, c0 / sqrt(n_mels) * 10 / ln 10 (the
DCT-II with orthonormal scaling makes c0 the scaled mean of the log mel bands). The noise floor
follows the level down at once and rises at most ``rise_db_per_s``, so it settles on pauses; it
starts at ``floor_max_db`` and never exceeds it, so speech from the first frame is not gated.
"""

from __future__ import annotations

import math

import numpy as np

from lipsync_studio.config import RestGateConfig


def frame_level_db(c0: np.ndarray, n_mels: int) -> np.ndarray:
    """Frame level in dB from MFCC c0, [shape=(T,)]."""
    return np.asarray(c0, dtype=np.float64) / math.sqrt(n_mels) * (10.0 / math.log(10.0))


class RestGate:
    """Causal gate values, one frame at a time (``step``) or for a whole signal (``__call__``).

    Both give the same numbers: ``__call__`` runs the same recursion over the frames.
    """

    def __init__(self, config: RestGateConfig, *, n_mels: int, frame_rate: float) -> None:
        self.config = config
        self.n_mels = n_mels
        self._rise = config.rise_db_per_s / frame_rate
        self._alpha = 1.0 - math.exp(-1.0 / max(config.smoothing_s * frame_rate, 1e-9))
        self.reset()

    def reset(self) -> None:
        self._floor = self.config.floor_max_db
        self._gate = 0.0

    def step(self, c0: float) -> float:
        """Gate value for one frame's c0."""
        cfg = self.config
        level = float(c0) / math.sqrt(self.n_mels) * (10.0 / math.log(10.0))
        self._floor = min(level, self._floor + self._rise, cfg.floor_max_db)
        above = level - self._floor
        target = min(max((above - cfg.open_db) / (cfg.full_db - cfg.open_db), 0.0), 1.0)
        self._gate += self._alpha * (target - self._gate)
        return self._gate

    def __call__(self, c0: np.ndarray) -> np.ndarray:
        """Gate values [shape=(T,)] for c0 [shape=(T,)], from a fresh state, vectorised.

        The floor recursion min(level_t, floor_{t-1} + rise, cap) is a running minimum of
        level_t - rise t shifted back by rise t, capped; the smoothing is a one-pole filter.
        """
        from scipy.signal import lfilter

        cfg = self.config
        level = frame_level_db(c0, self.n_mels)
        if level.size == 0:
            return level
        drift = self._rise * np.arange(level.size)
        floor = np.minimum(np.minimum.accumulate(level - drift) + drift, cfg.floor_max_db)
        target = np.clip((level - floor - cfg.open_db) / (cfg.full_db - cfg.open_db), 0.0, 1.0)
        return np.asarray(lfilter([self._alpha], [1.0, self._alpha - 1.0], target))
