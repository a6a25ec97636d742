"""Audio-to-visual converters: conventional MMSE, the paper's proposed (Markov) method,
trajectory MLPG.

All three work on standardised features: x_t (T, Dx) MFCCs, y_t (T, Dy) visual PCA coefficients.

- Conventional (eq. 3-5): y_t = E[y_t | x_t] under a joint GMM.
- Proposed (eq. 6-11): an auxiliary conventional GMM gives y_{t,a}; the previous visual state
  y^p_t is the mean of the last L auxiliary estimates (eq. 11); a principal GMM on
  [x_t; y^p_t; y_t] gives y_t = E[y_t | x_t, y^p_t] (eq. 9).
- Trajectory (Toda et al. 2007): a GMM on [x, dx, y, dy]; per frame the suboptimal mixture
  sequence m_t = argmax_m p(m | x_t, dx_t) picks a conditional mean and covariance of
  [y_t; dy_t], and maximum-likelihood parameter generation (MLPG) solves for the whole static
  trajectory at once. It needs the whole utterance, so it is the non-causal baseline.

Start-of-utterance rule for eq. 11: auxiliary estimates before the first frame are taken equal
to the first frame's estimate y_{0,a}, so y^p_0 = y_{0,a} and y^p_t for t < L averages the
available past with copies of y_{0,a}. The same rule is used in training and conversion, and
the streaming converter reproduces it by filling its history with y_{0,a} at the first frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg
import scipy.sparse

from lipsync_studio.core.gmm import IterationCallback, JointGMM
from lipsync_studio.errors import ParameterError


def previous_visual_state(auxiliary_estimates: np.ndarray, history: int) -> np.ndarray:
    """y^p_t = (1/L) sum_{i=1..L} y_{t-i,a} (eq. 11), with the start-of-utterance rule.

    Parameters
    ----------
    auxiliary_estimates : np.ndarray [shape=(T, Dy)]
        y_{t,a} for one utterance, from the auxiliary GMM.
    history : int
        L >= 1.

    Returns
    -------
    np.ndarray [shape=(T, Dy)]
    """
    if history < 1:
        raise ParameterError(f"history L must be at least 1, got {history}")
    aux = np.asarray(auxiliary_estimates, dtype=np.float64)
    if aux.shape[0] == 0:
        return aux.copy()
    padded = np.concatenate([np.repeat(aux[:1], history, axis=0), aux[:-1]])
    csum = np.concatenate([np.zeros((1, aux.shape[1])), np.cumsum(padded, axis=0)])
    t = np.arange(aux.shape[0])
    return (csum[t + history] - csum[t]) / history


def principal_inputs(x: np.ndarray, auxiliary_gmm: JointGMM, history: int) -> np.ndarray:
    """X_t = [x_t; y^p_t] for one utterance (eq. 6), [shape=(T, Dx + Dy)]."""
    aux = auxiliary_gmm.predict(x)
    return np.hstack([x, previous_visual_state(aux, history)])


class ProposedConverter:
    """The paper's proposed conversion: auxiliary GMM, previous visual state, principal GMM.

    Parameters
    ----------
    auxiliary_gmm : JointGMM
        Conventional GMM on [x; y] with Ma mixtures.
    principal_gmms : dict[int, JointGMM]
        Principal GMM on [x; y^p; y] with M mixtures, one for each history L it was trained for.
    """

    def __init__(self, auxiliary_gmm: JointGMM, principal_gmms: dict[int, JointGMM]) -> None:
        if not principal_gmms:
            raise ParameterError("the proposed method needs at least one principal GMM")
        self.auxiliary_gmm = auxiliary_gmm
        self.principal_gmms = dict(principal_gmms)

    @property
    def histories(self) -> tuple[int, ...]:
        return tuple(sorted(self.principal_gmms))

    def principal_gmm(self, history: int) -> JointGMM:
        try:
            return self.principal_gmms[history]
        except KeyError:
            raise ParameterError(
                f"no principal GMM for L={history}; this model has L in {list(self.histories)}. "
                "Train one with `lipsync train ... --histories L`, or pick L in the app, which trains it."
            ) from None

    def add_principal(self, history: int, gmm: JointGMM) -> None:
        """Install the principal GMM of L = ``history``.

        The dict is replaced, not changed in place, so a conversion running on another thread
        keeps a consistent view of the GMMs it started with.
        """
        if gmm.dx_ != self.auxiliary_gmm.dx_ + self.auxiliary_gmm.dy_:
            raise ParameterError(
                f"a principal GMM for this model takes {self.auxiliary_gmm.dx_ + self.auxiliary_gmm.dy_} "
                f"inputs [x; y^p], not {gmm.dx_}"
            )
        self.principal_gmms = {**self.principal_gmms, history: gmm}

    def predict(self, x: np.ndarray, history: int) -> np.ndarray:
        """Convert one utterance, [shape=(T, Dx)] -> [shape=(T, Dy)] (eq. 9 with eq. 11)."""
        gmm = self.principal_gmm(history)
        return gmm.predict(principal_inputs(x, self.auxiliary_gmm, history))


def train_principal_gmm(
    x_utts: Sequence[np.ndarray],
    y_utts: Sequence[np.ndarray],
    auxiliary_gmm: JointGMM,
    history: int,
    gmm: JointGMM,
    *,
    on_iteration: IterationCallback | None = None,
) -> JointGMM:
    """Train a principal GMM as the paper's "Audio-visual model training" paragraph says.

    The auxiliary GMM converts every training frame (eq. 3), y^p_t follows from eq. 11 per
    utterance, and the principal GMM is fitted by EM on {x_t, y^p_t, y_t}.

    Parameters
    ----------
    x_utts, y_utts : per-utterance standardised x [shape=(T_i, Dx)] and y [shape=(T_i, Dy)]
    on_iteration : passed to ``JointGMM.fit`` (progress, cancelling)
    """
    xs = [principal_inputs(x, auxiliary_gmm, history) for x in x_utts]
    return gmm.fit(np.vstack(xs), np.vstack(y_utts), on_iteration=on_iteration)


# -- trajectory GMM (MLPG) -------------------------------------------------------------------


def deltas(f: np.ndarray) -> np.ndarray:
    """Delta features 0.5 (f_{t+1} - f_{t-1}), edges clamped, [shape=(T, D)] -> [shape=(T, D)]."""
    if f.shape[0] < 2:
        return np.zeros_like(f)
    padded = np.concatenate([f[:1], f, f[-1:]])
    return 0.5 * (padded[2:] - padded[:-2])


def with_deltas(f: np.ndarray) -> np.ndarray:
    """[f_t; df_t], [shape=(T, D)] -> [shape=(T, 2D)]."""
    return np.hstack([f, deltas(f)])


def delta_window_matrix(n_frames: int, dim: int) -> scipy.sparse.csr_matrix:
    """W with o = W c, o_t = [c_t; dc_t], time-major, [shape=(2 T D, T D)]; matches ``deltas``."""
    t = n_frames
    eye_t = scipy.sparse.identity(t, format="csr")
    prev = np.maximum(np.arange(t) - 1, 0)
    nxt = np.minimum(np.arange(t) + 1, t - 1)
    rows = np.concatenate([np.arange(t), np.arange(t)])
    cols = np.concatenate([nxt, prev])
    vals = np.concatenate([np.full(t, 0.5), np.full(t, -0.5)])
    d_t = scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(t, t))
    eye_d = scipy.sparse.identity(dim, format="csr")
    static = scipy.sparse.kron(eye_t, eye_d, format="csr")
    delta = scipy.sparse.kron(d_t, eye_d, format="csr")
    # Interleave per frame: rows [static_t (D), delta_t (D)].
    order = np.arange(2 * t * dim).reshape(t, 2, dim)
    w = scipy.sparse.vstack([static, delta], format="csr")
    perm = np.empty(2 * t * dim, dtype=np.int64)
    perm[order[:, 0, :].ravel()] = np.arange(t * dim)
    perm[order[:, 1, :].ravel()] = t * dim + np.arange(t * dim)
    return w[perm]


def mlpg(means: np.ndarray, precisions: np.ndarray) -> np.ndarray:
    """Maximum-likelihood parameter generation with static and delta features.

    Solves (W^T P W) c = W^T P o for the static trajectory c, where o stacks the per-frame means
    [mu_t; dmu_t] and P is block-diagonal with the per-frame precision matrices. The system is
    symmetric positive definite and banded (half-bandwidth 3D - 1 in time-major order), solved by
    a banded Cholesky factorisation.

    Parameters
    ----------
    means : np.ndarray [shape=(T, 2D)]
    precisions : np.ndarray [shape=(T, 2D, 2D)]

    Returns
    -------
    np.ndarray [shape=(T, D)]
    """
    t, d2 = means.shape
    d = d2 // 2
    w = delta_window_matrix(t, d)
    p = scipy.sparse.block_diag(list(precisions), format="csr")
    wtp = w.T @ p
    a = (wtp @ w).tocsr()
    b = wtp @ means.reshape(-1)
    bandwidth = min(3 * d - 1, t * d - 1)
    banded = np.zeros((bandwidth + 1, t * d))
    for k in range(bandwidth + 1):
        diag = a.diagonal(k)
        banded[bandwidth - k, k:] = diag
    c = scipy.linalg.solveh_banded(banded, b, lower=False)
    return c.reshape(t, d)


MLPG_WINDOW = 3000
MLPG_OVERLAP = 100


class TrajectoryConverter:
    """Toda's trajectory GMM with the suboptimal mixture sequence and MLPG.

    Parameters
    ----------
    gmm : JointGMM
        Joint GMM on [x; dx; y; dy] (source dimension 2 Dx).
    """

    def __init__(self, gmm: JointGMM) -> None:
        self.gmm = gmm
        # Precision of [y; dy] given [x; dx] under each mixture, computed once.
        self._precisions = np.linalg.inv(gmm.conditional_cov_)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Convert one whole utterance, [shape=(T, Dx)] -> [shape=(T, Dy)].

        Sequences longer than ``MLPG_WINDOW`` frames are solved in windows overlapping by
        ``MLPG_OVERLAP`` frames on each side, keeping each window's centre: MLPG couples frames
        only through the delta window, so its influence across 1 s is negligible, and memory
        stays bounded for hour-long inputs.
        """
        x = np.atleast_2d(np.asarray(x, dtype=np.float64))
        if x.ndim != 2 or 2 * x.shape[1] != self.gmm.dx_:
            raise ParameterError(
                f"expected source vectors of size {self.gmm.dx_ // 2}, got an array of shape {np.shape(x)}"
            )
        t = x.shape[0]
        if t == 0:
            return np.zeros((0, self.gmm.dy_ // 2))
        source = with_deltas(x)
        out = np.empty((t, self.gmm.dy_ // 2))
        for start in range(0, t, MLPG_WINDOW):
            stop = min(start + MLPG_WINDOW, t)
            lo, hi = max(start - MLPG_OVERLAP, 0), min(stop + MLPG_OVERLAP, t)
            part = source[lo:hi]
            mixture = np.argmax(self.gmm.log_posterior(part), axis=1)
            means = self.gmm.component_means(part)[mixture, np.arange(hi - lo)]
            out[start:stop] = mlpg(means, self._precisions[mixture])[start - lo : stop - lo]
        return out


def train_trajectory_gmm(
    x_utts: Sequence[np.ndarray], y_utts: Sequence[np.ndarray], gmm: JointGMM
) -> JointGMM:
    """Fit the joint GMM on [x; dx; y; dy], deltas taken within each utterance."""
    xs = np.vstack([with_deltas(x) for x in x_utts])
    ys = np.vstack([with_deltas(y) for y in y_utts])
    return gmm.fit(xs, ys)


# -- streaming (causal) converters -----------------------------------------------------------


class StreamingConventional:
    """Frame-by-frame eq. 3, identical to ``JointGMM.predict`` on the whole input."""

    def __init__(self, gmm: JointGMM) -> None:
        self.gmm = gmm

    def reset(self) -> None:
        """Nothing to forget: the conventional method has no state."""

    def step(self, x_t: np.ndarray) -> np.ndarray:
        """[shape=(Dx,)] -> [shape=(Dy,)]."""
        return self.gmm.predict_frame(x_t)


class StreamingProposed:
    """Frame-by-frame proposed conversion with a ring buffer of the last L auxiliary estimates."""

    def __init__(self, converter: ProposedConverter, history: int) -> None:
        self.auxiliary_gmm = converter.auxiliary_gmm
        self.principal_gmm = converter.principal_gmm(history)
        self.history = history
        self.reset()

    def reset(self) -> None:
        self._ring: np.ndarray | None = None
        self._pos = 0

    def step(self, x_t: np.ndarray) -> np.ndarray:
        """Convert one frame, [shape=(Dx,)] -> [shape=(Dy,)] (eq. 9, 11)."""
        aux = self.auxiliary_gmm.predict_frame(x_t)
        if self._ring is None:
            self._ring = np.repeat(aux[None], self.history, axis=0)
        previous = self._ring.mean(axis=0)
        y = self.principal_gmm.predict_frame(np.concatenate([x_t, previous]))
        self._ring[self._pos] = aux
        self._pos = (self._pos + 1) % self.history
        return y
