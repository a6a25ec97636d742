"""Adapting to a new speaker: the pieces against known answers, and the whole on GRID s4's real
clips, adapted on some and scored on others."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shared_data import require_shared

from lipsync_studio.core.adapt import (
    _transform_objective,
    fit_source_transform,
    map_regression,
    with_regression,
)
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.shape_model import ShapeModel
from lipsync_studio.pipeline import Pipeline


def _gmm(rng: np.random.Generator, m: int = 3, dx: int = 4, dy: int = 2) -> JointGMM:
    means = rng.normal(0.0, 3.0, (m, dx + dy))
    covariances = []
    for _ in range(m):
        a = rng.normal(size=(dx + dy, dx + dy))
        covariances.append(a @ a.T / 6 + 0.5 * np.eye(dx + dy))
    return JointGMM.from_arrays(
        {"weights": np.full(m, 1 / m), "means": means, "covariances": np.array(covariances), "dx": dx}
    )


def _sample_x(gmm: JointGMM, n: int, rng: np.random.Generator) -> np.ndarray:
    dx = gmm.dx_
    mixture = rng.integers(gmm.n_components, size=n)
    return np.stack(
        [rng.multivariate_normal(gmm.means_[k, :dx], gmm.covariances_[k, :dx, :dx]) for k in mixture]
    )


def test_a_new_regression_keeps_the_audio_marginal_and_the_conditional_covariance(
    rng: np.random.Generator,
) -> None:
    gmm = _gmm(rng)
    a = rng.normal(size=(3, 2, 4))
    b = rng.normal(size=(3, 2))
    new = with_regression(gmm, a, b)
    np.testing.assert_allclose(new.regression_, a, atol=1e-12)
    np.testing.assert_allclose(new.offset_, b, atol=1e-12)
    np.testing.assert_allclose(new.conditional_cov_, gmm.conditional_cov_, atol=1e-12)
    x = rng.normal(size=(50, 4))
    np.testing.assert_allclose(new.log_posterior(x), gmm.log_posterior(x), atol=1e-12)


def test_the_source_transform_is_the_likelihood_optimum(rng: np.random.Generator) -> None:
    """Frames of the GMM moved by a known affine map come back to it (consistently: the error
    falls as 1/sqrt(n)), and the objective's gradient is its finite difference."""
    gmm = _gmm(rng)
    a_true = np.eye(4) + 0.2 * rng.normal(size=(4, 4))
    b_true = 0.5 * rng.normal(size=4)
    errors = []
    for n in (4000, 40000):
        moved = (_sample_x(gmm, n, rng) - b_true) @ np.linalg.inv(a_true).T  # A moved + b is the GMM's
        w = fit_source_transform(gmm, moved)
        errors.append(np.abs(w - np.hstack([a_true, b_true[:, None]])).max())
    assert errors[1] < 0.05 and errors[1] < 0.6 * errors[0]
    extended = np.hstack([moved[:2000], np.ones((2000, 1))])
    gamma = np.exp(gmm.log_posterior(extended @ w.T))
    precision = np.linalg.inv(gmm.covariances_[:, :4, :4])
    scatter = np.einsum("tm,ti,tj->mij", gamma, extended, extended)
    linear = np.einsum("mij,mj,mk->ik", precision, gmm.means_[:, :4], gamma.T @ extended)
    flat = (w + 0.05 * rng.normal(size=w.shape)).ravel()
    _, grad = _transform_objective(flat, precision, scatter, linear, 2000)
    step = 1e-6
    numeric = [
        (
            _transform_objective(flat + e, precision, scatter, linear, 2000)[0]
            - _transform_objective(flat - e, precision, scatter, linear, 2000)[0]
        )
        / (2 * step)
        for e in np.eye(len(flat)) * step
    ]
    np.testing.assert_allclose(numeric, grad, rtol=1e-5, atol=1e-4 * np.abs(grad).max())


