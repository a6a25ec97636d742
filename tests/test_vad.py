"""Silence from the audio itself (core.vad): the energy detector on synthetic signals whose
silences are known, its noise floor against the brute-force definition, and on GRID with the
word alignments hidden: the speaker's neutral it gives against the one the alignments give."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import FeatureConfig, VADConfig
from lipsync_studio.core.features import MFCCExtractor
from lipsync_studio.core.rest_gate import frame_level_db
from lipsync_studio.core.training import fit_visual_model, make_segments, neutral_from_silence
from lipsync_studio.core.vad import noise_floor_db, silent_frames
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.errors import ParameterError

FC = FeatureConfig()
FRAME_RATE = FC.sample_rate / FC.hop_length


def _bursts(rng: np.random.Generator, spans: list[tuple[float, float]], seconds: float) -> np.ndarray:
    """Room noise at about -60 dBFS with harmonic 'voiced' bursts at about -20 dBFS in ``spans``."""
    t = np.arange(int(seconds * FC.sample_rate)) / FC.sample_rate
    signal = 1e-3 * rng.standard_normal(t.size)
    voice = np.sum([np.sin(2 * np.pi * 140.0 * k * t) / k for k in range(1, 12)], axis=0)
    for start, stop in spans:
        inside = (t >= start) & (t < stop)
        signal[inside] += 0.05 * voice[inside]
    return signal


def _frames(start: float, stop: float, n: int) -> np.ndarray:
    times = (np.arange(n) * FC.hop_length + FC.win_length / 2) / FC.sample_rate
    return (times >= start) & (times < stop)


def test_silence_of_a_known_signal(rng: np.random.Generator) -> None:
    spans = [(0.8, 1.6), (1.7, 2.4), (3.4, 4.0)]
    mfcc = MFCCExtractor(FC)(_bursts(rng, spans, 5.0))
    silent = silent_frames(mfcc, n_mels=FC.n_mels, frame_rate=FRAME_RATE)
    cfg = VADConfig()
    n = len(mfcc)
    margin = cfg.hangover_s + 0.03
    # Well outside the bursts and their hangover: silence; inside a burst: voice.
    for start, stop in [(0.0, 0.8 - margin), (2.4 + margin, 3.4 - margin), (4.0 + margin, 5.0)]:
        assert silent[_frames(start, stop, n)].all()
    for start, stop in spans:
        assert not silent[_frames(start, stop, n)].any()
    # The 0.1 s pause between the first two bursts is shorter than min_silence_s: voice.
    assert not silent[_frames(1.6, 1.7, n)].any()
    # The hangover: voice continues hangover_s past the end of a burst, then stops.
    assert not silent[_frames(4.0, 4.0 + cfg.hangover_s - 0.03, n)].any()


def test_a_click_is_not_speech(rng: np.random.Generator) -> None:
    mfcc = MFCCExtractor(FC)(_bursts(rng, [(1.0, 1.02)], 2.0))
    assert silent_frames(mfcc, n_mels=FC.n_mels, frame_rate=FRAME_RATE).all()


def test_the_floor_follows_a_slowly_rising_room(rng: np.random.Generator) -> None:
    """Noise rising 10 dB over 5 s is still silence: the floor rises with it."""
    t = np.arange(5 * FC.sample_rate) / FC.sample_rate
    noise = 1e-3 * 10 ** (t / 5 * 10 / 20) * rng.standard_normal(t.size)
    mfcc = MFCCExtractor(FC)(noise)
    assert silent_frames(mfcc, n_mels=FC.n_mels, frame_rate=FRAME_RATE).mean() > 0.99


def test_noise_floor_is_the_sloped_lower_envelope(rng: np.random.Generator) -> None:
    level = rng.normal(-50.0, 10.0, size=300)
    slope = 0.7
    brute = np.min(level[None, :] + slope * np.abs(np.arange(300)[:, None] - np.arange(300)[None, :]), axis=1)
    floor = noise_floor_db(level, slope_db_per_frame=slope)
    np.testing.assert_allclose(floor, brute, atol=1e-9)
    assert np.all(floor <= level)


def test_empty_and_bad_input() -> None:
    assert silent_frames(np.zeros((0, 13)), n_mels=40, frame_rate=100.0).shape == (0,)
    with pytest.raises(ParameterError, match="mfcc"):
        silent_frames(np.zeros(13), n_mels=40, frame_rate=100.0)
    with pytest.raises(ParameterError, match="frame_rate"):
        silent_frames(np.zeros((5, 13)), n_mels=40, frame_rate=0.0)
    with pytest.raises(ParameterError, match="speech_db"):
        VADConfig(speech_db=0.0)


@pytest.mark.slow
def test_grid_neutral_without_alignments(grid_utts: Path, grid_names: list[str]) -> None:
    """The neutral with the .align files hidden: its mouth within 0.5 px RMS of the one the
    alignments give (the issue's bound), on 40 real utterances."""
    names = grid_names[:40]
    aligned = read_corpus(grid_utts, names=names)
    hidden = read_corpus(grid_utts, names=names, alignments=False)
    visual = fit_visual_model(aligned.utterances, "landmarks", 10)
    with_marks = neutral_from_silence(make_segments(aligned.utterances, visual, FC), visual)
    without = neutral_from_silence(make_segments(hidden.utterances, visual, FC), visual)
    mouth = np.r_[48:68]
    distance = np.sqrt(np.mean(np.sum((with_marks[mouth] - without[mouth]) ** 2, axis=1)))
    assert distance < 0.5
    by_align = np.concatenate([u.silent for u in aligned.utterances])
    by_energy = np.concatenate([u.silent for u in hidden.utterances])
    # What the detector calls silence is nearly all silence by the alignments, and it finds
    # most of it (it gives up the edges of words to the hangover).
    assert by_align[by_energy].mean() > 0.97
    assert by_energy[by_align].mean() > 0.8
    # A real utterance's level rises well above its floor while the speaker talks.
    level = frame_level_db(aligned.utterances[0].mfcc[:, 0], FC.n_mels)
    assert np.ptp(level) > VADConfig().speech_db


def test_a_corpus_without_align_files_uses_the_detector(
    grid_utts: Path, grid_names: list[str], tmp_path: Path
) -> None:
    for name in grid_names[:2]:
        for suffix in (".wav", ".npz"):
            shutil.copy(grid_utts / f"{name}{suffix}", tmp_path / f"{name}{suffix}")
    bare = read_corpus(tmp_path)
    hidden = read_corpus(grid_utts, names=sorted(grid_names[:2]), alignments=False)
    for a, b in zip(bare.utterances, hidden.utterances, strict=True):
        np.testing.assert_array_equal(a.silent, b.silent)
        expected = silent_frames(a.mfcc, n_mels=FC.n_mels, frame_rate=FRAME_RATE)
        np.testing.assert_array_equal(a.silent, expected)
