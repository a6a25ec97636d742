"""Vocal-tract-length normalisation with no calibration: the warped filterbank, the warp a voice
is heard through, found from a whole file or as the voice is heard, the same in any blocks."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import ConvertConfig, FeatureConfig
from lipsync_studio.core.features import _mel_basis, warp_frequencies


def test_the_warp_moves_the_filters_and_keeps_the_band(rng: np.random.Generator) -> None:
    f = np.linspace(0.0, 8000.0, 257)
    for warp in (0.8, 1.12):
        w = warp_frequencies(f, warp=warp, nyquist=8000.0)
        assert w[0] == 0.0 and np.isclose(w[-1], 8000.0) and np.all(np.diff(w) > 0)
        np.testing.assert_allclose(w[f < 4000], warp * f[f < 4000])
    plain = FeatureConfig()
    # A filter's centre moves by 1 / alpha: at 0.84 each one reads higher frequencies.
    centres = {w: np.argmax(_mel_basis(replace(plain, vtln_warp=w)), axis=0) for w in (0.84, 1.0)}
    assert np.all(centres[0.84][5:] >= centres[1.0][5:]) and np.mean(centres[0.84] > centres[1.0]) > 0.5


def _speech(grid_utts: Path, names: list[str], factor: float | None) -> np.ndarray:
    from lipsync_studio.core.augment import spectral_warp
    from lipsync_studio.io.audio import load_audio

    y = np.concatenate([load_audio(grid_utts / f"{n}.wav").samples for n in names])
    return y if factor is None else spectral_warp(y, sample_rate=16000, factor=factor)


def test_a_higher_voice_is_heard_through_a_lower_warp(
    small_model, grid_utts: Path, grid_names: list[str]
) -> None:
    """The training speaker's own voice keeps the filterbank; with his formants raised by 18 %
    (as a shorter vocal tract would) the warp found is below 1, from the file and as it is heard."""
    from lipsync_studio.core.vtln import WarpTracker, own_warp_mfcc

    names = grid_names[300:304]  # 12 s, not trained on
    own, higher = _speech(grid_utts, names, None), _speech(grid_utts, names, 1.18)
    assert abs(own_warp_mfcc(small_model, own)[1] - 1.0) <= 0.04
    mfcc, warp = own_warp_mfcc(small_model, higher)
    assert warp <= 0.92
    tracker = WarpTracker(small_model)
    tracker(higher)
    assert tracker.warp <= 0.92 and tracker.choices and tracker.choices[0][0] % 200 == 0
    quiet = WarpTracker(small_model)
    quiet(own)
    assert abs(quiet.warp - 1.0) <= 0.04


def test_the_warp_found_as_the_voice_is_heard_is_the_same_in_any_blocks(
    small_model, grid_utts: Path, grid_names: list[str], rng: np.random.Generator
) -> None:
    from lipsync_studio.core.vtln import WarpTracker

    y = _speech(grid_utts, grid_names[300:303], 1.18)
    whole = WarpTracker(small_model)
    expected = whole(y)
    streamed = WarpTracker(small_model)
    parts, start = [], 0
    while start < len(y):
        n = int(rng.integers(1, 900))
        parts.append(streamed.push(y[start : start + n]))
        start += n
    got = np.vstack(parts)
    assert streamed.choices == whole.choices and len(whole.choices) >= 1
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_the_pipeline_finds_the_warp_only_without_a_calibration(
    small_model, grid_utts: Path, grid_names: list[str]
) -> None:
    from lipsync_studio.io.audio import Audio
    from lipsync_studio.pipeline import Pipeline

    pipeline = Pipeline(small_model, None)
    y = _speech(grid_utts, grid_names[300:302], 1.18)
    audio = Audio(
        samples=y.astype(np.float32), sample_rate=16000, source_rate=16000, source_channels=1, path=""
    )
    auto, off = ConvertConfig(), ConvertConfig(vtln="off")
    assert pipeline.finds_warp(auto) and not pipeline.finds_warp(off)
    mfcc_auto, warp = pipeline.mfcc_and_warp(audio, auto)
    mfcc_off, plain = pipeline.mfcc_and_warp(audio, off)
    assert warp < 1.0 and plain == 1.0 and not np.allclose(mfcc_auto, mfcc_off)
    assert pipeline.convert_audio(audio, auto).vtln_warp == warp
    # A calibration fixes the warp: "auto" then hears through the calibration's.
    calibrated = pipeline.with_model(pipeline.calibrate([audio]))
    assert not calibrated.finds_warp(auto)
    assert calibrated.mfcc_and_warp(audio, auto)[1] == calibrated.model.feature_config.vtln_warp
    with pytest.raises(ValueError, match="vtln must be one of"):
        ConvertConfig(vtln="sometimes")
