"""Joint-density GMMs and their MMSE regression (paper eq. 1-5, reused by eq. 6-9).

A ``JointGMM`` models z = [x; y] with full covariances (eq. 1-2). At fit (or load) time it
computes, once per mixture m, the Cholesky factor of the source covariance, the regression
matrix A_m = Sigma_m^(yx) Sigma_m^(xx)^-1, the offset mu_m^(y) - A_m mu_m^(x), and the
conditional covariance D_m = Sigma_m^(yy) - A_m Sigma_m^(xy); conversion is then vectorised
over frames.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import scipy.linalg

from lipsync_studio.config import EMSettings, TrainConfig
from lipsync_studio.errors import ModelFileError, ParameterError

logger = logging.getLogger(__name__)

_LOG_2PI = float(np.log(2.0 * np.pi))
_CHUNK = 4096

IterationCallback = Callable[[int, int], None]
"""on_iteration(iteration, max_iter), called after each EM iteration; raising stops the fit."""


class JointGMM:
    """GMM on joint vectors z = [x; y] (eq. 1-2) with MMSE conversion of x to y (eq. 3-5).

    As in scikit-learn, ``__init__`` only stores the settings; ``fit`` validates and trains, and
    fitted state ends in ``_``.

    Parameters
    ----------
    n_components : int
        M, the number of mixtures.
    em : EMSettings or None
        EM settings (default: ``TrainConfig().em_settings()``).
    """

    def __init__(self, n_components: int, *, em: EMSettings | None = None) -> None:
        self.n_components = n_components
        self.em = em

    # -- training -----------------------------------------------------------------------------
    def fit(self, x: np.ndarray, y: np.ndarray, *, on_iteration: IterationCallback | None = None) -> JointGMM:
        """Fit by EM on every ``em.subsample``-th frame of the joint vectors z = [x; y].

        EM is scikit-learn's, run one iteration per call (warm start), which gives the same
        parameters as one call with ``max_iter`` iterations: each call is one E and one M step.
        Convergence is judged here as scikit-learn does, by the change of the per-frame lower
        bound falling below ``em.tol``.

        Parameters
        ----------
        x : np.ndarray [shape=(T, Dx)], source (standardised audio features, maybe with y^p)
        y : np.ndarray [shape=(T, Dy)], target (standardised visual features)
        on_iteration : callable(iteration, max_iter) or None
            Called after each EM iteration; it may raise (for example ``Cancelled``) to stop.
        """
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.mixture import GaussianMixture

        if int(self.n_components) < 1:
            raise ParameterError(f"a GMM needs at least 1 mixture, got {self.n_components}")
        em = self.em if self.em is not None else TrainConfig().em_settings()
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if x.ndim != 2 or y.ndim != 2 or x.shape[1] == 0 or y.shape[1] == 0:
            raise ParameterError(f"x and y must be (frames, dims) arrays, got {x.shape} and {y.shape}")
        if x.shape[0] != y.shape[0]:
            raise ParameterError(f"x and y have {x.shape[0]} and {y.shape[0]} frames")
        z = np.hstack([x, y])[:: em.subsample]
        if not np.all(np.isfinite(z)):
            raise ParameterError("training frames hold NaN or inf values")
        if z.shape[0] < 2 * self.n_components:
            raise ParameterError(f"{z.shape[0]} training frames are too few for {self.n_components} mixtures")
        gm = GaussianMixture(
            n_components=self.n_components,
            covariance_type="full",
            reg_covar=em.reg_covar,
            max_iter=1,
            tol=em.tol,
            init_params="k-means++",
            random_state=em.random_state,
            warm_start=True,
        )
        start = time.perf_counter()
        previous = -np.inf
        converged = False
        iterations = 0
        for iterations in range(1, em.max_iter + 1):
            with warnings.catch_warnings():
                # One iteration per call never "converges" by itself; convergence is judged here.
                warnings.simplefilter("ignore", ConvergenceWarning)
                gm.fit(z)
            if on_iteration is not None:
                on_iteration(iterations, em.max_iter)
            if abs(gm.lower_bound_ - previous) < em.tol:
                converged = True
                break
            previous = gm.lower_bound_
        self.fit_seconds_ = time.perf_counter() - start
        self.n_iter_ = iterations
        self.converged_ = converged
        self.n_train_frames_ = int(z.shape[0])
        self.weights_ = gm.weights_.astype(np.float64)
        self.means_ = gm.means_.astype(np.float64)
        self.covariances_ = gm.covariances_.astype(np.float64)
        self.dx_ = int(x.shape[1])
        self._prepare()
        logger.info(
            "EM M=%d D=%d on %d frames: %d iterations in %.1f s",
            self.n_components,
            z.shape[1],
            z.shape[0],
            self.n_iter_,
            self.fit_seconds_,
        )
        return self

    @classmethod
    def _from_parameters(
        cls, weights: np.ndarray, means: np.ndarray, covariances: np.ndarray, dx: int
    ) -> JointGMM:
        """Rebuild a fitted GMM from its parameters (``from_arrays`` reads them by name)."""
        weights = np.asarray(weights, dtype=np.float64)
        means = np.asarray(means, dtype=np.float64)
        covariances = np.asarray(covariances, dtype=np.float64)
        if weights.ndim != 1 or weights.shape[0] < 1:
            raise ModelFileError(f"GMM weights must be a non-empty vector, got shape {weights.shape}")
        m = weights.shape[0]
        if means.ndim != 2 or means.shape[0] != m or covariances.shape != (m, means.shape[1], means.shape[1]):
            raise ModelFileError(
                f"GMM parameters do not fit together: weights {weights.shape}, means {means.shape}, "
                f"covariances {covariances.shape}"
            )
        if not (0 < dx < means.shape[1]):
            raise ModelFileError(f"GMM source dimension {dx} is out of range for D={means.shape[1]}")
        gmm = cls(m)
        gmm.weights_, gmm.means_, gmm.covariances_, gmm.dx_ = weights, means, covariances, int(dx)
        try:
            gmm._prepare()
        except np.linalg.LinAlgError as exc:
            raise ModelFileError("GMM covariances are not positive definite") from exc
        return gmm

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The parameters and fit statistics as plain arrays (what GMM and model files store)."""
        self._require_fitted()
        arrays = {
            "weights": self.weights_,
            "means": self.means_,
            "covariances": self.covariances_,
            "dx": np.array(self.dx_),
        }
        if hasattr(self, "n_iter_"):
            arrays["fit_seconds"] = np.array(float(self.fit_seconds_))
            arrays["n_iter"] = np.array(int(self.n_iter_))
            arrays["converged"] = np.array(bool(self.converged_))
        return arrays

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, Any]) -> JointGMM:
        """Inverse of ``to_arrays``: ``weights`` (M,), ``means`` (M, D), ``covariances`` (M, D, D)
        and ``dx``; the fit statistics are optional (older files lack them).

        Raises
        ------
        ModelFileError
            when a parameter is missing or the parameters do not make a GMM.
        """
        missing = [k for k in ("weights", "means", "covariances", "dx") if k not in arrays]
        if missing:
            raise ModelFileError(f"GMM parameters {', '.join(missing)} are missing")
        gmm = cls._from_parameters(
            arrays["weights"], arrays["means"], arrays["covariances"], int(arrays["dx"])
        )
        if "n_iter" in arrays:
            gmm.fit_seconds_ = float(arrays["fit_seconds"])
            gmm.n_iter_ = int(arrays["n_iter"])
            gmm.converged_ = bool(arrays["converged"])
        return gmm

    def _prepare(self) -> None:
        """Per-mixture quantities for eq. 4-5, computed once."""
        dx = self.dx_
        mu_x, mu_y = self.means_[:, :dx], self.means_[:, dx:]
        s_xx = self.covariances_[:, :dx, :dx]
        s_yx = self.covariances_[:, dx:, :dx]
        s_yy = self.covariances_[:, dx:, dx:]
        chol = np.linalg.cholesky(s_xx)
        eye = np.eye(dx)
        # Inverse Cholesky factors: ||P_m (x - mu_m)||^2 is the Mahalanobis distance of eq. 4.
        self._prec_chol = np.stack([scipy.linalg.solve_triangular(c, eye, lower=True) for c in chol])
        self._prec_mu = np.einsum("mij,mj->mi", self._prec_chol, mu_x)
        log_det = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        self._log_norm = np.log(self.weights_) - 0.5 * (log_det + dx * _LOG_2PI)
        # A_m = S_yx S_xx^-1 via the Cholesky factor (eq. 5).
        a = np.stack([scipy.linalg.cho_solve((c, True), syx.T).T for c, syx in zip(chol, s_yx, strict=True)])
        self.regression_ = a
        self.offset_ = mu_y - np.einsum("mij,mj->mi", a, mu_x)
        self.conditional_cov_ = s_yy - np.einsum("mij,mkj->mik", a, s_yx)
        # Every mixture's factor and regression side by side, so a block of frames meets them
        # all in one matrix product (x @ [P_1^T ... P_M^T]) rather than M small ones: measured
        # 16.7 against 35.8 ms for 6000 frames of 20 features and 40 mixtures, the same numbers.
        m = len(self.weights_)
        self._prec_stack = np.ascontiguousarray(self._prec_chol.transpose(2, 0, 1).reshape(dx, m * dx))
        self._prec_mu_flat = self._prec_mu.reshape(-1)
        self._regression_stack = np.ascontiguousarray(a.transpose(2, 0, 1).reshape(dx, -1))
        self._offset_flat = self.offset_.reshape(-1)

    # -- conversion ---------------------------------------------------------------------------
    @property
    def dy_(self) -> int:
        return int(self.means_.shape[1] - self.dx_)

    def _require_fitted(self) -> None:
        if not hasattr(self, "weights_"):
            raise ParameterError("this GMM is not fitted yet; call fit() or load a model file")

    def _source_frames(self, x: np.ndarray) -> np.ndarray:
        """``x`` as float64 (T, Dx), or a ParameterError naming the width expected."""
        self._require_fitted()
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        if x.ndim != 2 or x.shape[1] != self.dx_:
            raise ParameterError(
                f"expected source vectors of size {self.dx_}, got an array of shape {np.shape(x)}"
            )
        return x

    def log_posterior(self, x: np.ndarray) -> np.ndarray:
        """log p(m | x_t) for every frame and mixture (eq. 4).

        Parameters
        ----------
        x : np.ndarray [shape=(T, Dx)]

        Returns
        -------
        np.ndarray [shape=(T, M)]
        """
        return self._log_posterior(self._source_frames(x))

    def _log_posterior(self, x: np.ndarray) -> np.ndarray:
        t, (m, dx) = x.shape[0], self._prec_mu.shape
        z = x @ self._prec_stack
        z -= self._prec_mu_flat
        z3 = z.reshape(t, m, dx)
        log_joint = self._log_norm - 0.5 * np.einsum("tmi,tmi->tm", z3, z3)
        # logsumexp over mixtures, written out: scipy's adds ~0.1 ms per call on the live path.
        peak = log_joint.max(axis=1, keepdims=True)
        log_total = peak + np.log(np.exp(log_joint - peak).sum(axis=1, keepdims=True))
        return np.asarray(log_joint - log_total)

    def component_means(self, x: np.ndarray) -> np.ndarray:
        """E_{m,t}^(y) = mu_m^(y) + A_m (x_t - mu_m^(x)) (eq. 5), [shape=(M, T, Dy)]."""
        return self._component_means(self._source_frames(x))

    def _component_means(self, x: np.ndarray) -> np.ndarray:
        return self._frame_means(x).transpose(1, 0, 2)

    def _frame_means(self, x: np.ndarray) -> np.ndarray:
        """E_{m,t}^(y) laid out by frame, [shape=(T, M, Dy)]."""
        means = x @ self._regression_stack
        means += self._offset_flat
        return means.reshape(x.shape[0], len(self.weights_), self.dy_)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """MMSE estimate y_t = sum_m p(m|x_t) E_{m,t}^(y) (eq. 3), [shape=(T, Dy)].

        Frames are processed in chunks so long inputs stay within bounded memory.
        """
        x = self._source_frames(x)
        out = np.empty((x.shape[0], self.dy_))
        for start in range(0, x.shape[0], _CHUNK):
            xs = x[start : start + _CHUNK]
            post = np.exp(self._log_posterior(xs))
            out[start : start + _CHUNK] = np.einsum("tm,tmi->ti", post, self._frame_means(xs))
        return out

    def predict_frame(self, x: np.ndarray) -> np.ndarray:
        """One frame of eq. 3, [shape=(Dx,)] -> [shape=(Dy,)], by the same kernel as ``predict``."""
        return self.predict(x.reshape(1, -1))[0]

    def to_sklearn(self) -> Any:
        """The x-marginal as a fitted scikit-learn GaussianMixture (the benchmark's reference)."""
        from sklearn.mixture import GaussianMixture

        dx = self.dx_
        gm = GaussianMixture(n_components=self.n_components, covariance_type="full")
        gm.weights_ = self.weights_
        gm.means_ = self.means_[:, :dx]
        gm.covariances_ = self.covariances_[:, :dx, :dx]
        chol = np.linalg.cholesky(gm.covariances_)
        gm.precisions_cholesky_ = np.stack(
            [scipy.linalg.solve_triangular(c, np.eye(dx), lower=True).T for c in chol]
        )
        gm.precisions_ = np.einsum("mij,mkj->mik", gm.precisions_cholesky_, gm.precisions_cholesky_)
        gm.converged_ = True
        gm.n_iter_ = 0
        gm.lower_bound_ = 0.0
        return gm
