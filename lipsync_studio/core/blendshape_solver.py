"""Blendshape weights from a landmark shape: the energy of eq. 12 and two ways to minimise it.

In the delta form used throughout (see :mod:`lipsync_studio.core.key_shapes`), frame t gives a
shape delta ``d = s_t - s_neutral`` (136,) in aligned-frame pixels, and the weights b (J,) minimise

    E(b) = ||K b - d||^2 + beta ||b||^2,    0 <= b_j <= 1                  (eq. 12)

With ``H = K^T K`` (computed once) and ``c = K^T d`` (per frame) this is
``E(b) = b^T (H + beta I) b - 2 c^T b + d^T d``: a strictly convex quadratic when beta > 0.

Two solvers:

* ``'paper'``: b = sigmoid(r theta) (eq. 13) turns the box into an unconstrained problem in theta
  (held in ``|r theta| <= THETA_LIMIT``), whose gradient is eq. 14, ``dE/dtheta = 2 G K^T (K b -
  d) + 2 beta G b`` with ``G = diag(r b (1 - b))``. It is minimised to convergence, frame by
  frame, by a projected Newton method in theta (:class:`~lipsync_studio.core.theta_newton.
  PaperNewton`): the Newton step of eq. 12 in b over the weights not held at a bound, carried
  to theta through the inverse of eq. 13, with an Armijo search on E(sigmoid(r theta)). Each
  frame starts from the previous frame's theta (the first from rest, b = 1.2e-4) and stops once
  the KKT residual is below ``NEWTON_TOLERANCE`` (1e-10), or after ``SolverConfig.max_iter``
  iterations. Eq. 12 on that box is strictly convex in b for beta > 0 and sigmoid is monotone, so
  the minimiser is unique: it is the box QP over ``[B_MIN, 1 - B_MIN]``, which the solver reaches
  to 1e-9 on real frames (about one frame in 1500 exhausts the budget and stops within 6e-5).
  The L-BFGS the paper cites (:func:`lbfgs_minimise`, diagonally scaled, stopping at a residual
  of 1e-3) stays available; it stopped up to 0.05-0.08 short.
* ``'qp'``: the exact box-constrained minimiser over [0, 1], by a projected Newton method
  (Bertsekas 1982) vectorised over all frames at once. It is the reference and the fast batch
  path; it differs from ``'paper'`` by what the clamp's 1.2e-4 moves through coupling (6e-4 at
  most on the bench's frames).

About r. The sigmoid maps theta onto the open box, so at convergence every r reaches the same
minimiser. The Newton method works in u = r theta, so r changes the weights after any budget only
by rounding (scaling r by a power of two gives identical weights). ``max_iter`` and the warm start
change the answer only when the budget runs out; why r is not given an effect of its own (it was
measured) is in docs/solver.md.

Units: ``||K_j||^2`` is in px^2 of the aligned frame and beta is compared with it
(see :mod:`lipsync_studio.core.key_shapes`).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from lipsync_studio.config import SolverConfig
from lipsync_studio.core.key_shapes import N_LANDMARKS, active_key_shapes
from lipsync_studio.core.lbfgs import (
    ARMIJO_C1,
    B_MIN,
    KKT_TOLERANCE,
    LBFGS_MEMORY,
    MAX_BACKTRACKS,
    THETA_LIMIT,
    PaperLBFGS,
)
from lipsync_studio.core.theta_newton import NEWTON_TOLERANCE, PaperNewton
from lipsync_studio.errors import ParameterError

logger = logging.getLogger(__name__)

SHAPE_DIM = 2 * N_LANDMARKS
REST_THETA = -THETA_LIMIT
"""``r theta`` of every weight before the first frame and after a reset: the neutral face."""

QP_TOLERANCE = 1e-12
"""Projected Newton stops when the diagonally scaled KKT residual of every frame is below this."""
QP_MAX_ITER = 200
QP_CHUNK_FRAMES = 2048


def sigmoid_weights(theta: np.ndarray, r: float) -> np.ndarray:
    """Blendshape weights ``b = 1 / (1 + exp(-r theta))`` (eq. 13), computed without overflow.

    Parameters
    ----------
    theta : np.ndarray [shape=(..., J)]
    r : float, > 0

    Returns
    -------
    np.ndarray [shape=(..., J)], in (0, 1)
    """
    return 0.5 * (1.0 + np.tanh(0.5 * r * np.asarray(theta, dtype=np.float64)))


def paper_energy(
    theta: np.ndarray, gram: np.ndarray, projection: np.ndarray, delta_energy: float, *, beta: float, r: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """E of eq. 12 at b = sigmoid(r theta) (eq. 13), the energy :func:`lbfgs_minimise` descends.

    Parameters
    ----------
    theta : np.ndarray [shape=(J,)]
    gram : np.ndarray [shape=(J, J)], ``H = K^T K``
    projection : np.ndarray [shape=(J,)], ``c = K^T d``
    delta_energy : float, ``d^T d`` (only shifts E)
    beta, r : float, the constants of eq. 12 and eq. 13

    Returns
    -------
    energy : float, ``||K b - d||^2 + beta ||b||^2 = b^T (H b + beta b) - 2 c^T b + d^T d``
    b : np.ndarray [shape=(J,)], the weights of eq. 13
    hb : np.ndarray [shape=(J,)], ``H b``, kept so that :func:`paper_gradient` need not redo it
    """
    b = 0.5 * (1.0 + np.tanh(0.5 * r * theta))
    hb = gram @ b
    energy = float(b @ (hb + beta * b) - 2.0 * (projection @ b) + delta_energy)
    return energy, b, hb


def paper_gradient(
    b: np.ndarray, hb: np.ndarray, projection: np.ndarray, diag_a: np.ndarray, *, beta: float, r: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """The theta gradient of eq. 14 at b, a positive diagonal curvature and the KKT residual.

    Parameters
    ----------
    b, hb : np.ndarray [shape=(J,)], from :func:`paper_energy`
    projection : np.ndarray [shape=(J,)], ``c = K^T d``
    diag_a : np.ndarray [shape=(J,)], the diagonal of ``A = H + beta I``
    beta, r : float, the constants of eq. 12 and eq. 13

    Returns
    -------
    gradient : np.ndarray [shape=(J,)], ``2 G (K^T (K b - d) + beta b)`` with ``G = diag(g)``,
        ``g = r b (1 - b)`` (eq. 14), i.e. ``2 g e`` with ``e = A b - c``
    curvature : np.ndarray [shape=(J,)], ``2 g (g A_jj + r |(1 - 2 b_j) e_j|)``: the exact second
        derivative along theta_j is ``2 g_j^2 A_jj + 2 r g_j (1 - 2 b_j) e_j``, whose second term
        can be negative, so its magnitude is used (the L-BFGS start, see
        :meth:`~lipsync_studio.core.lbfgs.PaperLBFGS.minimise`)
    kkt : float, ``max |b - clip(b - e / diag(A), 0, 1)|`` in weight units, with b rescaled so
        the theta clamp counts as the box bound: zero only at the box-QP minimiser
    """
    e = hb + beta * b - projection
    slope = r * b * (1.0 - b)
    gradient = 2.0 * slope * e
    curvature = 2.0 * slope * (slope * diag_a + r * np.abs((1.0 - 2.0 * b) * e)) + 1e-300
    # Weights on the theta clamp count as on the box bound: [b_min, 1 - b_min] maps onto [0, 1].
    b_box = (b - B_MIN) * (1.0 / (1.0 - 2.0 * B_MIN))
    kkt = float(np.max(np.abs(b_box - np.minimum(np.maximum(b_box - e / diag_a, 0.0), 1.0))))
    return gradient, curvature, kkt


def lbfgs_minimise(
    theta0: np.ndarray,
    gram: np.ndarray,
    projection: np.ndarray,
    delta_energy: float,
    *,
    beta: float,
    r: float,
    max_iter: int,
    tol: float = KKT_TOLERANCE,
    memory: int = LBFGS_MEMORY,
) -> tuple[np.ndarray, int]:
    """Minimise eq. 12 over theta (eq. 13) for one frame by L-BFGS with the gradient of eq. 14.

    The one-call form of :meth:`lipsync_studio.core.lbfgs.PaperLBFGS.minimise`, which describes
    the method; a stream of frames keeps one ``PaperLBFGS`` instead, so its set-up is done once.

    Parameters
    ----------
    theta0 : np.ndarray [shape=(J,)], the start (the previous frame's theta)
    gram, projection, delta_energy, beta, r : as in :func:`paper_energy`
    max_iter : int, iteration budget
    tol : float, stop once the KKT residual of the box QP at b is at most this (weight units)
    memory : int, number of (s, y) pairs kept

    Returns
    -------
    theta : np.ndarray [shape=(J,)]
    iterations : int, iterations taken
    """
    return PaperLBFGS(gram, beta=beta, r=r, memory=memory).minimise(
        theta0, projection, delta_energy, max_iter=max_iter, tol=tol
    )


def solve_box_qp(
    gram: np.ndarray,
    projections: np.ndarray,
    *,
    beta: float,
    tol: float = QP_TOLERANCE,
    max_iter: int = QP_MAX_ITER,
) -> np.ndarray:
    """Exact minimiser of eq. 12 over the box 0 <= b <= 1 for many frames at once.

    Projected Newton (Bertsekas 1982) on ``f(b) = 1/2 b^T A b - c^T b`` with ``A = H + beta I``:
    variables at a bound whose gradient pushes outwards (within an epsilon that shrinks with the
    residual) are held, the rest take a Newton step on their sub-block of A, and an Armijo search
    along the projection arc keeps descent. Once each frame's active set is right, one full step
    lands on the minimiser. All frames share A, so the steps are batched linear solves.

    Parameters
    ----------
    gram : np.ndarray [shape=(J, J)], ``H = K^T K``
    projections : np.ndarray [shape=(T, J)], ``c_t = K^T d_t`` per frame
    beta : float, >= 0
    tol : float, on ``max |b - clip(b - g / diag(A))|`` per frame
    max_iter : int

    Returns
    -------
    np.ndarray [shape=(T, J)], in [0, 1]
    """
    c_all = np.asarray(projections, dtype=np.float64)
    n_frames, n_b = c_all.shape
    out = np.zeros((n_frames, n_b))
    if n_frames == 0 or n_b == 0:
        return out
    a = np.asarray(gram, dtype=np.float64) + beta * np.eye(n_b)
    # A tiny ridge keeps the sub-block solves regular when beta = 0 and K is rank deficient.
    jitter = 1e-13 * float(np.trace(a)) / n_b + 1e-300
    a_reg = a + jitter * np.eye(n_b)
    diag = np.diagonal(a_reg).copy()
    for start in range(0, n_frames, QP_CHUNK_FRAMES):
        stop = min(start + QP_CHUNK_FRAMES, n_frames)
        out[start:stop] = _projected_newton(a, a_reg, diag, c_all[start:stop], tol, max_iter)
    return out


def _projected_newton(
    a: np.ndarray,
    a_reg: np.ndarray,
    diag: np.ndarray,
    c: np.ndarray,
    tol: float,
    max_iter: int,
) -> np.ndarray:
    b = np.clip(np.linalg.solve(a_reg, c.T).T, 0.0, 1.0)
    open_frames = np.arange(c.shape[0])
    for _ in range(max_iter):
        bo = b[open_frames]
        co = c[open_frames]
        g = bo @ a - co
        scaled = bo - np.clip(bo - g / diag, 0.0, 1.0)
        residual = np.max(np.abs(scaled), axis=1)
        keep = residual > tol
        if not np.any(keep):
            return b
        open_frames = open_frames[keep]
        bo, co, g, residual = bo[keep], co[keep], g[keep], residual[keep]
        eps = np.minimum(residual, 1e-3)[:, None]
        held = ((bo <= eps) & (g > 0.0)) | ((bo >= 1.0 - eps) & (g < 0.0))
        free = ~held
        block = a_reg[None, :, :] * (free[:, :, None] & free[:, None, :])
        idx = np.arange(a.shape[0])
        block[:, idx, idx] += held
        newton = np.linalg.solve(block, (-g * free)[:, :, None])[:, :, 0]
        direction = np.where(free, newton, -g / diag)
        f0 = 0.5 * np.einsum("tj,tj->t", bo @ a, bo) - np.einsum("tj,tj->t", co, bo)
        step = np.ones(bo.shape[0])
        pending = np.ones(bo.shape[0], dtype=bool)
        new_b = bo.copy()
        for _ in range(MAX_BACKTRACKS):
            rows = np.nonzero(pending)[0]
            trial = np.clip(bo[rows] + step[rows, None] * direction[rows], 0.0, 1.0)
            f1 = 0.5 * np.einsum("tj,tj->t", trial @ a, trial) - np.einsum("tj,tj->t", co[rows], trial)
            armijo = f1 <= f0[rows] + ARMIJO_C1 * np.einsum("tj,tj->t", g[rows], trial - bo[rows])
            new_b[rows[armijo]] = trial[armijo]
            pending[rows[armijo]] = False
            if not np.any(pending):
                break
            step[pending] *= 0.5
        b[open_frames] = new_b
    logger.debug(
        "box QP: %d of %d frames did not reach the KKT tolerance %.1e in %d iterations",
        open_frames.size,
        c.shape[0],
        tol,
        max_iter,
    )
    return b


class BlendshapeSolver:
    """Blendshape weights b (J,) from shape deltas ``d = s_t - s_neutral`` by eq. 12-14.

    Parameters
    ----------
    key_shapes : np.ndarray [shape=(136, J)], K in aligned-frame pixels (see ``key_shapes``)
    active : np.ndarray [shape=(J,), bool] or None, key shapes that take part; by default those
        whose norm is above ``ACTIVE_RELATIVE_THRESHOLD`` of the largest. The others stay at 0.
    """

    def __init__(self, key_shapes: np.ndarray, active: np.ndarray | None = None) -> None:
        K = np.asarray(key_shapes, dtype=np.float64)
        if K.ndim != 2 or K.shape[0] != SHAPE_DIM or K.shape[1] == 0:
            raise ParameterError(f"key_shapes must be (136, J) with J >= 1, got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ParameterError("key_shapes hold NaN or infinite values; rebuild them from the head")
        if active is None:
            mask = active_key_shapes(K)
        else:
            mask = np.asarray(active, dtype=bool)
            if mask.shape != (K.shape[1],):
                raise ParameterError(f"active must be a ({K.shape[1]},) mask, got {mask.shape}")
        self.key_shapes = K
        self.active = mask
        self._K = np.ascontiguousarray(K[:, mask])
        self._gram = self._K.T @ self._K

    @property
    def n_blendshapes(self) -> int:
        return int(self.key_shapes.shape[1])

    def restricted(self, allowed: np.ndarray) -> BlendshapeSolver:
        """A solver over the same K whose active shapes are also in ``allowed`` [shape=(J,), bool];
        the others stay at 0 (eq. 12 with those columns of K removed)."""
        allowed = np.asarray(allowed, dtype=bool)
        if allowed.shape != self.active.shape:
            raise ParameterError(f"allowed must be a ({self.n_blendshapes},) mask, got {allowed.shape}")
        if not np.any(self.active & allowed):
            raise ParameterError("none of the allowed blendshapes moves a landmark; the solve would be empty")
        return BlendshapeSolver(self.key_shapes, self.active & allowed)

    @property
    def gram(self) -> np.ndarray:
        """``H = K^T K`` (J_active, J_active) over the active key shapes."""
        return self._gram

    def energy(self, weights: np.ndarray, delta: np.ndarray, *, beta: float) -> float:
        """E of eq. 12 for weights (J,) and one shape delta (136,) or (68, 2)."""
        b = np.asarray(weights, dtype=np.float64).reshape(-1)
        d = np.asarray(delta, dtype=np.float64).reshape(-1)
        residual = self.key_shapes @ b - d
        return float(residual @ residual + beta * (b @ b))

    def solve(
        self,
        deltas: np.ndarray,
        config: SolverConfig,
        *,
        tol: float = NEWTON_TOLERANCE,
        start: StreamingSolver | None = None,
    ) -> np.ndarray:
        """Weights for every frame.

        Parameters
        ----------
        deltas : np.ndarray [shape=(T, 136) or (T, 68, 2)], ``s_t - s_neutral``, aligned-frame px
        config : SolverConfig, ``solver='qp'`` for the exact batch solve, ``'paper'`` for the
            warm-started per-frame Newton solve of eq. 13-14, ``'lbfgs'`` for the same problem by
            the paper's L-BFGS (both the same numbers as :meth:`stream`)
        tol : float, the paper solver's stopping KKT residual in weight units (``'qp'`` always
            solves to rounding)
        start : StreamingSolver or None, for ``'paper'``: continue from this solver's warm start
            (so a long clip solved in chunks gives the same numbers as in one piece)

        Returns
        -------
        np.ndarray [shape=(T, J)], in [0, 1]; inactive blendshapes are 0
        """
        d = self._check_deltas(deltas)
        out = np.zeros((d.shape[0], self.n_blendshapes))
        if not np.any(self.active):
            return out
        if config.solver == "qp":
            out[:, self.active] = solve_box_qp(self._gram, d @ self._K, beta=config.beta)
        else:
            stream = start if start is not None else self.stream(config, tol=tol)
            # The paper's path is sequential: each frame starts from the previous frame's theta.
            for t in range(d.shape[0]):
                out[t] = stream._step_checked(d[t])
        return out

    def stream(self, config: SolverConfig, *, tol: float = NEWTON_TOLERANCE) -> StreamingSolver:
        """A per-frame solver for the live path, warm-started from frame to frame."""
        return StreamingSolver(self, config, tol=tol)

    def _check_deltas(self, deltas: np.ndarray) -> np.ndarray:
        d = np.asarray(deltas, dtype=np.float64)
        if d.ndim == 3 and d.shape[1:] == (N_LANDMARKS, 2):
            d = d.reshape(d.shape[0], SHAPE_DIM)
        if d.ndim != 2 or d.shape[1] != SHAPE_DIM:
            raise ParameterError(f"shape deltas must be (T, 136) or (T, 68, 2), got {np.shape(deltas)}")
        bad = ~np.all(np.isfinite(d), axis=1)
        if np.any(bad):
            raise ParameterError(
                f"shape deltas hold NaN or infinite values in {int(bad.sum())} frames "
                f"(first: frame {int(np.argmax(bad))}); check the converter output"
            )
        return d


class StreamingSolver:
    """The paper's per-frame solve (eq. 13-14, by ``PaperNewton``), warm-started frame to frame.

    Made by :meth:`BlendshapeSolver.stream`. The first frame, and the first after a :meth:`reset`,
    starts from rest: ``r theta = REST_THETA`` for every weight, so b = 1.2e-4 (the clamp's edge),
    the neutral face. A clip begins in silence, so rest is where its first weights are, and most
    weights stay near 0; theta = 0 would instead start every blendshape at 0.5, far from both.
    """

    def __init__(
        self, solver: BlendshapeSolver, config: SolverConfig, *, tol: float = NEWTON_TOLERANCE
    ) -> None:
        if not (math.isfinite(tol) and tol > 0.0):
            raise ParameterError(f"the solver tolerance must be positive, got {tol}")
        self._solver = solver
        self.config = config
        self.tol = tol
        self._n_active = int(np.count_nonzero(solver.active))
        self._active_index = np.flatnonzero(solver.active)
        # K^T laid out for c = K^T d as one contiguous matrix-vector product per frame.
        self._kt = np.ascontiguousarray(solver._K.T)
        self.last_iterations = 0
        # Built once: A, its diagonal and the cached factors carry from frame to frame.
        self._newton = PaperNewton(solver._gram, beta=config.beta, r=config.r) if self._n_active else None
        self._lbfgs = (
            PaperLBFGS(solver._gram, beta=config.beta, r=config.r)
            if self._n_active and config.solver == "lbfgs"
            else None
        )
        self._theta: np.ndarray | None = None
        self._b = np.zeros(self._n_active)
        self.reset()

    @property
    def theta(self) -> np.ndarray:
        """The current theta (J_active,), the warm start of the next frame."""
        if self._theta is None:
            # The Newton solve carries the weights b = sigmoid(r theta) from frame to frame.
            assert self._newton is not None
            self._theta = self._newton.theta(self._b)
        return self._theta.copy()

    def reset(self) -> None:
        """Forget the warm start: the next frame starts from rest, as the first one did."""
        self._theta = np.full(self._n_active, REST_THETA / self.config.r)
        if self._newton is not None:
            self._b = self._newton.weights(self._theta)
        self.last_iterations = 0

    def step(self, delta: np.ndarray) -> np.ndarray:
        """Weights (J,) for one shape delta (136,) or (68, 2) in aligned-frame pixels."""
        d = np.asarray(delta, dtype=np.float64).reshape(-1)
        if d.shape != (SHAPE_DIM,):
            raise ParameterError(f"a shape delta must have 136 values, got shape {np.shape(delta)}")
        if not np.isfinite(d).all():
            raise ParameterError("the shape delta holds NaN or infinite values; check the converter output")
        return self._step_checked(d)

    def _step_checked(self, d: np.ndarray) -> np.ndarray:
        out = np.zeros(self._solver.n_blendshapes)
        newton = self._newton
        if newton is None:
            return out
        cfg = self.config
        if cfg.solver == "qp":
            out[self._solver.active] = solve_box_qp(
                self._solver._gram, (d @ self._solver._K)[None, :], beta=cfg.beta
            )[0]
            return out
        if self._lbfgs is not None:
            # The paper's L-BFGS keeps its own stopping rule (a KKT residual of 1e-3).
            self._theta, self.last_iterations = self._lbfgs.minimise(
                self.theta, self._solver._K.T @ d, float(d @ d), max_iter=cfg.max_iter, tol=KKT_TOLERANCE
            )
            out[self._solver.active] = self._lbfgs.b
            return out
        # theta = logit(b) / r is formed only when asked for (the theta property).
        self._b, self.last_iterations = newton.minimise_weights(
            self._b, self._kt.dot(d), max_iter=cfg.max_iter, tol=self.tol
        )
        self._theta = None
        out[self._active_index] = self._b
        return out
