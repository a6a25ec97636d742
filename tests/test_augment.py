"""Multi-condition training copies: the transforms do what they say, and corpus copies are reproducible."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from lipsync_studio.core.augment import augment, coloured_noise, spectral_warp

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
