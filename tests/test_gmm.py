"""Joint-density GMM conversion (eq. 3-5) against a hand-computed case and scikit-learn."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal, norm

from lipsync_studio.core.gmm import _CHUNK, JointGMM


def test_mmse_two_mixture_hand_computed() -> None:
    # Two 2-D mixtures over z = [x; y] with scalar x, y.
    w = np.array([0.3, 0.7])
    mu = np.array([[0.0, 1.0], [2.0, -1.0]])
    cov = np.array([[[1.0, 0.5], [0.5, 2.0]], [[0.5, -0.2], [-0.2, 1.0]]])
    gmm = JointGMM.from_arrays({"weights": w, "means": mu, "covariances": cov, "dx": 1})
    x = np.array([[-1.0], [0.7], [3.0]])
    # By hand: p(m|x) proportional to w_m N(x; mu_x, s_xx); E_m = mu_y + s_yx / s_xx (x - mu_x).
    lik = np.stack([w[m] * norm.pdf(x[:, 0], mu[m, 0], np.sqrt(cov[m, 0, 0])) for m in range(2)], axis=1)
    post = lik / lik.sum(axis=1, keepdims=True)
    e = np.stack([mu[m, 1] + cov[m, 1, 0] / cov[m, 0, 0] * (x[:, 0] - mu[m, 0]) for m in range(2)], axis=1)
    expected = (post * e).sum(axis=1)
    np.testing.assert_allclose(np.exp(gmm.log_posterior(x)), post, rtol=1e-12)
    np.testing.assert_allclose(gmm.predict(x)[:, 0], expected, rtol=1e-12)
    # Conditional variance D_m = s_yy - s_yx^2 / s_xx.
    np.testing.assert_allclose(gmm.conditional_cov_[:, 0, 0], cov[:, 1, 1] - cov[:, 1, 0] ** 2 / cov[:, 0, 0])


def test_posterior_matches_sklearn_predict_proba(rng: np.random.Generator) -> None:
    x = rng.standard_normal((600, 3))
    y = x @ rng.standard_normal((3, 2)) + 0.1 * rng.standard_normal((600, 2))
    gmm = JointGMM(4).fit(x, y)
    ref = gmm.to_sklearn().predict_proba(x)
    np.testing.assert_allclose(np.exp(gmm.log_posterior(x)), ref, atol=1e-10)


def test_single_mixture_is_linear_regression(rng: np.random.Generator) -> None:
    """With M=1, eq. 3 is the least-squares affine regression of y on x (the joint Gaussian)."""
    x = rng.standard_normal((2000, 3))
    y = x @ np.array([[1.0], [-2.0], [0.5]]) + 0.3 + 0.05 * rng.standard_normal((2000, 1))
    from lipsync_studio.config import TrainConfig

    gmm = JointGMM(1, em=TrainConfig(reg_covar=1e-9, em_subsample=1).em_settings()).fit(x, y)
    design = np.hstack([x, np.ones((2000, 1))])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    xt = rng.standard_normal((5, 3))
    np.testing.assert_allclose(gmm.predict(xt), np.hstack([xt, np.ones((5, 1))]) @ coef, atol=1e-6)


def test_long_input_is_chunked_consistently(rng: np.random.Generator) -> None:
    x = rng.standard_normal((600, 2))
    y = np.sin(x[:, :1]) + 0.1 * rng.standard_normal((600, 1))
    gmm = JointGMM(3).fit(x, y)
    long = rng.standard_normal((10000, 2))
    np.testing.assert_allclose(gmm.predict(long)[:5], gmm.predict(long[:5]), atol=1e-12)


def _random_joint_gmm(rng: np.random.Generator, *, m: int, dx: int, dy: int) -> tuple[np.ndarray, ...]:
    """Weights, means and well-conditioned full covariances of a random joint GMM."""
    d = dx + dy
    weights = rng.dirichlet(np.ones(m))
    means = rng.standard_normal((m, d))
    factors = rng.standard_normal((m, d, d))
    covariances = np.einsum("mij,mkj->mik", factors, factors) / d + 0.5 * np.eye(d)
    return weights, means, covariances


@pytest.mark.parametrize("n_frames", [_CHUNK - 1, _CHUNK, _CHUNK + 1, 2 * _CHUNK + 7])
def test_every_row_across_chunk_boundaries_matches_a_per_frame_reference(
    n_frames: int, rng: np.random.Generator
) -> None:
    """predict works in chunks of frames: each row, the ones either side of every chunk boundary
    included, must equal eq. 3-5 computed for that frame alone from the raw parameters."""
    dx, dy = 3, 2
    w, mu, cov = _random_joint_gmm(rng, m=4, dx=dx, dy=dy)
    gmm = JointGMM.from_arrays({"weights": w, "means": mu, "covariances": cov, "dx": dx})
    x = 1.5 * rng.standard_normal((n_frames, dx))
    # Independent reference: p(m|x) from scipy's densities, E_m = mu_y + S_yx S_xx^-1 (x - mu_x).
    lik = np.stack(
        [w[m] * multivariate_normal(mu[m, :dx], cov[m, :dx, :dx]).pdf(x) for m in range(len(w))], axis=1
    )
    post = lik / lik.sum(axis=1, keepdims=True)
    cond = np.stack(
        [
            mu[m, dx:] + np.linalg.solve(cov[m, :dx, :dx], (x - mu[m, :dx]).T).T @ cov[m, :dx, dx:]
            for m in range(len(w))
        ],
        axis=1,
    )
    expected = np.einsum("tm,tmi->ti", post, cond)

    predicted = gmm.predict(x)
    assert predicted.shape == (n_frames, dy)
    np.testing.assert_allclose(np.exp(gmm.log_posterior(x)), post, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(predicted, expected, rtol=1e-9, atol=1e-12)
    for boundary in range(_CHUNK, n_frames, _CHUNK):
        rows = slice(boundary - 2, boundary + 2)
        np.testing.assert_allclose(predicted[rows], expected[rows], rtol=1e-9, atol=1e-12)
        # The same rows converted on their own, well inside one chunk.
        np.testing.assert_allclose(gmm.predict(x[rows]), expected[rows], rtol=1e-9, atol=1e-12)