def test_the_regression_map_moves_from_the_prior_to_the_data(rng: np.random.Generator) -> None:
    """With almost no prior weight it recovers the regressions that made the targets; with a
    huge one it keeps the trained regressions; in between it lies between them."""
    gmm = _gmm(rng)
    target_gmm = with_regression(gmm, rng.normal(size=(3, 2, 4)), rng.normal(size=(3, 2)))
    x = _sample_x(gmm, 3000, rng)
    y = target_gmm.predict(x) + rng.normal(0.0, 0.01, (len(x), 2))
    free = map_regression(gmm, x, y, relevance=1e-6)
    assert np.abs(free.predict(x) - target_gmm.predict(x)).max() < 0.02
    held = map_regression(gmm, x, y, relevance=1e12)
    np.testing.assert_allclose(held.regression_, gmm.regression_, atol=1e-5)
    middle = map_regression(gmm, x, y, relevance=300.0)
    err = [np.mean((g.predict(x) - y) ** 2) for g in (free, middle, gmm)]
    assert err[0] < err[1] < err[2]


def test_each_speaker_is_taken_about_their_own_face(rng: np.random.Generator) -> None:
    """Two faces with the same motion along one direction: one component, the motion, and the
    faces are what the model keeps; on another face the same coefficients are the same motion."""
    base = rng.normal(0.0, 20.0, (68, 2))
    other = base + rng.normal(0.0, 2.0, (68, 2))  # another person's face
    direction = rng.normal(size=(68, 2))
    direction /= np.linalg.norm(direction)
    amount = rng.normal(0.0, 5.0, 400)
    shapes = np.concatenate(
        [base + amount[:200, None, None] * direction, other + amount[200:, None, None] * direction]
    )
    speakers = np.repeat([0, 1], 200)
    model = ShapeModel(3).fit(shapes, speakers=speakers)
    assert model.explained_variance_ratio_[0] > 0.99  # motion, not identity
    one = ShapeModel(3).fit(shapes)
    assert one.explained_variance_ratio_[0] < model.explained_variance_ratio_[0]
    y = model.transform(shapes[:200])
    on_other = model.with_face(model.faces_[1])
    moved = on_other.inverse_transform(y) - on_other.face_
    np.testing.assert_allclose(moved, model.inverse_transform(y) - model.face_, atol=1e-9)
    back = model.to_arrays()
    np.testing.assert_array_equal(ShapeModel.from_arrays(back).faces_, model.faces_)


# -- GRID s4: a speaker the bundled model was not trained on ----------------------------------

def s4_split() -> tuple[list[str], list[str]]:
    """GRID s4's 25 clips in the fixed hashed order (``pipeline.evaluate.hashed_split``): the ten
    scored clips and the rest."""
    from lipsync_studio.pipeline.evaluate import hashed_split

    utts = require_shared("grid_s4", "utts")
    return hashed_split(sorted(p.stem for p in utts.glob("*.wav")))


def _link(names: list[str], folder: Path) -> Path:
    utts = require_shared("grid_s4", "utts")
    folder.mkdir()
    for n in names:
        for suffix in (".wav", ".npz"):
            (folder / f"{n}{suffix}").symlink_to(utts / f"{n}{suffix}")
    return folder


@pytest.fixture(scope="module")
def s4_folders(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    scored, adapting = s4_split()
    root = tmp_path_factory.mktemp("s4")
    return _link(adapting[:10], root / "adapt"), _link(scored, root / "scored")


def test_a_minute_of_video_adapts_the_bundled_model_to_another_speaker(
    s4_folders: tuple[Path, Path], tmp_path: Path
) -> None:
    """`lipsync adapt --video` on 30 s of GRID s4, scored on ten clips of hers it never saw."""
    import json
    import subprocess
    import sys

    adapt, scored = s4_folders
    voice = tmp_path / "s4.npz"

    def cli(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "lipsync_studio.cli", *args], capture_output=True, text=True
        )

    proc = cli("adapt", "--video", str(adapt), "-o", str(voice))
    assert proc.returncode == 0, proc.stderr
    assert "the voice and face of 10 utterance(s)" in proc.stderr
    plain = json.loads(cli("evaluate", str(scored), "--json").stdout)
    adapted = json.loads(cli("evaluate", str(scored), "--json", "--voice", str(voice)).stdout)
    assert not plain["own_speaker"] and adapted["own_speaker"]  # on her own face now
    for method in ("conventional", "proposed", "trajectory"):
        before, after = plain["methods"][method]["lip_gap_r"], adapted["methods"][method]["lip_gap_r"]
        assert after > before + 0.08, (method, before, after)
        assert (
            adapted["methods"][method]["motion_error_iod_pct"]
            < plain["methods"][method]["motion_error_iod_pct"]
        )
    # The calibration converts files as `--voice` does everywhere.
    clip = str(scored / "bbaf2a.wav")
    out = tmp_path / "w.json"
    proc = cli("convert", clip, "-o", str(out), "--voice", str(voice))
    assert proc.returncode == 0, proc.stderr
    track = json.loads(out.read_text())
    assert track["model"]["voice"]["kind"] == "video" and track["model"]["voice"]["utterances"] == 10
    # ... and `lipsync live` streams with it.
    proc = cli("live", "--file", clip, "--voice", str(voice), "--output", "none", "--seconds", "1")
    assert proc.returncode == 0, proc.stderr
    assert f"with the calibration {voice}, calibrated from 10 videos of s4, " in proc.stderr
    assert ": voice and face" in proc.stderr and "done" in proc.stdout


