"""The articulation post-filter: variance scaling towards the truth's, causal, batch equals streaming."""

from __future__ import annotations

import numpy as np
import pytest

from lipsync_studio.errors import ParameterError


def test_full_articulation_gives_the_training_truths_variance(small_model, small_corpus) -> None:
    from lipsync_studio.core.training import make_segments

    segments = make_segments(small_corpus.utterances, small_model.visual_model, small_model.feature_config)
    truth = np.mean([s.y.var(axis=0) for s in segments], axis=0)
    for method in small_model.methods:
        plain = np.mean([small_model.convert(s.x, method).var(axis=0) for s in segments], axis=0)
        full = np.mean(
            [small_model.convert(s.x, method, articulation=1.0).var(axis=0) for s in segments], axis=0
        )
        # Articulation 1 restores the truth's variance, coefficient by coefficient.
        np.testing.assert_allclose(full, truth, rtol=1e-9)
        if method == "proposed":  # over-smooth: on average it keeps well under the truth's variance
            assert np.mean(plain / truth) < 0.8


def test_articulation_moves_from_the_conversion_towards_the_truths_spread(small_model, small_corpus) -> None:
    mfcc = small_corpus.utterances[0].mfcc
    plain = small_model.convert(mfcc, "proposed")
    np.testing.assert_array_equal(small_model.convert(mfcc, "proposed", articulation=0.0), plain)
    half = small_model.convert(mfcc, "proposed", articulation=0.5)
    full = small_model.convert(mfcc, "proposed", articulation=1.0)
    mean = small_model.y_norm.mean
    # y' - mu = (1 + amount (a - 1)) (y - mu): linear in the amount.
    np.testing.assert_allclose(half - mean, 0.5 * ((plain - mean) + (full - mean)), atol=1e-9)
    with pytest.raises(ParameterError, match="between 0 and 1"):
        small_model.convert(mfcc, "proposed", articulation=1.5)


def test_articulated_streaming_equals_batch(small_model, small_corpus) -> None:
    mfcc = np.vstack([u.mfcc for u in small_corpus.utterances[:2]])
    for method in ("conventional", "proposed"):
        stream = small_model.streaming(method, articulation=0.7)
        frames = np.stack([stream.step(f) for f in mfcc])
        np.testing.assert_allclose(frames, small_model.convert(mfcc, method, articulation=0.7), atol=1e-9)


def test_a_model_without_scales_says_so(small_model) -> None:
    from dataclasses import replace

    old = replace(small_model, variance_scales={})
    mfcc = np.zeros((20, 13))
    old.convert(mfcc, "proposed")
    with pytest.raises(ParameterError, match="retrain it"):
        old.convert(mfcc, "proposed", articulation=0.5)
