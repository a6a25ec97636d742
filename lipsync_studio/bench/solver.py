"""Speed and fidelity of the blendshape solvers (eq. 12-14), for ``lipsync bench``.

The paper's solver (eq. 13-14, the projected Newton method in theta of ``core/theta_newton.py``)
is timed against the exact box QP over the same frames, and frame by frame, in one loop, against
the two per-frame solvers it replaced or is compared with, each warm-started from its own
previous frame: the diagonally scaled L-BFGS that was the paper path before (``lbfgs_minimise``,
stopping at a KKT residual of 1e-3) and scipy's L-BFGS-B with its default stopping rule
minimising the same energy and gradient. Each is compared with the exact minimiser of the
same problem, the box QP over the clamp's box ``[B_MIN, 1 - B_MIN]`` (:func:`clamped_box_qp`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.optimize import minimize

from lipsync_studio.bench.stopwatch import best_of
from lipsync_studio.config import SolverConfig
from lipsync_studio.core.blendshape_solver import (
    REST_THETA,
    THETA_LIMIT,
    BlendshapeSolver,
    paper_energy,
    paper_gradient,
    sigmoid_weights,
    solve_box_qp,
)
from lipsync_studio.core.lbfgs import B_MIN, KKT_TOLERANCE, PaperLBFGS

SCIPY_FRAMES = 100
"""Frames solved by scipy as well (it is slow enough that a whole clip would dominate the bench)."""


def clamped_box_qp(solver: BlendshapeSolver, deltas: np.ndarray, *, beta: float) -> np.ndarray:
    """The exact minimiser of eq. 12 over ``B_MIN <= b <= 1 - B_MIN``, the box that eq. 13 with
    the theta clamp ``|r theta| <= THETA_LIMIT`` spans: what the paper's solver converges to.

    With ``b = B_MIN + w (1 - 2 B_MIN)`` the problem is a box QP in w on [0, 1], solved by
    :func:`solve_box_qp` to rounding.

    Parameters
    ----------
    solver : BlendshapeSolver
    deltas : np.ndarray [shape=(T, 136)], shape deltas
    beta : float

    Returns
    -------
    np.ndarray [shape=(T, J)]; inactive blendshapes are 0
    """
    d = np.asarray(deltas, dtype=np.float64).reshape(len(deltas), -1)
    k = solver.key_shapes[:, solver.active]
    gram = solver.gram
    span = 1.0 - 2.0 * B_MIN
    a_floor = (gram + beta * np.eye(gram.shape[0])) @ np.full(gram.shape[0], B_MIN)
    w = solve_box_qp(span * span * gram, span * (d @ k - a_floor), beta=span * span * beta)
    out = np.zeros((d.shape[0], solver.n_blendshapes))
    out[:, solver.active] = B_MIN + span * w
    return out


class LbfgsStream:
    """The paper's per-frame solve as it was before the Newton method: warm-started L-BFGS with a
    diagonal initial Hessian, stopping at a KKT residual of ``KKT_TOLERANCE`` (1e-3). It has
    ``StreamingSolver``'s ``step`` and ``reset``, so a streaming session can run it for the bench."""

    def __init__(self, solver: BlendshapeSolver, config: SolverConfig) -> None:
        self._K = solver.key_shapes[:, solver.active]
        self._lbfgs = PaperLBFGS(solver.gram, beta=config.beta, r=config.r)
        self._theta = np.full(self._K.shape[1], REST_THETA / config.r)
        self._config = config
        self._active = solver.active
        self.last_iterations = 0

    def reset(self) -> None:
        self._theta = np.full(self._K.shape[1], REST_THETA / self._config.r)
        self.last_iterations = 0

    def step(self, delta: np.ndarray) -> np.ndarray:
        self._theta, self.last_iterations = self._lbfgs.minimise(
            self._theta,
            self._K.T @ delta,
            float(delta @ delta),
            max_iter=self._config.max_iter,
            tol=KKT_TOLERANCE,
        )
        out = np.zeros(self._active.shape[0])
        out[self._active] = self._lbfgs.b
        return out


