"""A voice's vocal-tract-length warp found as it speaks, with no calibration.

The training speaker's voice is heard through the unwarped filterbank. Another voice is heard
best through the warp alpha (``FeatureConfig.vtln_warp``) under which its features are most
likely under the auxiliary GMM (``core.adapt.choose_warp`` does this on a calibration's speech).
``WarpTracker`` does it causally: it computes the MFCCs at the current warp, keeps the power
spectra of the last ``WINDOW`` frames (a warp only changes how the filterbank reads them), and
every ``DECIDE_EVERY`` frames scores the current warp and its two neighbours in
``config.VTLN_WARPS`` on those frames' speech. It moves to the best neighbour when that is more
likely by ``MARGIN`` nats a frame, so it climbs to the voice's warp a step at a time and stays
there. The same frames in any blocks give the same decisions and the same features: a file
converted whole and the microphone streamed block by block agree.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lipsync_studio.config import VTLN_WARPS
from lipsync_studio.core.adapt import WARP_MARGIN, listening_gmm, marginal_log_likelihood
from lipsync_studio.core.features import StreamingMFCC, _mel_basis
from lipsync_studio.core.model import AudioVisualModel

DECIDE_EVERY = 200
"""Frames (2 s) between two choices of the warp."""
WINDOW = 300
"""Frames (3 s) each choice is scored on."""
MIN_SPEECH = 100
"""Speech frames (1 s) a window needs before a choice is made on it."""
SPEECH_DB = 25.0
"""Frames within this many dB of the window's loud frames (its 95th percentile) are speech."""
MARGIN = WARP_MARGIN
"""How much more likely a neighbouring warp must be, in nats a frame, to be moved to."""

_NATS_PER_DB = np.log(10.0) / 10.0


class WarpTracker:
    """Causal MFCCs at a warp chosen as the voice is heard (see the module docstring).

    Parameters
    ----------
    model : the model whose auxiliary (or conventional) GMM scores the warps
    start : the warp to begin with (default: the model's)

    Attributes
    ----------
    warp : the warp the next frames are computed at
    choices : [(frame, warp)], every change of warp and the frame it applies from
    """

    def __init__(self, model: AudioVisualModel, *, start: float | None = None) -> None:
        self.model = model
        self.gmm = listening_gmm(model)
        self.frames = StreamingMFCC(model.feature_config)
        config = model.feature_config
        self.bases = {w: _mel_basis(replace(config, vtln_warp=w)) for w in VTLN_WARPS}
        self._start = float(config.vtln_warp if start is None else start)
        self.reset()

    def reset(self) -> None:
        """Forget the voice: the next frame starts a new recording at the start warp."""
        self.frames.reset()
        self.warp = min(VTLN_WARPS, key=lambda w: abs(w - self._start))
        self.choices: list[tuple[int, float]] = []
        self._power = np.zeros((0, self.frames.extractor.config.n_fft // 2 + 1))
        self._count = 0

    @property
    def frames_emitted(self) -> int:
        return self._count

    def push(self, block: np.ndarray) -> np.ndarray:
        """Samples [shape=(n,)] -> the MFCCs of the frames they complete [shape=(k, n_mfcc)]."""
        extractor = self.frames.extractor
        frames = self.frames.next_frames(block)
        if len(frames) == 0:
            return np.zeros((0, extractor.config.n_mfcc))
        power = extractor.power_spectrum(frames)
        out = []
        done = 0
        while done < len(power):
            take = min(len(power) - done, DECIDE_EVERY - self._count % DECIDE_EVERY)
            part = power[done : done + take]
            out.append(extractor.cepstrum(extractor.log_mel(part, self.bases[self.warp])))
            self._power = np.concatenate([self._power, part])[-WINDOW:]
            self._count += take
            done += take
            if self._count % DECIDE_EVERY == 0:
                self._decide()
        return np.vstack(out)

    def __call__(self, samples: np.ndarray) -> np.ndarray:
        """MFCCs of a whole signal [shape=(n,)] from a fresh state, [shape=(T, n_mfcc)]."""
        self.reset()
        return self.push(samples)

    def _score(self, warp: float, speech: np.ndarray) -> float:
        extractor = self.frames.extractor
        mfcc = extractor.cepstrum(extractor.log_mel(self._power, self.bases[warp]))
        x = self.model.source_features(mfcc)
        return float(marginal_log_likelihood(self.gmm, x[speech]).mean())

    def _decide(self) -> None:
        level = self.frames.extractor.log_mel(self._power, self.bases[self.warp]).mean(axis=1)
        speech = level > np.percentile(level, 95) - SPEECH_DB * _NATS_PER_DB
        if speech.sum() < MIN_SPEECH:
            return
        i = VTLN_WARPS.index(self.warp)
        neighbours = [VTLN_WARPS[j] for j in (i - 1, i + 1) if 0 <= j < len(VTLN_WARPS)]
        here = self._score(self.warp, speech)
        scores = {w: self._score(w, speech) for w in neighbours}
        best = max(scores, key=lambda w: scores[w])
        if scores[best] > here + MARGIN:
            self.warp = best
            self.choices.append((self._count, best))


def own_warp_mfcc(model: AudioVisualModel, samples: np.ndarray) -> tuple[np.ndarray, float]:
    """A whole recording's MFCCs at its own warp: the one of ``config.VTLN_WARPS`` under which
    its features are most likely (``core.adapt.choose_warp``), for offline conversion.

    Parameters
    ----------
    samples : np.ndarray [shape=(n,)], at the model's rate

    Returns
    -------
    (np.ndarray [shape=(T, n_mfcc)], float) : the MFCCs and the warp
    """
    from lipsync_studio.core.adapt import choose_warp
    from lipsync_studio.core.features import MFCCExtractor

    extractor = MFCCExtractor(model.feature_config)
    frames = StreamingMFCC(model.feature_config).next_frames(np.asarray(samples, dtype=np.float64))
    if len(frames) == 0:
        return np.zeros((0, model.feature_config.n_mfcc)), model.feature_config.vtln_warp
    power = extractor.power_spectrum(frames)
    config = model.feature_config
    by_warp = {
        w: [extractor.cepstrum(extractor.log_mel(power, _mel_basis(replace(config, vtln_warp=w))))]
        for w in VTLN_WARPS
    }
    warp = choose_warp(model, by_warp)
    return by_warp[warp][0], warp
