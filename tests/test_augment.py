"""Multi-condition training copies: the transforms do what they say, and corpus copies are reproducible."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from lipsync_studio.core.augment import augment, coloured_noise, other_voices, quantise, spectral_warp

RATE = 16000


def _peak_hz(y: np.ndarray) -> float:
    spectrum = np.abs(np.fft.rfft(y * np.hanning(len(y))))
    return float(np.argmax(spectrum) * RATE / len(y))


@pytest.mark.parametrize("factor", [0.8, 1.0, 1.25])
def test_a_warp_moves_a_tone_by_its_factor(factor: float) -> None:
    t = np.arange(RATE) / RATE
    tone = 0.5 * np.sin(2 * np.pi * 1000.0 * t)
    warped = spectral_warp(tone, sample_rate=RATE, factor=factor)
    assert warped.shape == tone.shape
    assert _peak_hz(warped[2000:-2000]) == pytest.approx(1000.0 * factor, rel=0.02)


@pytest.mark.parametrize("exponent", [0.0, 1.0, 2.0])
def test_noise_colour_has_its_spectral_slope(exponent: float, rng: np.random.Generator) -> None:
    n = 2**16
    power = np.abs(np.fft.rfft(coloured_noise(n, exponent=exponent, rng=rng))) ** 2
    f = np.arange(len(power))
    band = (f > 50) & (f < n // 4)
    slope = np.polyfit(np.log(f[band]), np.log(power[band]), 1)[0]
    assert slope == pytest.approx(-exponent, abs=0.1)


@pytest.mark.parametrize("bits", [8, 12])
def test_quantising_gives_the_steps_of_linear_pcm(bits: int, rng: np.random.Generator) -> None:
    y = 0.3 * rng.standard_normal(4000)
    q = quantise(y, bits=bits)
    step = 2.0 ** (1 - bits)
    np.testing.assert_allclose(q / step, np.round(q / step), atol=1e-9)
    assert np.abs(q - np.clip(y, -1.0, 1.0 - step)).max() <= step / 2 + 1e-12
    # What soundfile writes as 8-bit PCM reads back as the same steps.
    if bits == 8:
        import io

        buffer = io.BytesIO()
        sf.write(buffer, np.clip(y, -1, 1), RATE, format="WAV", subtype="PCM_U8")
        buffer.seek(0)
        stored = sf.read(buffer)[0]
        np.testing.assert_allclose(stored / step, np.round(stored / step), atol=1e-9)


def test_other_voices_are_moved_away_from_the_talkers(rng: np.random.Generator) -> None:
    t = np.arange(RATE) / RATE
    tone = 0.5 * np.sin(2 * np.pi * 1000.0 * t)
    peaks = [_peak_hz(other_voices(RATE, talkers=[tone], sample_rate=RATE, rng=rng, count=1)[2000:-2000])
             for _ in range(12)]  # fmt: skip
    # Each excerpt gets its own warp in [0.70, 1.45]: the 1 kHz talker moves, by different factors.
    assert all(690.0 <= f <= 1460.0 for f in peaks)
    assert max(peaks) - min(peaks) > 100.0


def test_copies_keep_the_length_and_differ_by_draw(grid_utts: Path, grid_names: list[str]) -> None:
    y = sf.read(grid_utts / f"{grid_names[10]}.wav")[0]
    talkers = [sf.read(grid_utts / f"{n}.wav")[0] for n in grid_names[11:14]]
    a = augment(y, sample_rate=RATE, rng=np.random.default_rng(1), talkers=talkers)
    again = augment(y, sample_rate=RATE, rng=np.random.default_rng(1), talkers=talkers)
    b = augment(y, sample_rate=RATE, rng=np.random.default_rng(2), talkers=talkers)
    assert a.shape == y.shape and np.all(np.isfinite(a)) and np.abs(a).max() <= 1.0
    np.testing.assert_array_equal(a, again)
    assert not np.allclose(a, b)


def test_corpus_copies_share_the_visual_track_and_read_the_same_twice(
    grid_utts: Path, grid_names: list[str]
) -> None:
    from lipsync_studio.data.corpus import read_corpus

    names = grid_names[20:23]
    first = read_corpus(grid_utts, names=names, augment_copies=2, random_state=5)
    second = read_corpus(grid_utts, names=names, augment_copies=2, random_state=5)
    assert first.report.utterances == 3 and len(first.utterances) == 9
    assert [u.condition for u in first.utterances[:3]] == ["", "augmented 1", "augmented 2"]
    recorded, copy = first.utterances[0], first.utterances[1]
    assert copy.name == recorded.name and copy.visual is recorded.visual
    assert copy.mfcc.shape == recorded.mfcc.shape and not np.allclose(copy.mfcc, recorded.mfcc)
    for u, v in zip(first.utterances, second.utterances, strict=True):
        np.testing.assert_array_equal(u.mfcc, v.mfcc)
