"""MFCC extraction: causal framing, streaming equals batch, a known gain invariant, and the kernel
against librosa built with the same settings."""

from __future__ import annotations

import numpy as np
import pytest

from lipsync_studio.config import FeatureConfig
from lipsync_studio.core.features import MFCCExtractor, StreamingMFCC


def test_causal_frame_count_and_rate() -> None:
    ex = MFCCExtractor()
    assert FeatureConfig().frame_rate == 100.0
    for n, expected in [(0, 0), (319, 0), (320, 1), (479, 1), (480, 2), (16000, 99)]:
        assert ex.n_frames(n) == expected
        assert ex(np.zeros(n)).shape == (expected, 13)


@pytest.mark.parametrize("blocks", [[1], [159, 161], [7, 320, 1, 1000, 33], [4096]])
def test_streaming_equals_batch_uneven_blocks(rng: np.random.Generator, blocks: list[int]) -> None:
    y = rng.standard_normal(16000 * 2) * 0.1
    batch = MFCCExtractor()(y)
    stream = StreamingMFCC()
    out, pos, i = [], 0, 0
    while pos < len(y):
        n = blocks[i % len(blocks)]
        out.append(stream.push(y[pos : pos + n]))
        pos += n
        i += 1
    streamed = np.vstack(out)
    assert streamed.shape == batch.shape
    np.testing.assert_allclose(streamed, batch, rtol=0, atol=1e-9)
    assert stream.frames_emitted == len(batch)


def test_a_stereo_block_is_mixed_down_not_interleaved(rng: np.random.Generator) -> None:
    """Two channels, (n, 2) as a sound device gives them, stream as their mean; interleaving
    them would make a signal of twice the length with other frames."""
    left, right = rng.standard_normal(8000) * 0.1, rng.standard_normal(8000) * 0.1
    stereo = np.stack([left, right], axis=1)
    expected = MFCCExtractor()(0.5 * (left + right))
    stream = StreamingMFCC()
    streamed = np.vstack([stream.push(stereo[:3000]), stream.push(stereo[3000:])])
    np.testing.assert_allclose(streamed, expected, rtol=0, atol=1e-9)
    one_channel = StreamingMFCC().push(left[:, None])
    np.testing.assert_allclose(one_channel, MFCCExtractor()(left), rtol=0, atol=1e-9)


@pytest.mark.parametrize("shape", [(2, 160, 2), (800, 0), ()])
def test_a_block_that_is_not_samples_is_refused(shape: tuple[int, ...]) -> None:
    from lipsync_studio.errors import ParameterError

    with pytest.raises(ParameterError, match=r"\(n,\) or frames of channels \(n, channels\)"):
        StreamingMFCC().push(np.zeros(shape))


def test_frame_k_uses_only_its_window(rng: np.random.Generator) -> None:
    """Changing samples after frame k's window leaves frames 0..k unchanged (causality)."""
    y = rng.standard_normal(4000)
    z = y.copy()
    z[1000:] = rng.standard_normal(3000)
    a, b = MFCCExtractor()(y), MFCCExtractor()(z)
    last_untouched = (1000 - 320) // 160  # the last frame ending before sample 1000
    np.testing.assert_array_equal(a[: last_untouched + 1], b[: last_untouched + 1])
    assert not np.allclose(a[last_untouched + 2], b[last_untouched + 2])


def test_gain_moves_only_c0_by_the_known_amount(rng: np.random.Generator) -> None:
    """Scaling by g multiplies mel power by g^2: log-mel + 2 ln g, so c0 += 2 ln g sqrt(n_mels)."""
    y = rng.standard_normal(8000) * 0.3
    ex = MFCCExtractor()
    a, b = ex(y), ex(2.0 * y)
    np.testing.assert_allclose(b[:, 0] - a[:, 0], 2 * np.log(2.0) * np.sqrt(40), atol=1e-3)
    np.testing.assert_allclose(b[:, 1:], a[:, 1:], atol=1e-3)


