"""Speed and fidelity of the blendshape solvers (eq. 12-14), for ``lipsync bench``.

The paper's solver (eq. 13-14, our warm-started L-BFGS in ``lbfgs_minimise``) is timed against
the exact box QP over the same frames, and against scipy's L-BFGS-B minimising the same energy
and gradient from the same warm starts, frame by frame in one loop, so that the ratio compares
the two on the same machine at the same moment.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.optimize import minimize

from lipsync_studio.config import SolverConfig
from lipsync_studio.core.blendshape_solver import (
    REST_THETA,
    THETA_LIMIT,
    BlendshapeSolver,
    paper_energy,
    paper_gradient,
    sigmoid_weights,
)
from lipsync_studio.core.stopwatch import best_of

SCIPY_FRAMES = 100
"""Frames solved by scipy as well (it is slow enough that a whole clip would dominate the bench)."""


class _ScipyStream:
    """The paper's per-frame solve done by scipy's L-BFGS-B: the same energy (eq. 12 at eq. 13),
    gradient (eq. 14), theta bounds, iteration budget and warm start as ``StreamingSolver``."""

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


def solver_bench(
    solver: BlendshapeSolver, deltas: np.ndarray, *, config: SolverConfig | None = None
) -> dict[str, Any]:
    """Frames per second of both solvers, the streaming per-frame time, and the paper solver
    against scipy's L-BFGS-B.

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
        warm-started per-frame L-BFGS over all frames (best of 3 and of 1 runs);
        ``stream_step_ms_median``, ``stream_step_ms_p95``: one ``StreamingSolver.step``;
        ``paper_iterations_mean``: L-BFGS iterations per frame;
        ``paper_vs_qp_mean_abs``, ``paper_vs_qp_max_abs``: weight gap to the exact minimiser;
        ``scipy``: on the first ``SCIPY_FRAMES`` frames, each solved by both in turn,
        ``frames``, ``paper_step_ms_median``, ``scipy_step_ms_median``,
        ``scipy_vs_paper_step_time`` (their ratio: above 1 when ours is faster), and
        ``paper_vs_qp_max_abs``, ``scipy_vs_qp_max_abs``: how far from the exact minimiser each
        stops on those frames, in weight units.
    """
    cfg = config or SolverConfig()
    qp_cfg = SolverConfig(beta=cfg.beta, r=cfg.r, max_iter=cfg.max_iter, solver="qp")
    paper_cfg = SolverConfig(beta=cfg.beta, r=cfg.r, max_iter=cfg.max_iter, solver="paper")
    qp = solver.solve(deltas, qp_cfg)  # also checks the deltas
    d = np.asarray(deltas, dtype=np.float64).reshape(qp.shape[0], -1)
    n = d.shape[0]
    qp_seconds = best_of(lambda: solver.solve(d, qp_cfg), 3)
    paper_seconds = best_of(lambda: solver.solve(d, paper_cfg), 1)

    stream = solver.stream(paper_cfg)
    scipy_stream = _ScipyStream(solver, paper_cfg)
    m = min(n, SCIPY_FRAMES)
    paper = np.zeros_like(qp)
    step_ms = np.zeros(n)
    scipy_ms = np.zeros(m)
    scipy_weights = np.zeros((m, qp.shape[1]))
    iterations = np.zeros(n)
    for t, frame in enumerate(d):
        start = time.perf_counter()
        paper[t] = stream.step(frame)
        step_ms[t] = 1e3 * (time.perf_counter() - start)
        iterations[t] = stream.last_iterations
        if t < m:
            start = time.perf_counter()
            scipy_weights[t] = scipy_stream.step(frame)
            scipy_ms[t] = 1e3 * (time.perf_counter() - start)

    gap = np.abs(paper - qp)
    paper_same_frames = float(np.median(step_ms[:m]))
    return {
        "frames": n,
        "solve_frames_per_s": {
            "qp": n / max(qp_seconds, 1e-12),
            "paper": n / max(paper_seconds, 1e-12),
        },
        "stream_step_ms_median": float(np.median(step_ms)),
        "stream_step_ms_p95": float(np.percentile(step_ms, 95)),
        "paper_iterations_mean": float(iterations.mean()),
        "paper_vs_qp_mean_abs": float(gap.mean()),
        "paper_vs_qp_max_abs": float(gap.max()),
        "scipy": {
            "frames": m,
            "paper_step_ms_median": paper_same_frames,
            "scipy_step_ms_median": float(np.median(scipy_ms)),
            "scipy_vs_paper_step_time": float(np.median(scipy_ms)) / max(paper_same_frames, 1e-12),
            "paper_vs_qp_max_abs": float(gap[:m].max(initial=0.0)),
            "scipy_vs_qp_max_abs": float(np.abs(scipy_weights - qp[:m]).max(initial=0.0)),
        },
    }
