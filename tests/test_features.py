"""MFCC extraction: causal framing, streaming equals batch, and a known gain invariant."""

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
