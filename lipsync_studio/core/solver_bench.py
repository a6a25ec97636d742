"""Speed and fidelity figures of the blendshape solvers (eq. 12-14), for ``lipsync bench``."""

from __future__ import annotations

import time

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


def _scipy_stream_ms(solver: BlendshapeSolver, deltas: np.ndarray, config: SolverConfig) -> list[float]:
    """Per-frame time of the same warm-started solve done by scipy's L-BFGS-B, for comparison."""
    K = solver.key_shapes[:, solver.active]
    gram = solver.gram
    diag_a = np.diagonal(gram) + config.beta

    def energy_and_gradient(x: np.ndarray, c: np.ndarray, dd: float) -> tuple[float, np.ndarray]:
        # The same energy and gradient (eq. 12-14) that lbfgs_minimise runs in production.
        energy, b, hb = paper_energy(x, gram, c, dd, beta=config.beta, r=config.r)
        return energy, paper_gradient(b, hb, c, diag_a, beta=config.beta, r=config.r)[0]

    limit = THETA_LIMIT / config.r
    theta = np.full(K.shape[1], REST_THETA / config.r)
    bounds = [(-limit, limit)] * K.shape[1]
    times = []
    for d in deltas:
        start = time.perf_counter()
        c = K.T @ d
        dd = float(d @ d)
        result = minimize(
            energy_and_gradient,
            theta,
            args=(c, dd),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": config.max_iter},
        )
        theta = result.x
        sigmoid_weights(theta, config.r)
        times.append(time.perf_counter() - start)
    return times


def solver_bench(
    K: np.ndarray, deltas: np.ndarray, *, config: SolverConfig | None = None
) -> dict[str, float]:
    """Frames per second of both solvers and the streaming per-frame time.

    Parameters
    ----------
    K : np.ndarray [shape=(136, J)], key shapes in aligned-frame pixels
    deltas : np.ndarray [shape=(T, 136) or (T, 68, 2)], shape deltas ``s_t - s_neutral``;
        real converter output at 100 fps gives the representative figures
    config : SolverConfig or None, the defaults when None (beta 10, r 0.2, max_iter 30)

    Returns
    -------
    dict with
        ``solve_frames_per_s_qp``: batch box QP over all frames;
        ``solve_frames_per_s_paper``: the paper's warm-started per-frame L-BFGS;
        ``stream_solve_ms_median``, ``stream_solve_ms_p95``: one ``StreamingSolver.step``;
        ``stream_solve_ms_median_scipy``: the same solve by scipy's L-BFGS-B (not used, for scale);
        ``paper_iterations_mean``: L-BFGS iterations per frame;
        ``paper_vs_qp_mean_abs``, ``paper_vs_qp_max_abs``: weight gap to the exact minimiser.
    """
    cfg = config or SolverConfig()
    solver = BlendshapeSolver(K)
    d = solver._check_deltas(deltas)
    n = d.shape[0]

    start = time.perf_counter()
    qp = solver.solve(d, SolverConfig(beta=cfg.beta, r=cfg.r, max_iter=cfg.max_iter, solver="qp"))
    qp_seconds = time.perf_counter() - start

    paper_cfg = SolverConfig(beta=cfg.beta, r=cfg.r, max_iter=cfg.max_iter, solver="paper")
    start = time.perf_counter()
    paper = solver.solve(d, paper_cfg)
    paper_seconds = time.perf_counter() - start

    stream = solver.stream(paper_cfg)
    step_times = []
    iterations = []
    for frame in d:
        t0 = time.perf_counter()
        stream.step(frame)
        step_times.append(time.perf_counter() - t0)
        iterations.append(stream.last_iterations)
    scipy_times = _scipy_stream_ms(solver, d[: min(n, 200)], paper_cfg)

    gap = np.abs(paper - qp)
    return {
        "frames": float(n),
        "solve_frames_per_s_qp": n / max(qp_seconds, 1e-12),
        "solve_frames_per_s_paper": n / max(paper_seconds, 1e-12),
        "stream_solve_ms_median": 1e3 * float(np.median(step_times)),
        "stream_solve_ms_p95": 1e3 * float(np.percentile(step_times, 95)),
        "stream_solve_ms_median_scipy": 1e3 * float(np.median(scipy_times)),
        "paper_iterations_mean": float(np.mean(iterations)),
        "paper_vs_qp_mean_abs": float(gap.mean()),
        "paper_vs_qp_max_abs": float(gap.max()),
    }