def test_audio_alone_calibrates_the_voice_to_another_speaker(
    s4_folders: tuple[Path, Path], default_pipeline: Pipeline
) -> None:
    """Her speech without video: a warp below 1 (her formants lie higher than his) and a gain on
    clips of hers the calibration never heard, over hearing them unwarped and over each clip's
    own warp (what a voice with no calibration gets)."""
    from lipsync_studio.data.corpus import read_corpus
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.pipeline.evaluate import evaluate_corpus

    adapt, scored = s4_folders
    pipeline = default_pipeline
    speech = [load_audio(p) for p in sorted(adapt.glob("*.wav"))]
    calibrated = pipeline.calibrate(speech)
    assert calibrated.feature_config.vtln_warp < 0.95
    assert calibrated.meta["voice"]["kind"] == "audio" and calibrated.meta["voice"]["seconds"] > 25

    def lip_gap_r(model: Any, vtln: str = "auto") -> float:
        return float(
            evaluate_corpus(model, scored, ["proposed"], vtln=vtln)["methods"]["proposed"]["lip_gap_r"]
        )

    heard, unwarped, own_warp = (
        lip_gap_r(calibrated),
        lip_gap_r(pipeline.model, "off"),
        lip_gap_r(pipeline.model),
    )
    assert heard > unwarped + 0.015 and heard > own_warp, (heard, unwarped, own_warp)
    # The training speaker's own voice keeps its warp.
    s1 = read_corpus(require_shared("grid_s1", "utts"), names=pipeline.model.meta["held_out"][:8])
    own = pipeline.calibrate([load_audio(u.audio_path) for u in s1.utterances])
    assert abs(own.feature_config.vtln_warp - 1.0) < 0.05


def test_a_video_calibration_round_trips_through_its_file(
    s4_folders: tuple[Path, Path], tmp_path: Path, default_pipeline: Pipeline
) -> None:
    from dataclasses import replace

    from lipsync_studio.data.corpus import read_corpus
    from lipsync_studio.errors import ModelFileError
    from lipsync_studio.io.voice_file import load_voice, save_voice
    from lipsync_studio.pipeline.calibration import calibrate_from_corpus

    adapt, scored = s4_folders
    pipeline = default_pipeline
    model = pipeline.model
    adapted = calibrate_from_corpus(model, read_corpus(adapt, feature_config=model.feature_config))
    back = load_voice(save_voice(tmp_path / "v.npz", adapted, base=model), model)
    probe = read_corpus(scored, names=["bbaf2a"], feature_config=back.feature_config).utterances[0].mfcc
    for method in model.methods:
        np.testing.assert_allclose(back.convert(probe, method), adapted.convert(probe, method), atol=1e-9)
    assert back.feature_config.vtln_warp == adapted.feature_config.vtln_warp
    np.testing.assert_array_equal(back.neutral, adapted.neutral)
    # On her face: the pipeline's neutral and key shapes are hers, the head the same.
    calibrated = pipeline.with_model(back)
    assert calibrated.neutral_shape is not None and pipeline.neutral_shape is not None
    assert np.abs(calibrated.neutral_shape - pipeline.neutral_shape).max() > 1.0
    other = replace(model, y_norm=replace(model.y_norm, mean=model.y_norm.mean + 1.0))
    with pytest.raises(ModelFileError, match="another model"):
        load_voice(tmp_path / "v.npz", other)
