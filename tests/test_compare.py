"""The compare set (pipeline.compare) on GRID speech with the bundled model and head.

The references are the single-method paths it must agree with: ``Pipeline.convert_file`` for
each method, ``Pipeline.truth_track`` for the truth, and eq. 15 written out for the RMSE.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import COMPARE_METHODS, ConvertConfig
from lipsync_studio.io.audio import load_audio
from lipsync_studio.pipeline import Pipeline
from lipsync_studio.pipeline.compare import TRUTH, compare_tracks, convert_clip, waveform_envelope


@pytest.fixture(scope="module")
def wav(grid_utts: Path) -> Path:
    path = sorted(grid_utts.glob("*.wav"))[2]
    assert path.with_suffix(".npz").is_file()
    return path


def test_tracks_equal_convert_file_per_method_and_the_truth_track(
    default_pipeline: Pipeline, wav: Path
) -> None:
    tracks, labels = compare_tracks(default_pipeline, wav, fps=30.0)
    assert labels == [*COMPARE_METHODS, TRUTH]
    for track, method in zip(tracks, COMPARE_METHODS, strict=False):
        expected = default_pipeline.convert_file(wav, ConvertConfig(method=method, fps=30.0))
        np.testing.assert_array_equal(track.weights, expected.weights)
        np.testing.assert_array_equal(track.pca, expected.pca)
        assert (track.fps, track.names, track.params, track.audio) == (
            expected.fps,
            expected.names,
            expected.params,
            expected.audio,
        )
    truth = default_pipeline.truth_track(wav, 30.0)
    assert truth is not None and truth.pca is not None and tracks[-1].pca is not None
    np.testing.assert_allclose(tracks[-1].pca, truth.pca, atol=1e-12)
    np.testing.assert_allclose(tracks[-1].weights, truth.weights, atol=1e-12)
    assert tracks[-1].params == {"method": TRUTH}


def test_no_truth_when_none_is_beside_the_audio_or_none_is_asked(
    default_pipeline: Pipeline, wav: Path, tmp_path: Path
) -> None:
    alone = shutil.copy(wav, tmp_path / wav.name)
    assert compare_tracks(default_pipeline, alone, fps=25.0)[1] == list(COMPARE_METHODS)
    tracks, labels = compare_tracks(default_pipeline, wav, fps=25.0, methods=("proposed",), truth=False)
    assert labels == ["proposed"]
    expected = default_pipeline.convert_file(wav, ConvertConfig(method="proposed", fps=25.0))
    np.testing.assert_array_equal(tracks[0].weights, expected.weights)


def test_clip_holds_each_method_the_truth_and_eq15_against_it(default_pipeline: Pipeline, wav: Path) -> None:
    audio = load_audio(wav)
    config = ConvertConfig(method="proposed")
    result = convert_clip(default_pipeline, audio, config)
    assert list(result.pca) == ["proposed", "conventional", TRUTH] and result.has_truth
    assert result.fps == 100.0 and result.n_frames == round(audio.seconds * 100.0)
    truth = result.pca[TRUTH]
    for method in ("proposed", "conventional"):
        alone = default_pipeline.convert_audio(audio, ConvertConfig(method=method))
        np.testing.assert_array_equal(result.weights[method], alone.weights)
        error = result.pca[method] - truth
        assert result.metrics[method]["rmse"] == pytest.approx(np.sqrt((error**2).sum(axis=1).mean()))
        steps = (np.diff(result.pca[method], axis=0) ** 2).sum(axis=1).mean()
        true_steps = (np.diff(truth, axis=0) ** 2).sum(axis=1).mean()
        assert result.metrics[method]["smoothness_ratio"] == pytest.approx(steps / true_steps)
    # Proposed and conventional must differ, or the comparison shows nothing.
    assert result.metrics["proposed"]["rmse"] != result.metrics["conventional"]["rmse"]
    np.testing.assert_allclose(result.weights[TRUTH], default_pipeline.weights(truth, config.solver))


def test_waveform_envelope_bounds_every_sample(rng: np.random.Generator) -> None:
    samples = rng.normal(size=16000 * 2).astype(np.float32)
    times, values = waveform_envelope(samples, 16000, bins=100)
    assert times.shape == values.shape == (200,)
    lo, hi = values[0::2], values[1::2]
    bins = np.array_split(samples, 100)
    np.testing.assert_array_equal(lo, [b.min() for b in bins])
    np.testing.assert_array_equal(hi, [b.max() for b in bins])
    np.testing.assert_allclose(times[0::2], np.arange(100) * 0.02)


def test_render_compare_draws_the_compare_set(default_pipeline: Pipeline, wav: Path, tmp_path: Path) -> None:
    import argparse

    from lipsync_studio.commands import render as render_command

    parser = argparse.ArgumentParser()
    render_command.add_parser(parser.add_subparsers())
    args = parser.parse_args(["render", str(wav), "-o", str(tmp_path / "out"), "--compare", "--fps", "25"])
    head, tracks, labels = render_command._tracks_from_pipeline(args)
    assert labels == [*COMPARE_METHODS, TRUTH] and head.name == default_pipeline.head.name  # type: ignore[union-attr]
    expected, _ = compare_tracks(default_pipeline, wav, fps=25.0)
    for track, want in zip(tracks, expected, strict=True):
        np.testing.assert_array_equal(track.weights, want.weights)
