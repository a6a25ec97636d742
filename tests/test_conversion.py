"""The Markov (proposed) and trajectory converters, streaming against batch, on real data."""

from __future__ import annotations

import numpy as np
import pytest

from lipsync_studio.core.conversion import (
    delta_window_matrix,
    deltas,
    mlpg,
    previous_visual_state,
)


def test_previous_visual_state_is_mean_of_last_L_with_start_rule() -> None:
    aux = np.arange(1.0, 7.0)[:, None]  # y_{t,a} = 1..6
    yp = previous_visual_state(aux, 3)[:, 0]
    # t=0: history padded with y_0 -> 1; t=1: (1, 1, 1) -> 1; t=2: (1, 1, 2) -> 4/3;
    # t=3: (1, 2, 3) -> 2; t=4: (2, 3, 4) -> 3; t=5: (3, 4, 5) -> 4.
    np.testing.assert_allclose(yp, [1.0, 1.0, 4.0 / 3.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(previous_visual_state(aux, 1)[:, 0], [1, 1, 2, 3, 4, 5])


def test_previous_state_never_sees_the_current_or_future_frames(rng: np.random.Generator) -> None:
    aux = rng.standard_normal((50, 4))
    changed = aux.copy()
    changed[20:] += 100.0
    a, b = previous_visual_state(aux, 11), previous_visual_state(changed, 11)
    np.testing.assert_array_equal(a[:21], b[:21])


def test_window_matrix_matches_delta_features(rng: np.random.Generator) -> None:
    c = rng.standard_normal((7, 3))
    o = delta_window_matrix(7, 3) @ c.reshape(-1)
    expected = np.hstack([c, deltas(c)]).reshape(-1)
    np.testing.assert_allclose(o, expected)


def test_mlpg_equals_dense_weighted_least_squares(rng: np.random.Generator) -> None:
    t, d = 12, 3
    means = rng.standard_normal((t, 2 * d))
    a = rng.standard_normal((t, 2 * d, 2 * d))
    precisions = np.einsum("tij,tkj->tik", a, a) + 0.5 * np.eye(2 * d)
    w = delta_window_matrix(t, d).toarray()
    # Dense: minimise (o - W c)^T P (o - W c) via the whitened least-squares problem.
    chol = np.linalg.cholesky(precisions)  # P_t = L_t L_t^T
    big_l = np.zeros((2 * d * t, 2 * d * t))
    for i in range(t):
        big_l[i * 2 * d : (i + 1) * 2 * d, i * 2 * d : (i + 1) * 2 * d] = chol[i].T
    c_dense, *_ = np.linalg.lstsq(big_l @ w, big_l @ means.reshape(-1), rcond=None)
    np.testing.assert_allclose(mlpg(means, precisions).reshape(-1), c_dense, atol=1e-9)


def test_streaming_converters_equal_batch(small_model, small_corpus) -> None:
    mfcc = small_corpus.utterances[0].mfcc
    for method in ("conventional", "proposed"):
        for history in (3, 5):
            batch = small_model.convert(mfcc, method, history)
            stream = small_model.streaming(method, history)
            streamed = np.stack([stream.step(row) for row in mfcc])
            np.testing.assert_allclose(streamed, batch, rtol=0, atol=1e-9)
            stream.reset()
            np.testing.assert_allclose(stream.step(mfcc[0]), batch[0], atol=1e-9)


def test_trajectory_cannot_stream(small_model) -> None:
    from lipsync_studio.errors import ParameterError

    with pytest.raises(ParameterError, match="whole utterance"):
        small_model.streaming("trajectory")


def _known(figure: float | None) -> float:
    """An evaluation figure that must have been computed."""
    assert figure is not None
    return figure


def test_methods_rank_on_held_out_real_data(small_model, grid_utts, grid_names) -> None:
    """On unseen GRID utterances: all beat the training mean; proposed and trajectory are smoother
    than conventional and at least as accurate."""
    from lipsync_studio.core.evaluation import evaluate_predictions
    from lipsync_studio.core.training import make_segments
    from lipsync_studio.data.corpus import read_corpus

    test = read_corpus(grid_utts, names=grid_names[-40:])
    segs = make_segments(test.utterances, small_model.visual_model, small_model.feature_config)
    truth = [s.y for s in segs]
    baseline = np.sqrt(np.mean(np.sum((np.vstack(truth) - small_model.y_norm.mean) ** 2, axis=1)))
    res = {
        m: evaluate_predictions([small_model.convert(s.x, m) for s in segs], truth)
        for m in small_model.methods
    }
    rmse = {m: _known(r["rmse"]) for m, r in res.items()}
    smooth = {m: _known(r["smoothness_ratio"]) for m, r in res.items()}
    for m in res:
        assert rmse[m] < baseline
    assert rmse["proposed"] < rmse["conventional"]
    assert smooth["proposed"] < 0.75 * smooth["conventional"]
    assert smooth["trajectory"] < smooth["proposed"]


def test_long_inputs_in_chunks_and_windows_match_one_piece(small_model, small_corpus, monkeypatch) -> None:
    """Chunked causal conversion is exact; windowed MLPG stays within 1% of the whole solve."""
    import lipsync_studio.core.conversion as conversion
    import lipsync_studio.core.model as model_module

    mfcc = np.vstack([u.mfcc for u in small_corpus.utterances[:4]])
    whole = {m: small_model.convert(mfcc, m, 5) for m in small_model.methods}
    monkeypatch.setattr(model_module, "CONVERT_CHUNK", 157)
    monkeypatch.setattr(conversion, "MLPG_WINDOW", 300)
    for method in ("conventional", "proposed"):
        np.testing.assert_allclose(small_model.convert(mfcc, method, 5), whole[method], atol=1e-9)
    windowed = small_model.convert(mfcc, "trajectory")
    scale = np.abs(whole["trajectory"]).max()
    assert np.abs(windowed - whole["trajectory"]).max() < 0.01 * scale
