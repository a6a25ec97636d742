"""Multi-condition training: random voice and channel changes drawn for each training copy.

Changing the voice or the channel of an utterance does not change its timing, so an altered
copy keeps the utterance's visual track as its target. Each copy draws its own chain, in the
order sound takes from a mouth to a file:

1. voice (p 0.7): a vocal-tract-length warp of the spectrum by a factor in [0.80, 1.25]
   (``spectral_warp``: formants and harmonics move together, as with a longer or shorter tract);
2. room (p 0.4): a synthetic room, RT60 0.15-1.0 s, direct-to-reverberant -3 to +6 dB;
3. band (p 0.5): a band limit, low edge 60-400 Hz, high edge 2.8-7.6 kHz;
4. noise (p 0.7): white, pink or brown noise, or other voices (two draws in five), at 0-25 dB
   SNR. Other voices are 3-6 excerpts of other training utterances, each given a voice of its
   own by a warp in [0.70, 1.45] and half of them played backwards, so the babble is not the
   speaker's own voice saying other words;
5. line (p 0.3): through 8 kHz with mu-law companding at 6-10 bits;
6. level: a gain of -30 to +12 dB, clipped at full scale;
7. file (p 0.2): stored as linear PCM of 8-12 bits, where quiet pauses round to exact zeros
   and single steps.

These are training draws only. The benchmark's test conditions (``core.perturb.CONDITIONS``)
are fixed changes made by other means (a phase-vocoder pitch shift, another speaker's babble),
and are never drawn here.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.signal

from lipsync_studio.core.perturb import (
    add_at_snr,
    babble,
    band_limit,
    fit_length,
    gain,
    mu_law,
    resample_back,
    resample_through,
    reverberate,
    room_impulse_response,
    white_noise,
)
from lipsync_studio.errors import ParameterError

WARP_RANGE = (0.80, 1.25)
"""Vocal-tract-length warp factors: about a child's to a large adult's tract, against the corpus's."""

OTHER_VOICE_RANGE = (0.70, 1.45)
"""Warp factors that turn a training utterance into another voice for babble: wider than
``WARP_RANGE``, as a background talker need not sound like anyone the model is for."""


def spectral_warp(y: np.ndarray, *, sample_rate: int, factor: float) -> np.ndarray:
    """Warp the short-time magnitude spectrum's frequency axis by ``factor``, keeping the phase.

    |Y(f)| = |X(f / factor)|: ``factor`` > 1 moves every formant up (a shorter vocal tract).
    Unlike a phase-vocoder pitch shift, timing and frame phases are untouched.

    ``y`` [shape=(n,)] in, as many samples out.
    """
    if not 0.5 <= factor <= 2.0:
        raise ParameterError(f"a warp factor must be in [0.5, 2], got {factor}")
    y = np.asarray(y, dtype=np.float64)
    nperseg = 512
    _, _, spec = scipy.signal.stft(y, fs=sample_rate, nperseg=nperseg, noverlap=3 * nperseg // 4)
    bins = np.arange(spec.shape[0], dtype=np.float64)
    source = bins / factor
    magnitude = np.abs(spec)
    warped = np.empty_like(magnitude)
    for k in range(magnitude.shape[1]):
        warped[:, k] = np.interp(source, bins, magnitude[:, k], right=0.0)
    _, out = scipy.signal.istft(
        warped * np.exp(1j * np.angle(spec)), fs=sample_rate, nperseg=nperseg, noverlap=3 * nperseg // 4
    )
    return fit_length(out, len(y))


def coloured_noise(n: int, *, exponent: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise whose power falls as 1 / f^exponent (0 white, 1 pink, 2 brown), [shape=(n,)]."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    f = np.arange(len(spectrum), dtype=np.float64)
    f[0] = 1.0
    return np.fft.irfft(spectrum / f ** (exponent / 2.0), n=n)


def other_voices(
    n: int, *, talkers: Sequence[np.ndarray], sample_rate: int, rng: np.random.Generator, count: int
) -> np.ndarray:
    """Babble of ``count`` other voices: excerpts of ``talkers`` (as ``core.perturb.babble``), each
    warped by its own factor in ``OTHER_VOICE_RANGE`` and, with p 0.5, reversed in time.

    Returns
    -------
    np.ndarray [shape=(n,)]
    """
    out = np.zeros(n)
    for _ in range(count):
        excerpt = babble(n, talkers=talkers, rng=rng, count=1)
        factor = float(np.exp(rng.uniform(*np.log(OTHER_VOICE_RANGE))))
        excerpt = spectral_warp(excerpt, sample_rate=sample_rate, factor=factor)
        out += excerpt[::-1] if rng.random() < 0.5 else excerpt
    return out


def augment(
    y: np.ndarray, *, sample_rate: int, rng: np.random.Generator, talkers: Sequence[np.ndarray]
) -> np.ndarray:
    """One random multi-condition copy of ``y`` (see the module docstring for the draws).

    Parameters
    ----------
    y : np.ndarray [shape=(n,)], speech at ``sample_rate``
    talkers : other utterances' audio, the pool for other-speech noise

    Returns
    -------
    np.ndarray [shape=(n,)]
    """
    out = np.asarray(y, dtype=np.float64)
    n = len(out)
    if rng.random() < 0.7:
        factor = float(np.exp(rng.uniform(*np.log(WARP_RANGE))))
        out = spectral_warp(out, sample_rate=sample_rate, factor=factor)
    if rng.random() < 0.4:
        room = room_impulse_response(
            rt60=float(rng.uniform(0.15, 1.0)),
            sample_rate=sample_rate,
            rng=rng,
            direct_to_reverberant_db=float(rng.uniform(-3.0, 6.0)),
        )
        out = reverberate(out, impulse_response=room)
    if rng.random() < 0.5:
        high = min(float(rng.uniform(2800.0, 7600.0)), 0.95 * sample_rate / 2)
        out = band_limit(out, sample_rate=sample_rate, low_hz=float(rng.uniform(60.0, 400.0)), high_hz=high)
    if rng.random() < 0.7 and np.any(out):
        kind = int(rng.integers(5 if talkers else 3))
        if kind >= 3:
            count = int(rng.integers(3, 7))
            noise = other_voices(n, talkers=talkers, sample_rate=sample_rate, rng=rng, count=count)
        elif kind == 0:
            noise = white_noise(n, rng=rng)
        else:
            noise = coloured_noise(n, exponent=float(kind), rng=rng)
        if np.any(noise):
            out = add_at_snr(out, noise, snr_db=float(rng.uniform(0.0, 25.0)))
    if rng.random() < 0.3:
        low = resample_through(out, sample_rate=sample_rate, through_rate=8000)
        line = mu_law(low, bits=int(rng.integers(6, 11)))
        out = resample_back(line, through_rate=8000, sample_rate=sample_rate, n=n)
    out = gain(out, db=float(rng.uniform(-30.0, 12.0)), clip=True)
    if rng.random() < 0.2:
        out = quantise(out, bits=int(rng.integers(8, 13)))
    return out


def quantise(y: np.ndarray, *, bits: int) -> np.ndarray:
    """Linear PCM of ``bits`` bits, full scale +-1: y rounded to steps of 2^(1 - bits), [shape=(n,)]."""
    if not 2 <= bits <= 24:
        raise ParameterError(f"bits must be 2-24, got {bits}")
    steps = 2.0 ** (bits - 1)
    return np.asarray(np.clip(np.round(np.asarray(y) * steps), -steps, steps - 1) / steps)