def test_digital_silence_is_finite() -> None:
    mfcc = MFCCExtractor()(np.zeros(16000))
    assert np.all(np.isfinite(mfcc))


# ---------------------------------------------------------------------------------------------
# The kernel against librosa, step by step with the same settings
# ---------------------------------------------------------------------------------------------


def _librosa_mfcc(
    y: np.ndarray, *, htk: bool = True, window: str | np.ndarray | None = None, preemphasis: bool = True
) -> np.ndarray:
    """Our documented front end built from librosa's pieces [shape=(T, n_mfcc)].

    librosa frames ``n_fft`` samples with the window centred in them; we frame ``win_length``
    samples and zero-pad the FFT at the end. Padding the signal by the window's lead on both
    sides makes librosa's frame k window exactly our samples ``[k * hop, k * hop + win)``: the
    two FFT inputs differ by a circular shift, which leaves the power spectrum unchanged.
    """
    import librosa

    c = FeatureConfig()
    # zi = 0: the sample before the signal is taken as silence, as in our causal pre-emphasis.
    pre = librosa.effects.preemphasis(y, coef=c.preemphasis, zi=[0.0]) if preemphasis else y
    lead = (c.n_fft - c.win_length) // 2
    padded = np.pad(pre, (lead, c.n_fft - c.win_length - lead))
    spectrum = librosa.stft(
        padded,
        n_fft=c.n_fft,
        hop_length=c.hop_length,
        win_length=c.win_length,
        window=np.hamming(c.win_length) if window is None else window,
        center=False,
    )
    basis = librosa.filters.mel(
        sr=c.sample_rate, n_fft=c.n_fft, n_mels=c.n_mels, fmin=c.fmin, fmax=c.fmax, htk=htk, norm="slaney"
    )
    mel = basis.astype(np.float64) @ (np.abs(spectrum) ** 2)
    log_mel = np.log(np.maximum(mel + c.power_floor, c.log_floor))
    return np.asarray(librosa.feature.mfcc(S=log_mel, n_mfcc=c.n_mfcc, dct_type=2, norm="ortho")).T


def _grid_speech() -> np.ndarray:
    import soundfile as sf
    from shared_data import require_shared

    y, sr = sf.read(require_shared("grid_s1", "utts", "bbaf2n.wav"), dtype="float64")
    assert sr == FeatureConfig().sample_rate
    return np.asarray(y)


def _synthetic(rng: np.random.Generator) -> np.ndarray:
    """A 1.5 s voiced glide (harmonics of 100-220 Hz) in noise, with 0.2 s of digital silence."""
    sr = FeatureConfig().sample_rate
    t = np.arange(int(1.5 * sr)) / sr
    phase = 2 * np.pi * (100 * t + 40 * t**2)
    y = sum(np.sin(k * phase) / k for k in range(1, 30)) * 0.2 + 0.01 * rng.standard_normal(t.size)
    y[sr // 2 : sr // 2 + sr // 5] = 0.0
    return np.asarray(y)


@pytest.mark.parametrize("signal", ["grid speech", "synthetic"])
def test_mfcc_matches_librosa_built_with_the_same_settings(signal: str, rng: np.random.Generator) -> None:
    y = _grid_speech() if signal == "grid speech" else _synthetic(rng)
    ours = MFCCExtractor()(y)
    reference = _librosa_mfcc(y)
    assert ours.shape == reference.shape == (MFCCExtractor().n_frames(len(y)), 13)
    np.testing.assert_allclose(ours, reference, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "change",
    [
        {"htk": False},  # Slaney's mel scale instead of HTK's
        {"window": "hamming"},  # librosa's periodic Hamming instead of the symmetric one
        {"window": "hann"},
        {"preemphasis": False},
    ],
)
def test_librosa_reference_tells_other_front_ends_apart(change: dict[str, object]) -> None:
    """The comparison above is tight enough to notice any one setting changed."""
    y = _grid_speech()
    assert np.abs(MFCCExtractor()(y) - _librosa_mfcc(y, **change)).max() > 0.1  # type: ignore[arg-type]
