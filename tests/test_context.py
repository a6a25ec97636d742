"""Acoustic context (``core.context``): the stack, its projection, causality, streaming, files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import FeatureConfig, TrainConfig
from lipsync_studio.core.context import AcousticContext, stack
from lipsync_studio.errors import ParameterError


@pytest.fixture(scope="module")
def context_model(small_corpus):
    """A model on 120 real utterances with 4 past frames reduced to 16 features."""
    from lipsync_studio.core.training import train_model

    cfg = TrainConfig(mixtures=4, aux_mixtures=8, history=5, histories=(5,), max_iter=30, em_subsample=2)
    features = FeatureConfig(context_past=4, context_dims=16)
    return train_model(small_corpus.utterances, small_corpus.kind, train_config=cfg, feature_config=features)


def test_the_stack_is_the_frame_then_its_past_then_its_future() -> None:
    z = np.arange(12.0).reshape(6, 2)
    s = stack(z, past=2, ahead=1)
    # Row t: z_t, z_{t-1}, z_{t-2}, z_{t+1}, with the first and last frames repeated past the ends.
    for t in range(6):
        want = [z[t], z[max(t - 1, 0)], z[max(t - 2, 0)], z[min(t + 1, 5)]]
        np.testing.assert_array_equal(s[t], np.concatenate(want))


def test_the_projection_is_pca_of_the_stacks(small_corpus) -> None:
    z = [u.mfcc for u in small_corpus.utterances[:20]]
    full = AcousticContext.fit(z, past=2, ahead=0, dims=39)
    # With every axis kept the projection is a rotation: distances between frames are kept.
    s, x = stack(z[0], past=2, ahead=0), full(z[0])
    np.testing.assert_allclose(np.linalg.norm(x[1:] - x[:-1], axis=1), np.linalg.norm(s[1:] - s[:-1], axis=1))
    # The axes come in order of the variance they carry, and the features are uncorrelated.
    xs = np.vstack([full(m) for m in z])
    variance = xs.var(axis=0)
    assert np.all(np.diff(variance) <= 1e-9 * variance[0])
    cov = np.cov(xs, rowvar=False)
    assert np.abs(cov - np.diag(np.diag(cov))).max() < 1e-8 * variance[0]
    with pytest.raises(ParameterError, match="between 1 and 39"):
        AcousticContext.fit(z, past=2, ahead=0, dims=40)


def test_without_look_ahead_a_frame_never_depends_on_later_frames(context_model, small_corpus) -> None:
    mfcc = small_corpus.utterances[0].mfcc
    changed = mfcc.copy()
    changed[60:] += 5.0
    for method in ("conventional", "proposed"):
        a, b = context_model.convert(mfcc, method), context_model.convert(changed, method)
        np.testing.assert_array_equal(a[:60], b[:60])
        assert np.abs(a[60:] - b[60:]).max() > 1e-3


def test_a_context_model_streams_as_it_converts(context_model, small_corpus) -> None:
    assert context_model.context is not None and context_model.x_norm.mean.shape == (16,)
    mfcc = np.vstack([u.mfcc for u in small_corpus.utterances[:2]])
    for method in ("conventional", "proposed"):
        stream = context_model.streaming(method, articulation=0.5)
        frames = np.stack([stream.step(f) for f in mfcc])
        batch = context_model.convert(mfcc, method, articulation=0.5)
        np.testing.assert_allclose(frames, batch, rtol=0, atol=1e-9)
        stream.reset()
        again = np.stack([stream.step(f) for f in mfcc[:50]])
        np.testing.assert_allclose(again, frames[:50], rtol=0, atol=1e-9)


def test_a_look_ahead_model_sees_the_next_frames_and_refuses_to_stream(small_corpus) -> None:
    from lipsync_studio.core.training import train_model

    cfg = TrainConfig(mixtures=2, aux_mixtures=4, history=3, histories=(3,), max_iter=20, em_subsample=4)
    features = FeatureConfig(context_past=1, context_ahead=2, context_dims=12)
    model = train_model(
        small_corpus.utterances[:40], small_corpus.kind, train_config=cfg, feature_config=features
    )
    mfcc = small_corpus.utterances[0].mfcc
    changed = mfcc.copy()
    changed[60:] += 5.0
    a, b = model.convert(mfcc, "conventional"), model.convert(changed, "conventional")
    # Frames 58 and 59 look 2 frames ahead into the change; frame 57 does not reach it.
    np.testing.assert_array_equal(a[:58], b[:58])
    assert np.abs(a[58] - b[58]).max() > 1e-6
    with pytest.raises(ParameterError, match="looks 2 frames ahead"):
        model.streaming("proposed")


def test_model_files_keep_the_context_and_old_files_read_without_it(context_model, tmp_path: Path) -> None:
    from lipsync_studio.io.model_file import load_model, save_model

    back = load_model(save_model(context_model, tmp_path / "m.npz"))
    assert back.feature_config == context_model.feature_config
    assert back.fingerprint() == context_model.fingerprint()
    mfcc = np.random.default_rng(0).standard_normal((80, 13)) * 3.0
    np.testing.assert_array_equal(back.convert(mfcc), context_model.convert(mfcc))
    # Without the context settings in its header the front end would give 13 features to GMMs
    # that expect 16: such a file is refused with a reason, not converted wrongly.
    arrays = dict(context_model.to_arrays())
    header = json.loads(str(arrays["header"]))
    for key in ("context_past", "context_ahead", "context_dims"):
        del header["feature_config"][key]
    arrays["header"] = np.array(json.dumps(header))
    np.savez(tmp_path / "broken.npz", **arrays)
    from lipsync_studio.errors import ModelFileError

    with pytest.raises(ModelFileError, match="front end gives 13 features"):
        load_model(tmp_path / "broken.npz")


def test_train_takes_the_front_end_from_the_command_line(
    grid_utts: Path, grid_names: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from lipsync_studio.cli import main
    from lipsync_studio.io.model_file import load_model

    corpus = tmp_path / "corpus"
    corpus.mkdir()
    for name in grid_names[:12]:
        for ext in (".wav", ".npz"):
            (corpus / f"{name}{ext}").symlink_to(grid_utts / f"{name}{ext}")
    tiny = ["--mixtures", "2", "--aux-mixtures", "2", "--history", "1", "--histories", "1"]
    tiny += ["--max-iter", "3", "--jobs", "1"]
    assert main(["train", str(corpus), "-o", str(tmp_path / "paper.npz"), "--front-end", "paper", *tiny]) == 0
    paper = load_model(tmp_path / "paper.npz")
    assert paper.feature_config.normalisation == "none" and paper.feature_config.power_floor == 1e-7
    assert paper.context is None and paper.x_norm.mean.shape == (13,)
    args = ["--context-past", "2", "--context-ahead", "1", "--context-dims", "9"]
    assert main(["train", str(corpus), "-o", str(tmp_path / "ahead.npz"), *args, *tiny]) == 0
    ahead = load_model(tmp_path / "ahead.npz")
    assert ahead.context is not None and (ahead.context.past, ahead.context.ahead, ahead.context.dims) == (
        2,
        1,
        9,
    )
    capsys.readouterr()
    assert main(["train", str(corpus), "-o", str(tmp_path / "bad.npz"), "--context-dims", "200", *tiny]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "context_dims must be between 1 and 65" in err[0] and "Traceback" not in err[0]


@pytest.mark.parametrize(("past", "ahead"), [(4, 0), (2, 3)])
def test_long_inputs_are_projected_in_blocks_with_the_same_numbers(
    past: int, ahead: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    import lipsync_studio.core.context as context_module

    rng = np.random.default_rng(0)
    context = AcousticContext.fit(
        [rng.standard_normal((400, 13)).cumsum(axis=0)], past=past, ahead=ahead, dims=10
    )
    z = rng.standard_normal((1000, 13))
    whole = (stack(z, past=past, ahead=ahead) - context.mean) @ context.basis
    monkeypatch.setattr(context_module, "CONTEXT_BLOCK", 77)
    np.testing.assert_allclose(context(z), whole, rtol=0, atol=1e-12)
