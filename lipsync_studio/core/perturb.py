"""Changes to a recording's voice and channel that leave its timing, and so its visual truth, alone.

The building blocks (``pitch_shift``, ``band_limit``, ``resample_through``, ``mu_law``,
``add_at_snr``, ``white_noise``, ``babble``, ``room_impulse_response``, ``reverberate``,
``gain``) take their parameters as arguments, so training augmentation can draw its own. The
robustness benchmark uses one fixed list of them, ``benchmark_conditions``, each with its own seed:

=============  =====================================================================================
name           change to the audio
=============  =====================================================================================
clean          none (the reference every ratio is taken to)
pitch_up_4     formants and pitch up 4 semitones (``librosa.effects.pitch_shift``)
pitch_down_4   formants and pitch down 4 semitones
telephone      300-3400 Hz band-pass, through 8 kHz, 8-bit mu-law companding
white_10db     white noise at 10 dB SNR
babble_10db    other speech at 10 dB SNR: 4 excerpts of another speaker's speech, summed
reverb_045     a synthetic room of RT60 0.45 s (direct path and exponentially decaying noise)
quiet_20db     20 dB quieter
loud_20db      20 dB louder, clipped at full scale as a device's converter would
=============  =====================================================================================

SNR is taken over the whole utterance: the mean power of the speech over the mean power of the
added signal. GRID utterances have about 0.5 s of silence at each end, so over the words alone
(its alignments) ``white_10db`` is 12.8 dB on average (9.9 to 13.8) on 40 held-out utterances.
Additive conditions are not clipped (a device's gain would be set for the mixture); only
``loud_20db`` is, and as GRID is peak-normalised that clips 18 % of the samples on average
(10 to 43 %): it measures a too-hot input level, distortion included. Every condition returns
exactly as many samples as it was given: the building blocks take mono samples ``y``
[shape=(n,)] (anything else is a ``ParameterError``) and return the changed samples
[shape=(n,)], but for ``resample_through``, which returns the signal at the lower rate.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from math import gcd

import numpy as np
import scipy.signal

from lipsync_studio.errors import ParameterError

Transform = Callable[[np.ndarray, int, np.random.Generator], np.ndarray]
"""transform(samples [shape=(n,)], sample_rate, rng) -> samples [shape=(n,)]."""

CLEAN = "clean"
BABBLE = "babble_10db"
BABBLE_TALKERS = 4
"""Excerpts summed into the babble condition."""


def fit_length(y: np.ndarray, n: int) -> np.ndarray:
    """``y`` trimmed, or padded with zeros at the end, to ``n`` samples."""
    if len(y) >= n:
        return y[:n]
    return np.concatenate([y, np.zeros(n - len(y), dtype=y.dtype)])


def _mono(y: np.ndarray) -> np.ndarray:
    y = np.asarray(y, dtype=np.float64)
    if y.ndim != 1:
        raise ParameterError(f"audio must be mono (n,), got shape {y.shape}")
    return y


def pitch_shift(y: np.ndarray, *, sample_rate: int, semitones: float) -> np.ndarray:
    """Formants and pitch moved together by ``semitones`` (phase vocoder and resampling)."""
    import librosa

    y = _mono(y)
    return fit_length(librosa.effects.pitch_shift(y, sr=sample_rate, n_steps=semitones), len(y))


def band_limit(
    y: np.ndarray, *, sample_rate: int, low_hz: float, high_hz: float, order: int = 4
) -> np.ndarray:
    """Zero-phase Butterworth band-pass (the filter runs forwards and backwards: twice ``order``)."""
    y = _mono(y)
    if not 0 < low_hz < high_hz < sample_rate / 2:
        raise ParameterError(f"need 0 < low_hz < high_hz < {sample_rate / 2:g} Hz, got {low_hz}, {high_hz}")
    sos = scipy.signal.butter(order, [low_hz, high_hz], btype="bandpass", fs=sample_rate, output="sos")
    return scipy.signal.sosfiltfilt(sos, y)


def resample_through(y: np.ndarray, *, sample_rate: int, through_rate: int) -> np.ndarray:
    """``y`` resampled to ``through_rate`` and back (polyphase, with anti-aliasing).

    Returns
    -------
    low : np.ndarray [shape=(m,)], the signal at ``through_rate``, for a codec to work on
    """
    y = _mono(y)
    g = gcd(through_rate, sample_rate)
    return scipy.signal.resample_poly(y, through_rate // g, sample_rate // g)


def resample_back(low: np.ndarray, *, through_rate: int, sample_rate: int, n: int) -> np.ndarray:
    """The inverse of ``resample_through``, trimmed or padded to ``n`` samples."""
    g = gcd(through_rate, sample_rate)
    return fit_length(scipy.signal.resample_poly(low, sample_rate // g, through_rate // g), n)


def mu_law(y: np.ndarray, *, bits: int = 8, mu: float = 255.0) -> np.ndarray:
    """Mu-law companding: compress, quantise to ``2**bits`` mid-rise levels, expand.

    Samples beyond full scale are clipped to [-1, 1] first, as an encoder would.
    """
    y = np.clip(_mono(y), -1.0, 1.0)
    compressed = np.sign(y) * np.log1p(mu * np.abs(y)) / np.log1p(mu)
    levels = 2**bits
    index = np.clip(np.floor((compressed + 1.0) / 2.0 * levels), 0, levels - 1)
    decoded = (index + 0.5) / levels * 2.0 - 1.0
    return np.sign(decoded) * np.expm1(np.abs(decoded) * np.log1p(mu)) / mu


def add_at_snr(y: np.ndarray, interference: np.ndarray, *, snr_db: float) -> np.ndarray:
    """``y`` plus ``interference`` scaled so that mean(y^2) / mean(scaled^2) is ``snr_db``.

    Parameters
    ----------
    y, interference : np.ndarray [shape=(n,)]

    Returns
    -------
    np.ndarray [shape=(n,)]
    """
    y, interference = _mono(y), _mono(interference)
    if interference.shape != y.shape:
        raise ParameterError(f"interference has {len(interference)} samples, the speech {len(y)}")
    speech, other = np.mean(y**2), np.mean(interference**2)
    if speech == 0.0 or other == 0.0:
        raise ParameterError("an SNR needs speech and interference that are not silent")
    return y + interference * np.sqrt(speech / other / 10.0 ** (snr_db / 10.0))


def white_noise(n: int, *, rng: np.random.Generator) -> np.ndarray:
    """Gaussian white noise of unit variance, [shape=(n,)]."""
    return rng.standard_normal(n)


def babble(n: int, *, talkers: Sequence[np.ndarray], rng: np.random.Generator, count: int) -> np.ndarray:
    """The sum of ``count`` excerpts of ``n`` samples, each from a random recording of ``talkers``
    at a random offset (a recording shorter than ``n`` is repeated).

    Returns
    -------
    np.ndarray [shape=(n,)]
    """
    if not talkers:
        raise ParameterError("babble needs at least one recording of other speech")
    out = np.zeros(n)
    for _ in range(count):
        source = _mono(talkers[int(rng.integers(len(talkers)))])
        if len(source) < n:
            source = np.tile(source, -(-n // len(source)))
        start = int(rng.integers(0, len(source) - n + 1))
        out += source[start : start + n]
    return out


def room_impulse_response(
    *, rt60: float, sample_rate: int, rng: np.random.Generator, direct_to_reverberant_db: float = 0.0
) -> np.ndarray:
    """A synthetic room: a unit direct path, then Gaussian noise whose level falls 60 dB in ``rt60``.

    The tail starts 1 ms after the direct path, lasts 1.5 ``rt60`` (down 90 dB), and holds the
    direct path's energy over ``10 ** (direct_to_reverberant_db / 10)``. The whole response has
    unit energy, so the level of a broadband signal stays about the same.

    Returns
    -------
    np.ndarray [shape=(int(1.5 * rt60 * sample_rate),)]
    """
    if rt60 <= 0:
        raise ParameterError(f"rt60 must be positive, got {rt60}")
    n = int(1.5 * rt60 * sample_rate)
    t = np.arange(n) / sample_rate
    # Amplitude falls by 10^(-3) (60 dB in energy) over rt60.
    tail = rng.standard_normal(n) * np.exp(-3.0 * np.log(10.0) * t / rt60)
    tail[: int(0.001 * sample_rate) + 1] = 0.0
    tail *= np.sqrt(10.0 ** (-direct_to_reverberant_db / 10.0) / np.sum(tail**2))
    tail[0] = 1.0
    return tail / np.sqrt(np.sum(tail**2))


def reverberate(y: np.ndarray, *, impulse_response: np.ndarray) -> np.ndarray:
    """``y`` convolved with a room impulse response, cut to ``len(y)`` (the last tail is dropped)."""
    y = _mono(y)
    return scipy.signal.fftconvolve(y, _mono(impulse_response))[: len(y)]


def gain(y: np.ndarray, *, db: float, clip: bool = True) -> np.ndarray:
    """``y`` times ``10 ** (db / 20)``, clipped to [-1, 1] (full scale) when ``clip``."""
    out = _mono(y) * 10.0 ** (db / 20.0)
    return np.clip(out, -1.0, 1.0) if clip else out


# -- the fixed test conditions -------------------------------------------------------------------


@dataclass(frozen=True)
class Condition:
    """One test condition: a named, seeded change to the audio.

    Attributes
    ----------
    name : str
    description : str, one line
    seed : int, combined with the utterance's name for the rng of each utterance
    transform : ``Transform``
    """

    name: str
    description: str
    seed: int
    transform: Transform

    def apply(self, samples: np.ndarray, *, sample_rate: int, rng: np.random.Generator) -> np.ndarray:
        """The changed audio, [shape=(n,)] float64 for ``samples`` [shape=(n,)]."""
        samples = _mono(samples)
        out = np.asarray(self.transform(samples, sample_rate, rng), dtype=np.float64)
        if out.shape != samples.shape:
            raise ParameterError(f"condition {self.name} gave {out.shape} samples for {samples.shape}")
        return out


def _clean(y: np.ndarray, sample_rate: int, rng: np.random.Generator) -> np.ndarray:
    return y


def _pitch(y: np.ndarray, sample_rate: int, rng: np.random.Generator, *, semitones: float) -> np.ndarray:
    return pitch_shift(y, sample_rate=sample_rate, semitones=semitones)


def _telephone(y: np.ndarray, sample_rate: int, rng: np.random.Generator) -> np.ndarray:
    band = band_limit(y, sample_rate=sample_rate, low_hz=300.0, high_hz=3400.0)
    line = mu_law(resample_through(band, sample_rate=sample_rate, through_rate=8000), bits=8)
    return resample_back(line, through_rate=8000, sample_rate=sample_rate, n=len(y))


def _white(y: np.ndarray, sample_rate: int, rng: np.random.Generator, *, snr_db: float) -> np.ndarray:
    return add_at_snr(y, white_noise(len(y), rng=rng), snr_db=snr_db)


def _babble(
    y: np.ndarray,
    sample_rate: int,
    rng: np.random.Generator,
    *,
    talkers: Sequence[np.ndarray],
    snr_db: float,
) -> np.ndarray:
    other = babble(len(y), talkers=talkers, rng=rng, count=BABBLE_TALKERS)
    return add_at_snr(y, other, snr_db=snr_db)


def _reverb(y: np.ndarray, sample_rate: int, rng: np.random.Generator, *, rt60: float) -> np.ndarray:
    room = room_impulse_response(rt60=rt60, sample_rate=sample_rate, rng=rng)
    return reverberate(y, impulse_response=room)


def _gain(y: np.ndarray, sample_rate: int, rng: np.random.Generator, *, db: float) -> np.ndarray:
    return gain(y, db=db, clip=True)


CONDITIONS: dict[str, str] = {
    CLEAN: "the audio unchanged",
    "pitch_up_4": "formants and pitch up 4 semitones",
    "pitch_down_4": "formants and pitch down 4 semitones",
    "telephone": "300-3400 Hz band, through 8 kHz, 8-bit mu-law",
    "white_10db": "white noise at 10 dB SNR (over the utterance)",
    BABBLE: f"{BABBLE_TALKERS} excerpts of another speaker at 10 dB SNR",
    "reverb_045": "synthetic room, RT60 0.45 s",
    "quiet_20db": "20 dB quieter",
    "loud_20db": "20 dB louder, clipped at full scale",
}
"""The test conditions in their fixed order, name -> one-line description."""


def benchmark_conditions(
    names: Sequence[str] | None = None, *, babble_talkers: Sequence[np.ndarray] = ()
) -> tuple[Condition, ...]:
    """The fixed test conditions, in ``CONDITIONS`` order, with their seeds.

    Parameters
    ----------
    names : only these (default: all); ``clean`` is always included, first
    babble_talkers : recordings [shape=(m,)] of speech by someone other than the evaluated
        speaker, at the evaluated sample rate; needed for ``babble_10db``
    """
    wanted = list(CONDITIONS) if names is None else [CLEAN, *(n for n in names if n != CLEAN)]
    unknown = [n for n in wanted if n not in CONDITIONS]
    if unknown:
        raise ParameterError(f"unknown condition {unknown[0]!r}; choose from {', '.join(CONDITIONS)}")
    if BABBLE in wanted and not babble_talkers:
        raise ParameterError(f"{BABBLE} needs recordings of another speaker's speech (babble_talkers)")
    transforms: dict[str, Transform] = {
        CLEAN: _clean,
        "pitch_up_4": partial(_pitch, semitones=4.0),
        "pitch_down_4": partial(_pitch, semitones=-4.0),
        "telephone": _telephone,
        "white_10db": partial(_white, snr_db=10.0),
        BABBLE: partial(_babble, talkers=tuple(babble_talkers), snr_db=10.0),
        "reverb_045": partial(_reverb, rt60=0.45),
        "quiet_20db": partial(_gain, db=-20.0),
        "loud_20db": partial(_gain, db=20.0),
    }
    seeds = {name: 1000 + k for k, name in enumerate(CONDITIONS)}
    return tuple(
        Condition(name, CONDITIONS[name], seeds[name], transforms[name])
        for name in CONDITIONS
        if name in set(wanted)
    )


def utterance_rng(condition: Condition, utterance: str) -> np.random.Generator:
    """The rng of one condition on one utterance: the same whichever subset is evaluated."""
    return np.random.default_rng([condition.seed, zlib.crc32(utterance.encode("utf-8"))])