class _ScipyStream:
    """The paper's per-frame solve done by scipy's L-BFGS-B: the same energy (eq. 12 at eq. 13),
    gradient (eq. 14), theta bounds, iteration budget and warm start as ``StreamingSolver``, and
    scipy's default stopping rule (ftol 2.2e-9, gtol 1e-5)."""

    def __init__(self, solver: BlendshapeSolver, config: SolverConfig) -> None:
        self._K = solver.key_shapes[:, solver.active]
        self._gram = solver.gram
        self._diag_a = np.diagonal(self._gram) + config.beta
        self._config = config
        limit = THETA_LIMIT / config.r
        self._bounds = [(-limit, limit)] * self._K.shape[1]
        self._theta = np.full(self._K.shape[1], REST_THETA / config.r)
        self._active = solver.active

    def _energy_and_gradient(self, theta: np.ndarray, c: np.ndarray, dd: float) -> tuple[float, np.ndarray]:
        cfg = self._config
        energy, b, hb = paper_energy(theta, self._gram, c, dd, beta=cfg.beta, r=cfg.r)
        return energy, paper_gradient(b, hb, c, self._diag_a, beta=cfg.beta, r=cfg.r)[0]

    def step(self, delta: np.ndarray) -> np.ndarray:
        """Weights (J,) for one shape delta (136,), warm-started from the previous frame."""
        result = minimize(
            self._energy_and_gradient,
            self._theta,
            args=(self._K.T @ delta, float(delta @ delta)),
            jac=True,
            method="L-BFGS-B",
            bounds=self._bounds,
            options={"maxiter": self._config.max_iter},
        )
        self._theta = result.x
        out = np.zeros(self._active.shape[0])
        out[self._active] = sigmoid_weights(self._theta, self._config.r)
        return out


def _max_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max(initial=0.0))


