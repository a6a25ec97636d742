"""EM with a per-iteration callback, GMM files, and what a trained model records about itself."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import TrainConfig
from lipsync_studio.core.conversion import TrajectoryConverter
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.errors import LipsyncError, ModelFileError, ParameterError


def _joint_data(rng: np.random.Generator, n: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    x = rng.standard_normal((n, 3))
    y = np.tanh(x[:, :2]) + 0.1 * rng.standard_normal((n, 2))
    return x, y


def test_em_one_iteration_at_a_time_equals_scikit_learn_in_one_call(rng: np.random.Generator) -> None:
    """The callback-driven EM gives scikit-learn's own fit: same iterations, same parameters."""
    from sklearn.mixture import GaussianMixture

    x, y = _joint_data(rng)
    cfg = TrainConfig(max_iter=40, em_subsample=2, random_state=3)
    em = cfg.em_settings()
    calls: list[tuple[int, int]] = []
    gmm = JointGMM(4, em=em).fit(x, y, on_iteration=lambda i, n: calls.append((i, n)))
    ref = GaussianMixture(
        n_components=4,
        covariance_type="full",
        reg_covar=em.reg_covar,
        max_iter=em.max_iter,
        tol=em.tol,
        init_params="k-means++",
        random_state=em.random_state,
    ).fit(np.hstack([x, y])[:: em.subsample])
    assert gmm.n_iter_ == ref.n_iter_ and gmm.converged_ == ref.converged_
    assert calls == [(i, 40) for i in range(1, gmm.n_iter_ + 1)]
    np.testing.assert_allclose(gmm.means_, ref.means_, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(gmm.covariances_, ref.covariances_, rtol=1e-10, atol=1e-12)


def test_raising_in_the_callback_cancels_the_fit(rng: np.random.Generator) -> None:
    x, y = _joint_data(rng)

    class Stop(LipsyncError):
        pass

    def stop_at_three(i: int, n: int) -> None:
        if i == 3:
            raise Stop("cancelled")

    gmm = JointGMM(3, em=TrainConfig(max_iter=50).em_settings())
    with pytest.raises(Stop):
        gmm.fit(x, y, on_iteration=stop_at_three)
    assert not hasattr(gmm, "weights_")


def test_settings_are_checked_in_fit_not_in_init(rng: np.random.Generator) -> None:
    gmm = JointGMM(0)  # stored, as scikit-learn stores parameters
    x, y = _joint_data(rng, 50)
    with pytest.raises(ParameterError, match="at least 1 mixture"):
        gmm.fit(x, y)
    with pytest.raises(ParameterError, match="frames"):
        JointGMM(2).fit(x, y[:-1])


def test_a_wrong_input_width_is_a_parameter_error_at_every_entry(rng: np.random.Generator) -> None:
    x, y = _joint_data(rng)
    gmm = JointGMM(2).fit(x, y)
    wrong = rng.standard_normal((7, 4))
    for call in (gmm.log_posterior, gmm.component_means, gmm.predict):
        with pytest.raises(ParameterError, match="size 3"):
            call(wrong)
    traj = TrajectoryConverter(JointGMM(2).fit(np.hstack([x, x]), np.hstack([y, y])))
    with pytest.raises(ParameterError, match="size 3"):
        traj.predict(wrong)


def test_gmm_file_round_trip_and_refusals(rng: np.random.Generator, tmp_path: Path) -> None:
    from lipsync_studio.io.gmm_file import load_gmm, save_gmm

    x, y = _joint_data(rng)
    gmm = JointGMM(3).fit(x, y)
    path = save_gmm(tmp_path / "sub" / "g.npz", gmm, header={"format": "test", "history": 4})
    back = load_gmm(path, expect={"format": "test", "history": 4})
    np.testing.assert_array_equal(back.predict(x), gmm.predict(x))
    assert (back.n_iter_, back.converged_) == (gmm.n_iter_, gmm.converged_)
    with pytest.raises(ModelFileError, match="another model"):
        load_gmm(path, expect={"format": "test", "history": 5})
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ModelFileError, match="not a readable GMM file"):
        load_gmm(path, expect={"format": "test"})
    assert [p.name for p in path.parent.iterdir()] == ["g.npz"]  # no temporary left behind


def test_a_model_records_its_split_and_settings(small_corpus, tmp_path: Path) -> None:
    """Whoever trains a model (CLI, crossval, tests), the model says what it was trained on."""
    from lipsync_studio.core.training import model_em_settings, train_model
    from lipsync_studio.io.model_file import load_model, save_model

    utts = small_corpus.utterances[:30]
    held = [u.name for u in small_corpus.utterances[30:36]]
    cfg = TrainConfig(
        mixtures=2, aux_mixtures=2, history=3, histories=(3,), max_iter=5, tol=1e-2, random_state=7
    )
    model = train_model(utts, small_corpus.kind, train_config=cfg, held_out=held)
    back = load_model(save_model(model, tmp_path / "m.npz"))
    assert back.meta["train_utterances"] == sorted(u.name for u in utts)
    assert back.meta["held_out"] == sorted(held)
    assert model_em_settings(back) == cfg.em_settings()
    json.dumps(back.meta)


def test_a_new_L_is_returned_not_written_into_the_model(small_model, small_corpus, tmp_path: Path) -> None:
    """Training a new L leaves the model as it was; installing it is the caller's (one) step."""
    from lipsync_studio.pipeline.retrain import ensure_history, load_cached_histories

    names = [u.name for u in small_corpus.utterances[:20]]
    before = dict(small_model.proposed.principal_gmms)
    cache = tmp_path / "cache"
    gmm, trained = ensure_history(
        small_model, 2, cache_dir=cache, root=small_corpus.root, names=names
    )
    assert trained and small_model.proposed.principal_gmms == before
    assert set(load_cached_histories(small_model, cache)) == {2}
    again, trained = ensure_history(small_model, 2, cache_dir=cache)
    assert not trained
    np.testing.assert_array_equal(again.means_, gmm.means_)
    seen = small_model.proposed.principal_gmms
    small_model.proposed.add_principal(2, gmm)
    try:
        assert 2 not in seen and 2 in small_model.proposed.histories  # replaced, not changed in place
        assert small_model.convert(small_corpus.utterances[0].mfcc, "proposed", 2).shape[1] == 10
    finally:
        small_model.proposed.principal_gmms = before
