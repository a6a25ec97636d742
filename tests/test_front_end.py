"""The causal running CMVN front end: batch equals streaming, invariances, forgetting, model files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from lipsync_studio.config import FeatureConfig
from lipsync_studio.core.features import MFCCExtractor, RunningCMVN


@pytest.fixture(scope="module")
def speech_mfcc(grid_utts: Path, grid_names: list[str]) -> np.ndarray:
    """Raw MFCCs of four real utterances back to back (12 s: past the 3 s memory)."""
    y = np.concatenate([sf.read(grid_utts / f"{n}.wav")[0] for n in grid_names[200:204]])
    return MFCCExtractor(FeatureConfig())(y)


def _normaliser(mfcc: np.ndarray) -> RunningCMVN:
    return RunningCMVN(FeatureConfig(), mfcc.var(axis=0))


def test_batch_equals_frame_by_frame(speech_mfcc: np.ndarray) -> None:
    cmvn = _normaliser(speech_mfcc)
    batch = cmvn(speech_mfcc)
    cmvn.reset()
    frames = np.stack([cmvn.step(f) for f in speech_mfcc])
    np.testing.assert_allclose(frames, batch, rtol=0, atol=1e-9)
    # A recursion written out by hand for one coefficient, as the docstring states it.
    x, w, n0 = speech_mfcc[:, 0], cmvn.window, cmvn.prior_frames
    m = q = 0.0
    expected = []
    for t, v in enumerate(x):
        n = min(t + 1, w)
        m += (v - m) / n
        q += (v * v - q) / n
        pooled = (n0 * cmvn.prior_variance[0] + n * max(q - m * m, 0.0)) / (n0 + n)
        expected.append((v - m) / np.sqrt(pooled))
    np.testing.assert_allclose(batch[:, 0], expected, atol=1e-9)


def test_blocks_of_any_length_give_the_same_numbers(
    speech_mfcc: np.ndarray, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Long inputs are normalised block by block (bounded memory): the blocks must not show."""
    import lipsync_studio.core.features as features

    cmvn = _normaliser(speech_mfcc)
    whole = cmvn(speech_mfcc)
    for block in (1, 7, 299, 301, 1000):
        monkeypatch.setattr(features, "CMVN_BLOCK", block)
        np.testing.assert_allclose(cmvn(speech_mfcc), whole, rtol=0, atol=1e-9)


def test_a_gain_or_a_fixed_channel_changes_nothing(speech_mfcc: np.ndarray) -> None:
    """A gain adds a constant to c0; a fixed linear channel adds a constant to every coefficient."""
    cmvn = _normaliser(speech_mfcc)
    clean = cmvn(speech_mfcc)
    gain = np.zeros(13)
    gain[0] = 20.0 * np.log(10.0) / 10.0 * np.sqrt(40.0)  # -20 dB on 40 log mel bands, orthonormal DCT
    channel = np.random.default_rng(0).normal(0.0, 3.0, 13)
    np.testing.assert_allclose(cmvn(speech_mfcc - gain), clean, atol=1e-9)
    np.testing.assert_allclose(cmvn(speech_mfcc + channel), clean, atol=1e-9)


def test_real_quieter_audio_gives_nearly_the_same_features(grid_utts: Path, grid_names: list[str]) -> None:
    y = sf.read(grid_utts / f"{grid_names[300]}.wav")[0]
    ex = MFCCExtractor(FeatureConfig())
    loud, quiet = ex(y), ex(0.1 * y)
    cmvn = _normaliser(loud)
    raw_change = np.abs(quiet[:, 0] - loud[:, 0]).mean()
    norm_change = np.abs(cmvn(quiet) - cmvn(loud)).mean()
    assert norm_change < 0.02 * raw_change / np.sqrt(cmvn.prior_variance[0])


def test_the_memory_forgets_an_old_level(speech_mfcc: np.ndarray) -> None:
    """A level change mid-stream is forgotten at the rate of a W-frame exponential memory."""
    cmvn = _normaliser(speech_mfcc)
    cut = 200
    shifted = speech_mfcc.copy()
    shifted[:cut, 0] += 40.0
    a, b = cmvn(shifted), cmvn(speech_mfcc)
    gap = np.abs(a[:, 0] - b[:, 0])
    assert gap[cut + 10] > 0.05
    # After 3 memory lengths, the old level's weight is below e^-3.
    late = cut + 3 * cmvn.window
    assert gap[late:].max() < 0.1 * gap[cut + 10]


def test_a_cmvn_model_streams_as_it_converts(small_model, small_corpus) -> None:
    assert small_model.feature_config.normalisation == "running_cmvn"
    mfcc = np.vstack([u.mfcc for u in small_corpus.utterances[:2]])
    for method in ("conventional", "proposed"):
        stream = small_model.streaming(method)
        frames = np.stack([stream.step(f) for f in mfcc])
        np.testing.assert_allclose(frames, small_model.convert(mfcc, method), rtol=0, atol=1e-9)
        stream.reset()
        again = np.stack([stream.step(f) for f in mfcc[:50]])
        np.testing.assert_allclose(again, frames[:50], rtol=0, atol=1e-9)


def test_model_files_keep_the_front_end_and_old_files_read_as_the_papers(
    small_model, tmp_path: Path
) -> None:
    from lipsync_studio.io.model_file import load_model, save_model

    back = load_model(save_model(small_model, tmp_path / "m.npz"))
    assert back.feature_config == small_model.feature_config
    np.testing.assert_array_equal(back.cmvn_prior_variance, small_model.cmvn_prior_variance)
    # A file written before the front end had a setting: no key, no prior -> absolute MFCCs.
    arrays = dict(small_model.to_arrays())
    header = json.loads(str(arrays["header"]))
    del header["feature_config"]["normalisation"]
    arrays["header"] = np.array(json.dumps(header))
    del arrays["front_end/cmvn_prior_variance"]
    np.savez(tmp_path / "old.npz", **arrays)
    old = load_model(tmp_path / "old.npz")
    assert old.feature_config.normalisation == "none" and old.normaliser() is None
    # A file that asks for normalisation but lost its prior is refused with a reason.
    header["feature_config"]["normalisation"] = "running_cmvn"
    arrays["header"] = np.array(json.dumps(header))
    np.savez(tmp_path / "broken.npz", **arrays)
    from lipsync_studio.errors import ModelFileError

    with pytest.raises(ModelFileError, match="prior variance"):
        load_model(tmp_path / "broken.npz")