def solver_bench(
    solver: BlendshapeSolver, deltas: np.ndarray, *, config: SolverConfig | None = None
) -> dict[str, Any]:
    """Frames per second of both solvers, the streaming per-frame time, and the paper solver
    beside the previous L-BFGS and scipy's L-BFGS-B on the same frames.

    Parameters
    ----------
    solver : BlendshapeSolver, e.g. the pipeline's
    deltas : np.ndarray [shape=(T, 136) or (T, 68, 2)], shape deltas ``s_t - s_neutral``;
        real converter output at 100 fps gives the representative figures
    config : SolverConfig or None, beta, r and max_iter (the defaults when None)

    Returns
    -------
    dict with
        ``frames``: T;
        ``solve_frames_per_s``: ``{"qp": ..., "paper": ...}``, the batch box QP and the paper's
        warm-started per-frame solve over all frames (best of 3 and of 1 runs);
        ``stream_step_ms_median``, ``stream_step_ms_p95``: one ``StreamingSolver.step``;
        ``paper_iterations_mean``: Newton iterations per frame;
        ``paper_vs_qp_mean_abs``, ``paper_vs_qp_max_abs``: weight gap to the box QP on [0, 1];
        ``paper_vs_exact_max_abs``: to the exact minimiser over the clamp's box (``clamped_box_qp``);
        ``lbfgs``: the previous paper path (L-BFGS to a KKT residual of 1e-3) on all frames, each
        frame solved by both in turn: ``lbfgs_step_ms_median``, ``paper_step_ms_median``, their
        ratio ``lbfgs_vs_paper_step_time`` (above 1 when the new one is faster),
        ``lbfgs_iterations_mean``, ``lbfgs_vs_exact_max_abs``, ``paper_vs_lbfgs_max_abs``;
        ``scipy``: on the first ``SCIPY_FRAMES`` frames, each solved by both in turn,
        ``frames``, ``paper_step_ms_median``, ``scipy_step_ms_median``,
        ``scipy_vs_paper_step_time`` (their ratio: above 1 when ours is faster), and
        ``paper_vs_qp_max_abs``, ``scipy_vs_qp_max_abs``, ``scipy_vs_exact_max_abs``,
        ``paper_vs_scipy_max_abs``, in weight units.
    """
    cfg = config or SolverConfig()
    qp_cfg = SolverConfig(beta=cfg.beta, r=cfg.r, max_iter=cfg.max_iter, solver="qp")
    paper_cfg = SolverConfig(beta=cfg.beta, r=cfg.r, max_iter=cfg.max_iter, solver="paper")
    qp = solver.solve(deltas, qp_cfg)  # also checks the deltas
    d = np.asarray(deltas, dtype=np.float64).reshape(qp.shape[0], -1)
    n = d.shape[0]
    exact = clamped_box_qp(solver, d, beta=cfg.beta)
    qp_seconds = best_of(lambda: solver.solve(d, qp_cfg), 3)
    paper_seconds = best_of(lambda: solver.solve(d, paper_cfg), 1)

    stream = solver.stream(paper_cfg)
    lbfgs_stream = LbfgsStream(solver, paper_cfg)
    scipy_stream = _ScipyStream(solver, paper_cfg)
    m = min(n, SCIPY_FRAMES)
    paper = np.zeros_like(qp)
    lbfgs = np.zeros_like(qp)
    step_ms = np.zeros(n)
    lbfgs_ms = np.zeros(n)
    lbfgs_iterations = np.zeros(n)
    scipy_ms = np.zeros(m)
    scipy_weights = np.zeros((m, qp.shape[1]))
    iterations = np.zeros(n)
    for t, frame in enumerate(d):
        start = time.perf_counter()
        paper[t] = stream.step(frame)
        step_ms[t] = 1e3 * (time.perf_counter() - start)
        iterations[t] = stream.last_iterations
        start = time.perf_counter()
        lbfgs[t] = lbfgs_stream.step(frame)
        lbfgs_ms[t] = 1e3 * (time.perf_counter() - start)
        lbfgs_iterations[t] = lbfgs_stream.last_iterations
        if t < m:
            start = time.perf_counter()
            scipy_weights[t] = scipy_stream.step(frame)
            scipy_ms[t] = 1e3 * (time.perf_counter() - start)

    gap = np.abs(paper - qp)
    paper_median = float(np.median(step_ms))
    paper_same_frames = float(np.median(step_ms[:m]))
    lbfgs_median = float(np.median(lbfgs_ms))
    return {
        "frames": n,
        "solve_frames_per_s": {
            "qp": n / max(qp_seconds, 1e-12),
            "paper": n / max(paper_seconds, 1e-12),
        },
        "stream_step_ms_median": paper_median,
        "stream_step_ms_p95": float(np.percentile(step_ms, 95)),
        "paper_iterations_mean": float(iterations.mean()),
        "paper_vs_qp_mean_abs": float(gap.mean()),
        "paper_vs_qp_max_abs": float(gap.max()),
        "paper_vs_exact_max_abs": _max_abs(paper, exact),
        "lbfgs": {
            "frames": n,
            "paper_step_ms_median": paper_median,
            "lbfgs_step_ms_median": lbfgs_median,
            "lbfgs_vs_paper_step_time": lbfgs_median / max(paper_median, 1e-12),
            "lbfgs_iterations_mean": float(lbfgs_iterations.mean()),
            "lbfgs_vs_exact_max_abs": _max_abs(lbfgs, exact),
            "paper_vs_lbfgs_max_abs": _max_abs(paper, lbfgs),
        },
        "scipy": {
            "frames": m,
            "paper_step_ms_median": paper_same_frames,
            "scipy_step_ms_median": float(np.median(scipy_ms)),
            "scipy_vs_paper_step_time": float(np.median(scipy_ms)) / max(paper_same_frames, 1e-12),
            "paper_vs_qp_max_abs": float(gap[:m].max(initial=0.0)),
            "scipy_vs_qp_max_abs": _max_abs(scipy_weights, qp[:m]),
            "scipy_vs_exact_max_abs": _max_abs(scipy_weights, exact[:m]),
            "paper_vs_scipy_max_abs": _max_abs(paper[:m], scipy_weights),
        },
    }
