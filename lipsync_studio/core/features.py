"""MFCC audio features with causal framing, batch and streaming.

Frame k covers samples ``[k * hop, k * hop + win)`` of the pre-emphasised 16 kHz signal, with no
centre padding, so frame k is complete once sample ``k * hop + win - 1`` has arrived. The batch
and streaming paths share one per-frame kernel and give the same coefficients.
"""

from __future__ import annotations

from functools import cached_property, lru_cache

import numpy as np
import scipy.fft

from lipsync_studio.config import FeatureConfig
from lipsync_studio.errors import ParameterError

# Power floor added to every mel band: about -90 dB below a full-scale sine, so digital
# silence maps to the same place as a very quiet room instead of log(0).
_POWER_FLOOR = 1e-7


@lru_cache(maxsize=8)
def _mel_basis(config: FeatureConfig) -> np.ndarray:
    """The filterbank for one feature config, built once per process (librosa is slow at it)."""
    import librosa

    basis = librosa.filters.mel(
        sr=config.sample_rate,
        n_fft=config.n_fft,
        n_mels=config.n_mels,
        fmin=config.fmin,
        fmax=config.fmax,
        htk=True,
    )
    basis = np.ascontiguousarray(basis.T.astype(np.float64))
    basis.flags.writeable = False
    return basis


class MFCCExtractor:
    """Batch MFCC extraction (13 coefficients including c0 by default).

    Parameters
    ----------
    config : FeatureConfig
    """

    def __init__(self, config: FeatureConfig | None = None) -> None:
        self.config = config or FeatureConfig()

    @cached_property
    def window(self) -> np.ndarray:
        """Hamming window [shape=(win_length,)]."""
        return np.hamming(self.config.win_length)

    @property
    def mel_basis(self) -> np.ndarray:
        """Mel filterbank [shape=(n_fft // 2 + 1, n_mels)] (transposed for right-multiplication)."""
        return _mel_basis(self.config)

    def n_frames(self, n_samples: int) -> int:
        """Number of complete causal frames in ``n_samples`` samples."""
        c = self.config
        if n_samples < c.win_length:
            return 0
        return 1 + (n_samples - c.win_length) // c.hop_length

    def preemphasise(self, y: np.ndarray, previous: float = 0.0) -> np.ndarray:
        """y[n] - a * y[n-1], with ``previous`` as y[-1] (causal; 0 at the start of a signal)."""
        a = self.config.preemphasis
        out = np.empty(len(y), dtype=np.float64)
        if len(y) == 0:
            return out
        out[0] = y[0] - a * previous
        out[1:] = y[1:] - a * y[:-1]
        return out

    def frames_to_mfcc(self, frames: np.ndarray) -> np.ndarray:
        """MFCCs of pre-emphasised frames.

        Parameters
        ----------
        frames : np.ndarray [shape=(T, win_length)]

        Returns
        -------
        np.ndarray [shape=(T, n_mfcc)], float64
        """
        c = self.config
        spectrum = np.fft.rfft(frames * self.window, n=c.n_fft, axis=1)
        power = spectrum.real**2 + spectrum.imag**2
        mel = power @ self.mel_basis + _POWER_FLOOR
        log_mel = np.log(np.maximum(mel, c.log_floor))
        # Copy the kept columns, so the (T, n_mels) DCT output is not held alive by a view.
        return scipy.fft.dct(log_mel, type=2, norm="ortho", axis=1)[:, : c.n_mfcc].copy()

    def __call__(self, y: np.ndarray) -> np.ndarray:
        """MFCCs of a whole mono signal at ``config.sample_rate``.

        Parameters
        ----------
        y : np.ndarray [shape=(n,)]

        Returns
        -------
        np.ndarray [shape=(T, n_mfcc)] with T = 1 + (n - win) // hop (0 rows if n < win)
        """
        y = np.asarray(y, dtype=np.float64)
        if y.ndim != 1:
            raise ParameterError(f"audio must be mono (n,), got shape {y.shape}")
        c = self.config
        t = self.n_frames(len(y))
        if t == 0:
            return np.zeros((0, c.n_mfcc))
        pre = self.preemphasise(y)
        frames = np.lib.stride_tricks.sliding_window_view(pre, c.win_length)[:: c.hop_length][:t]
        return self.frames_to_mfcc(frames)


class StreamingMFCC:
    """Causal streaming MFCCs: feed blocks of any size, get each frame once its window is complete.

    ``push(block)`` returns the (k, n_mfcc) frames completed by that block, identical to the
    rows the batch ``MFCCExtractor`` gives for the whole signal.
    """

    def __init__(self, config: FeatureConfig | None = None) -> None:
        self.extractor = MFCCExtractor(config)
        self.reset()

    def reset(self) -> None:
        c = self.extractor.config
        self._buffer = np.zeros(0, dtype=np.float64)
        self._last_sample = 0.0
        self.frames_emitted = 0
        self._n_mfcc = c.n_mfcc

    def push(self, block: np.ndarray) -> np.ndarray:
        """Append samples [shape=(n,)] and return the newly completed frames [shape=(k, n_mfcc)]."""
        block = np.asarray(block, dtype=np.float64).reshape(-1)
        c = self.extractor.config
        if len(block):
            pre = self.extractor.preemphasise(block, self._last_sample)
            self._last_sample = float(block[-1])
            self._buffer = np.concatenate([self._buffer, pre])
        t = self.extractor.n_frames(len(self._buffer))
        if t == 0:
            return np.zeros((0, self._n_mfcc))
        frames = np.lib.stride_tricks.sliding_window_view(self._buffer, c.win_length)[:: c.hop_length][:t]
        out = self.extractor.frames_to_mfcc(frames)
        self._buffer = self._buffer[t * c.hop_length :]
        self.frames_emitted += t
        return out
