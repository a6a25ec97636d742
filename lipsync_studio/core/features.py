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

WARP_EDGE = 0.85
"""Share of the Nyquist frequency up to which ``warp_frequencies`` scales linearly."""


def warp_frequencies(freqs: np.ndarray, *, warp: float, nyquist: float) -> np.ndarray:
    """The piecewise-linear vocal-tract-length warp of a frequency axis (Lee and Rose).

    f' = alpha f up to f0 = ``WARP_EDGE`` nyquist min(1, 1 / alpha), then a straight line to
    the Nyquist frequency, so the warped axis still spans [0, nyquist].

    Parameters
    ----------
    freqs : np.ndarray [shape=(n,)], Hz, in [0, nyquist]
    warp : alpha > 0

    Returns
    -------
    np.ndarray [shape=(n,)]
    """
    f0 = WARP_EDGE * nyquist * min(1.0, 1.0 / warp)
    upper = warp * f0 + (nyquist - warp * f0) * (freqs - f0) / (nyquist - f0)
    return np.asarray(np.where(freqs <= f0, warp * freqs, upper))


def _warped_filterbank(config: FeatureConfig) -> np.ndarray:
    """librosa's HTK-mel triangles (Slaney area normalisation) evaluated at the warped frequency
    of each FFT bin, [shape=(n_mels, n_fft // 2 + 1)]."""
    import librosa

    nyquist = config.sample_rate / 2
    bins = warp_frequencies(
        np.linspace(0.0, nyquist, 1 + config.n_fft // 2), warp=config.vtln_warp, nyquist=nyquist
    )
    edges = librosa.mel_frequencies(config.n_mels + 2, fmin=config.fmin, fmax=config.fmax, htk=True)
    widths = np.diff(edges)
    ramps = edges[:, None] - bins[None, :]
    rising = -ramps[:-2] / widths[:-1, None]
    falling = ramps[2:] / widths[1:, None]
    weights = np.maximum(0.0, np.minimum(rising, falling))
    return np.asarray(weights * (2.0 / (edges[2:] - edges[:-2]))[:, None])


@lru_cache(maxsize=16)
def _mel_basis(config: FeatureConfig) -> np.ndarray:
    """The filterbank for one feature config, built once per process (librosa is slow at it).

    Unwarped, it is librosa's own filterbank, bit for bit as models were trained with it.
    """
    import librosa

    if config.vtln_warp == 1.0:
        basis = librosa.filters.mel(
            sr=config.sample_rate,
            n_fft=config.n_fft,
            n_mels=config.n_mels,
            fmin=config.fmin,
            fmax=config.fmax,
            htk=True,
        )
    else:
        basis = _warped_filterbank(config)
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
        # |X|^2 from the spectrum's own (re, im) pairs, squared in place: no complex temporaries
        # (a third of the front end's time on a minute of audio went to them).
        pairs = spectrum.view(np.float64)
        np.multiply(pairs, pairs, out=pairs)
        power = pairs[:, 0::2] + pairs[:, 1::2]
        # The floor maps digital silence to a very quiet room instead of log(0).
        mel = power @ self.mel_basis
        mel += c.power_floor
        log_mel = np.log(np.maximum(mel, c.log_floor, out=mel), out=mel)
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


CMVN_BLOCK = 30000
"""Frames (5 minutes) ``RunningCMVN`` normalises at a time, bounding the memory of long inputs."""


class RunningCMVN:
    """Causal running cepstral mean and variance normalisation of MFCC frames.

    For each coefficient, with n_t = min(t + 1, W) frames of memory (W = ``cmvn_window`` s):

        m_t = m_{t-1} + (x_t - m_{t-1}) / n_t          running mean (m_0 = x_0)
        q_t = q_{t-1} + (x_t^2 - q_{t-1}) / n_t        running mean of squares
        v_t = (N0 v0 + n_t (q_t - m_t^2)) / (N0 + n_t)  variance, with a prior of N0 frames
        z_t = (x_t - m_t) / sqrt(v_t)

    so the memory grows from the first frame to W frames and then forgets exponentially.
    The mean has no prior, which makes z exactly invariant to a gain (a constant added to c0)
    and to a fixed channel (a constant added to every coefficient) from the first frame; the
    variance's prior ``v0`` (the training corpus's within-utterance variance) keeps the first
    frames finite. ``__call__`` (a whole sequence, vectorised) and ``step`` (one frame, the
    live path) give the same numbers.

    Parameters
    ----------
    config : FeatureConfig, for ``cmvn_window``, ``cmvn_prior_frames`` and the frame rate
    prior_variance : np.ndarray [shape=(n_mfcc,)], v0
    """

    def __init__(self, config: FeatureConfig, prior_variance: np.ndarray) -> None:
        self.window = max(int(round(config.cmvn_window * config.frame_rate)), 1)
        self.prior_frames = float(config.cmvn_prior_frames)
        self.prior_variance = np.asarray(prior_variance, dtype=np.float64)
        if self.prior_variance.shape != (config.n_mfcc,) or not np.all(self.prior_variance > 0):
            raise ParameterError(
                f"the CMVN prior variance must be {config.n_mfcc} positive values, got {self.prior_variance}"
            )
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next frame starts a new utterance."""
        self._n = 0
        self._mean = np.zeros_like(self.prior_variance)
        self._square = np.zeros_like(self.prior_variance)

    def _normalise(
        self, x: np.ndarray, mean: np.ndarray, square: np.ndarray, n: np.ndarray | float
    ) -> np.ndarray:
        variance = np.maximum(square - mean**2, 0.0)
        pooled = (self.prior_frames * self.prior_variance + n * variance) / (self.prior_frames + n)
        return (x - mean) / np.sqrt(pooled)

    def step(self, frame: np.ndarray) -> np.ndarray:
        """One frame [shape=(n_mfcc,)] -> normalised [shape=(n_mfcc,)]."""
        x = np.asarray(frame, dtype=np.float64)
        self._n = min(self._n + 1, self.window)
        self._mean = self._mean + (x - self._mean) / self._n
        self._square = self._square + (x * x - self._square) / self._n
        return self._normalise(x, self._mean, self._square, float(self._n))

    def __call__(self, mfcc: np.ndarray) -> np.ndarray:
        """A whole sequence from a fresh state: [shape=(T, n_mfcc)] -> [shape=(T, n_mfcc)].

        Worked through in blocks of ``CMVN_BLOCK`` frames, each carrying the state on, so an
        hour of frames needs memory for the output only. The state is left as after the last
        frame, so ``step`` can carry on from it.
        """
        x = np.asarray(mfcc, dtype=np.float64)
        self.reset()
        out = np.empty_like(x)
        for start in range(0, x.shape[0], CMVN_BLOCK):
            out[start : start + CMVN_BLOCK] = self._block(x[start : start + CMVN_BLOCK])
        return out

    def _block(self, x: np.ndarray) -> np.ndarray:
        """Normalise frames [shape=(k, n_mfcc)] that follow the current state, and advance it."""
        n = np.minimum(self._n + np.arange(1, len(x) + 1), self.window).astype(np.float64)[:, None]
        mean, square = self._running(x, self._mean), self._running(x * x, self._square)
        self._n, self._mean, self._square = int(n[-1, 0]), mean[-1].copy(), square[-1].copy()
        return self._normalise(x, mean, square, n)

    def _running(self, x: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """The recursion a_t = a_{t-1} + (x_t - a_{t-1}) / n_t over frames following ``previous``
        (a after ``self._n`` frames), vectorised: growing memory as cumulative sums, then
        exponential forgetting as a first-order filter."""
        import scipy.signal

        w, n0 = self.window, self._n
        out = np.empty_like(x)
        head = min(len(x), w - n0)
        if head > 0:
            # a_t = (n0 a_prev + x_0 + ... + x_t) / (n0 + t + 1) while the memory grows: the
            # recursion, summed up.
            sums = n0 * previous + np.cumsum(x[:head], axis=0)
            out[:head] = sums / (n0 + np.arange(1, head + 1))[:, None]
        head = max(head, 0)
        if len(x) > head:
            keep = 1.0 - 1.0 / w
            last = out[head - 1] if head > 0 else previous
            zi = (keep * last)[None, :]
            tail, _ = scipy.signal.lfilter([1.0 / w], [1.0, -keep], x[head:], axis=0, zi=zi)
            out[head:] = tail
        return out
