"""The blendshape solver (eq. 12-14): gradient, recovery, shrinkage, bounds, QP, r, streaming."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize
from shared_data import require_shared

from lipsync_studio.bench.solver import clamped_box_qp
from lipsync_studio.config import SolverConfig
from lipsync_studio.core.blendshape_solver import (
    REST_THETA,
    BlendshapeSolver,
    lbfgs_minimise,
    paper_energy,
    paper_gradient,
    sigmoid_weights,
    solve_box_qp,
)
from lipsync_studio.core.key_shapes import KeyShapes, fit_similarity, key_shapes
from lipsync_studio.core.lbfgs import B_MIN, THETA_LIMIT, PaperLBFGS
from lipsync_studio.errors import ParameterError


def _grid_frames(path: Path) -> np.ndarray:
    with np.load(path) as z:
        frames = z["landmarks"].astype(np.float64)
    return frames[np.all(np.isfinite(frames), axis=(1, 2))]


@pytest.fixture(scope="module")
def ict_setup() -> tuple[KeyShapes, list[str], np.ndarray]:
    """ICT-FaceKit key shapes for GRID s1, and real shape deltas of two utterances (T, 68, 2)."""
    with np.load(require_shared("ict_facekit", "ict_facekit_expressions.npz")) as z:
        lm = z["landmarks_multipie68"].astype(np.int64)
        neutral = z["neutral"][lm].astype(np.float64)
        deltas = z["expression_deltas"][:, lm].astype(np.float64)
        names = [str(n) for n in z["expression_names"]]
    utts = require_shared("grid_s1", "utts")
    files = sorted(utts.glob("*.npz"))[:2]
    if len(files) < 2:
        pytest.fail(f"need GRID landmark files (*.npz) in {utts}; check LIPSYNC_DATA")
    first = _grid_frames(files[0])
    speaker_neutral = first[0] - first[0].mean(axis=0)
    ks = key_shapes(neutral, deltas, speaker_neutral)
    shape_deltas = [
        fit_similarity(frame, speaker_neutral).apply(frame) - speaker_neutral
        for f in files
        for frame in _grid_frames(f)
    ]
    return ks, names, np.asarray(shape_deltas)


def _well_posed_key_shapes(rng: np.random.Generator, n_b: int = 12) -> np.ndarray:
    return rng.normal(size=(136, n_b)) * rng.uniform(0.5, 5.0, size=n_b)


@pytest.mark.parametrize("r", [0.05, 0.2, 1.0])
def test_gradient_matches_finite_differences(rng: np.random.Generator, r: float) -> None:
    """The energy and gradient that lbfgs_minimise runs: eq. 12 directly, eq. 14 by differences."""
    K = _well_posed_key_shapes(rng)
    d = rng.normal(size=136) * 3.0
    gram, c, dd = K.T @ K, K.T @ d, float(d @ d)
    diag_a = np.diagonal(gram) + 10.0
    theta = rng.normal(size=(K.shape[1],)) * 3.0 / r
    energy, b, hb = paper_energy(theta, gram, c, dd, beta=10.0, r=r)
    grad, curvature, _ = paper_gradient(b, hb, c, diag_a, beta=10.0, r=r)
    np.testing.assert_allclose(b, sigmoid_weights(theta, r), rtol=1e-15)
    assert energy == pytest.approx(float(np.sum((K @ b - d) ** 2) + 10.0 * b @ b), rel=1e-12)

    def e_at(x: np.ndarray) -> float:
        return paper_energy(x, gram, c, dd, beta=10.0, r=r)[0]

    h = 1e-5 / r
    numeric = np.empty_like(theta)
    second = np.empty_like(theta)
    for j in range(theta.size):
        e = np.zeros_like(theta)
        e[j] = h
        numeric[j] = (e_at(theta + e) - e_at(theta - e)) / (2.0 * h)
        e[j] = 1e-3 / r
        second[j] = (e_at(theta + e) - 2.0 * energy + e_at(theta - e)) / e[j] ** 2
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-8 * np.abs(grad).max())
    # The L-BFGS start is the exact diagonal second derivative where that is positive-definite
    # by its form, and bounds its magnitude everywhere.
    exact_form = (1.0 - 2.0 * b) * (hb + 10.0 * b - c) >= 0.0
    assert 0 < exact_form.sum() < theta.size
    scale = np.abs(second).max()
    np.testing.assert_allclose(curvature[exact_form], second[exact_form], rtol=1e-4, atol=1e-7 * scale)
    assert np.all(curvature >= np.abs(second) * (1.0 - 1e-4) - 1e-7 * scale)


def test_kkt_residual_vanishes_only_at_the_minimiser(rng: np.random.Generator) -> None:
    K = _well_posed_key_shapes(rng)
    truth = rng.uniform(0.1, 0.9, size=K.shape[1])
    gram = K.T @ K
    c = gram @ truth
    r = 0.2
    at_truth = np.log(truth / (1.0 - truth)) / r
    for theta, expected_zero in ((at_truth, True), (at_truth + 1.0, False)):
        _, b, hb = paper_energy(theta, gram, c, float(truth @ c), beta=0.0, r=r)
        kkt = paper_gradient(b, hb, c, np.diagonal(gram).copy(), beta=0.0, r=r)[2]
        assert (kkt < 1e-3) == expected_zero


def test_stream_starts_from_rest_so_silence_needs_no_iteration(rng: np.random.Generator) -> None:
    """The first frame starts at b = 1.2e-4 (rest), not at theta = 0 (b = 0.5): a clip opening
    in silence is already solved, where theta = 0 would take many iterations to get there."""
    K = _well_posed_key_shapes(rng)
    config = SolverConfig()
    stream = BlendshapeSolver(K).stream(config)
    np.testing.assert_allclose(sigmoid_weights(stream.theta, config.r), 1.2e-4, rtol=0.03)
    assert np.all(stream.theta == REST_THETA / config.r)
    weights = stream.step(np.zeros(136))
    assert stream.last_iterations == 0 and np.all(weights < 2e-4)
    stream.step(K @ np.full(K.shape[1], 0.5))
    stream.reset()
    assert np.all(stream.theta == REST_THETA / config.r)
    gram = K.T @ K
    _, from_half = lbfgs_minimise(
        np.zeros(K.shape[1]), gram, np.zeros(K.shape[1]), 0.0, beta=config.beta, r=config.r, max_iter=500
    )
    assert from_half > 5


def test_qp_matches_bounded_least_squares(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    ks, _, deltas = ict_setup
    solver = BlendshapeSolver(ks.K)
    beta = 10.0
    got = solver.solve(deltas[::3], SolverConfig(solver="qp", beta=beta))
    stacked = np.vstack([ks.K, np.sqrt(beta) * np.eye(ks.n_blendshapes)])
    for t in range(0, got.shape[0], 5):
        rhs = np.concatenate([deltas[::3][t].reshape(-1), np.zeros(ks.n_blendshapes)])
        ref = lsq_linear(stacked, rhs, bounds=(0.0, 1.0), method="bvls", tol=1e-12).x
        np.testing.assert_allclose(got[t], ref, atol=1e-8)
    assert np.any(got == 0.0) and np.any((got > 0.0) & (got < 1.0))


def test_qp_recovers_known_weights_on_ict(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray], rng: np.random.Generator
) -> None:
    ks, _, _ = ict_setup
    truth = rng.uniform(0.05, 0.95, size=(20, ks.n_blendshapes))
    got = BlendshapeSolver(ks.K).solve(truth @ ks.K.T, SolverConfig(solver="qp", beta=0.0))
    np.testing.assert_allclose(got, truth, atol=1e-6)


def test_paper_recovers_known_weights(rng: np.random.Generator) -> None:
    K = _well_posed_key_shapes(rng)
    truth = rng.uniform(0.1, 0.9, size=(5, K.shape[1]))
    got = BlendshapeSolver(K).solve(truth @ K.T, SolverConfig(beta=1e-9, max_iter=500), tol=1e-9)
    np.testing.assert_allclose(got, truth, atol=1e-4)


def test_weights_shrink_monotonically_as_beta_grows(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    ks, _, deltas = ict_setup
    solver = BlendshapeSolver(ks.K)
    betas = [0.0, 1.0, 10.0, 100.0, 1000.0, 1e4]
    norms = np.array(
        [np.linalg.norm(solver.solve(deltas, SolverConfig(solver="qp", beta=b)), axis=1) for b in betas]
    )
    assert np.all(np.diff(norms, axis=0) <= 1e-9)
    assert norms[-1].mean() < 0.5 * norms[0].mean()


def test_converged_paper_solver_agrees_with_qp_for_any_r(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    """At full convergence r does not matter: every r reaches the box-QP minimiser."""
    ks, _, deltas = ict_setup
    solver = BlendshapeSolver(ks.K)
    frames = deltas[10:40]
    qp = solver.solve(frames, SolverConfig(solver="qp"))
    for r in (0.05, 0.2, 1.0):
        paper = solver.solve(frames, SolverConfig(solver="paper", r=r, max_iter=3000), tol=1e-7)
        np.testing.assert_allclose(paper, qp, atol=1e-2)
        assert np.mean(np.abs(paper - qp)) < 1e-3


def test_budget_not_r_is_what_changes_the_answer(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    """Under a small budget the paper's solver stops short of the QP minimiser, by the same
    amount whatever r is: the Newton method works in u = r theta, so r only moves rounding.
    (Two Newton iterations from rest; the third already lands within 0.02 on this frame.)"""
    ks, _, deltas = ict_setup
    solver = BlendshapeSolver(ks.K)
    frame = deltas[20:21]
    qp = solver.solve(frame, SolverConfig(solver="qp"))
    short = [solver.solve(frame, SolverConfig(r=r, max_iter=2)) for r in (0.05, 0.2, 1.0)]
    for weights in short:
        assert np.max(np.abs(weights - qp)) > 0.05
        np.testing.assert_allclose(weights, short[1], atol=1e-6)


def test_r_moves_no_weight_over_a_clip(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    """What the app's Advanced section says of r, over real frames at the default budget.

    Scaling r by a power of two is exact in floating point, and then the weights are identical:
    the solver is invariant to r. Any other r differs only by rounding, which can move where the
    tolerance stops a frame: less than the budget already leaves the default from the minimiser.
    """
    ks, _, deltas = ict_setup
    solver = BlendshapeSolver(ks.K)
    default = solver.solve(deltas, SolverConfig())
    for r in (0.05, 0.8, 3.2):
        np.testing.assert_array_equal(solver.solve(deltas, SolverConfig(r=r)), default)
    default_error = np.abs(default - solver.solve(deltas, SolverConfig(solver="qp")))
    for r in (0.01, 1.0, 10.0):
        gap = np.abs(solver.solve(deltas, SolverConfig(r=r)) - default)
        assert gap.mean() <= default_error.mean() and gap.max() <= default_error.max()


@pytest.mark.parametrize("method", ["qp", "paper"])
def test_no_nan_and_within_bounds_for_silent_and_extreme_input(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray], rng: np.random.Generator, method: str
) -> None:
    ks, _, deltas = ict_setup
    solver = BlendshapeSolver(ks.K)
    extreme = np.concatenate(
        [
            np.zeros((3, 136)),
            rng.normal(size=(3, 136)) * 1e6,
            -1e8 * ks.K[:, :3].T,
            1e8 * ks.K[:, :3].T,
            deltas[:10].reshape(10, 136),
        ]
    )
    weights = solver.solve(extreme, SolverConfig(solver=method))
    assert weights.shape == (extreme.shape[0], ks.n_blendshapes)
    assert np.all(np.isfinite(weights))
    assert np.all((weights >= 0.0) & (weights <= 1.0))
    assert np.all(weights[:3] < 1e-3)  # the neutral face needs no blendshape


def test_streaming_equals_batch_and_reset_restarts(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    ks, _, deltas = ict_setup
    solver = BlendshapeSolver(ks.K)
    config = SolverConfig(max_iter=8)
    batch = solver.solve(deltas[:50], config)
    stream = solver.stream(config)
    streamed = np.array([stream.step(d) for d in deltas[:50]])
    np.testing.assert_array_equal(streamed, batch)
    stream.reset()
    again = np.array([stream.step(d.reshape(-1)) for d in deltas[:5]])
    np.testing.assert_array_equal(again, batch[:5])


def test_inactive_blendshapes_stay_zero(rng: np.random.Generator) -> None:
    K = _well_posed_key_shapes(rng, n_b=6)
    K[:, 2] = 0.0
    solver = BlendshapeSolver(K)
    assert not solver.active[2] and solver.active.sum() == 5
    truth = np.full((4, 6), 0.5)
    d = truth @ K.T
    for method in ("qp", "paper"):
        weights = solver.solve(d, SolverConfig(solver=method, beta=0.0, max_iter=300), tol=1e-9)
        assert np.all(weights[:, 2] == 0.0)
        np.testing.assert_allclose(np.delete(weights, 2, axis=1), 0.5, atol=1e-4)
    masked = BlendshapeSolver(K, active=np.array([True, False, False, True, True, True]))
    assert np.all(masked.solve(d, SolverConfig(solver="qp"))[:, 1] == 0.0)


def test_box_qp_handles_bounds_exactly(rng: np.random.Generator) -> None:
    """Targets outside the box land on it: one key shape, d = 3 K gives b = 1, d = -K gives 0."""
    K = rng.normal(size=(136, 1))
    c = np.array([[3.0], [-1.0], [0.5]]) * float(K[:, 0] @ K[:, 0])
    got = solve_box_qp(K.T @ K, c, beta=0.0)
    np.testing.assert_allclose(got[:, 0], [1.0, 0.0, 0.5], atol=1e-12)


def test_bad_input_raises_parameter_error(rng: np.random.Generator) -> None:
    K = _well_posed_key_shapes(rng)
    solver = BlendshapeSolver(K)
    bad = np.zeros((3, 136))
    bad[1, 5] = np.nan
    with pytest.raises(ParameterError, match="frame 1"):
        solver.solve(bad, SolverConfig())
    with pytest.raises(ParameterError):
        solver.solve(np.zeros((3, 135)), SolverConfig())
    with pytest.raises(ParameterError):
        solver.stream(SolverConfig()).step(np.full(136, np.inf))
    with pytest.raises(ParameterError):
        BlendshapeSolver(np.zeros((135, 4)))
    with pytest.raises(ParameterError):
        BlendshapeSolver(K, active=np.ones(3, dtype=bool))


def test_restricted_solver_is_the_qp_over_the_allowed_columns(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    ks, names, deltas = ict_setup
    allowed = np.array([n.lower().startswith(("jaw", "mouth")) for n in names])
    assert 0 < allowed.sum() < len(names)
    full = BlendshapeSolver(ks.K)
    mouth = full.restricted(allowed)
    config = SolverConfig(solver="qp", beta=10.0)
    got = mouth.solve(deltas[::7], config)
    assert np.all(got[:, ~allowed] == 0.0)
    # Independently: the same QP posed over K's allowed columns alone.
    reference = BlendshapeSolver(ks.K[:, allowed], full.active[allowed]).solve(deltas[::7], config)
    np.testing.assert_allclose(got[:, allowed], reference, atol=1e-9)
    with pytest.raises(ParameterError, match="none of the allowed"):
        full.restricted(np.zeros(len(names), dtype=bool))


def _bvls_on_the_clamp_box(K: np.ndarray, frames: np.ndarray, beta: float) -> np.ndarray:
    """Eq. 12 over the box eq. 13 spans with the theta clamp, by scipy's BVLS (independent of ours)."""
    stacked = np.vstack([K, np.sqrt(beta) * np.eye(K.shape[1])])
    rhs = np.hstack([frames.reshape(len(frames), -1), np.zeros((len(frames), K.shape[1]))])
    return np.array(
        [lsq_linear(stacked, row, bounds=(B_MIN, 1.0 - B_MIN), method="bvls", tol=1e-14).x for row in rhs]
    )


def _bundled_held_out_deltas() -> tuple[BlendshapeSolver, np.ndarray]:
    """The bundled model's head solver and the true shape deltas of one utterance it was not
    trained on (GRID s1 landmarks through the model's PCA, at 100 fps)."""
    from lipsync_studio.pipeline import Pipeline

    pipeline = Pipeline.load(None, None)
    held_out = [str(n) for n in pipeline.model.meta.get("held_out", [])]
    assert held_out, "the bundled model lists no held-out utterances"
    wav = require_shared("grid_s1", "utts", f"{held_out[0]}.wav")
    pca = pipeline.truth_pca(wav, np.arange(300) / 100.0)
    assert pca is not None, f"no landmark track beside {wav}"
    shapes = pipeline.model.visual_model.inverse_transform(pca) - pipeline.neutral_shape
    assert pipeline.solver is not None
    return pipeline.solver, shapes.reshape(len(shapes), -1)


@pytest.mark.parametrize("source", ["ict", "bundled"])
def test_paper_solver_reaches_the_minimiser_of_eq_12_on_real_frames(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray], source: str
) -> None:
    """The warm-started per-frame solve, at the default budget, lands within 1e-6 of the one
    minimiser over the clamp's box, by scipy's BVLS, on every frame of real GRID speech."""
    if source == "ict":
        ks, _, deltas = ict_setup
        solver, frames = BlendshapeSolver(ks.K), deltas.reshape(len(deltas), -1)
    else:
        solver, frames = _bundled_held_out_deltas()
    config = SolverConfig()
    stream = solver.stream(config)
    got = np.array([stream.step(d) for d in frames])
    exact = clamped_box_qp(solver, frames, beta=config.beta)
    assert np.abs(got - exact).max() <= 1e-6
    every = slice(0, None, 7)
    bvls = _bvls_on_the_clamp_box(solver.key_shapes[:, solver.active], frames[every], config.beta)
    np.testing.assert_allclose(got[every][:, solver.active], bvls, atol=1e-6, rtol=0)
    np.testing.assert_allclose(exact[every][:, solver.active], bvls, atol=1e-8, rtol=0)
    # The previous default (L-BFGS stopped at a KKT residual of 1e-3) stood this far off.
    lbfgs = PaperLBFGS(solver.gram, beta=config.beta, r=config.r)
    theta = np.full(int(solver.active.sum()), REST_THETA / config.r)
    worst = 0.0
    for t, d in enumerate(frames):
        theta, _ = lbfgs.minimise(theta, solver.key_shapes[:, solver.active].T @ d, float(d @ d), max_iter=30)
        worst = max(worst, float(np.abs(lbfgs.b - exact[t, solver.active]).max()))
    assert worst > 1e-3


@pytest.mark.slow
def test_paper_solver_agrees_with_scipy_lbfgsb_on_the_sigmoid_objective(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    """scipy's L-BFGS-B on the same theta objective (eq. 12 at eq. 13, gradient of eq. 14,
    the theta clamp as bounds), run to convergence from rest (about 450 iterations; its default
    stopping rule leaves it far off), gives the same weights to 1e-6."""
    ks, _, deltas = ict_setup
    solver = BlendshapeSolver(ks.K)
    config = SolverConfig()
    K = solver.key_shapes[:, solver.active]
    gram = solver.gram
    diag_a = np.diagonal(gram) + config.beta
    limit = THETA_LIMIT / config.r
    for d in deltas.reshape(len(deltas), -1)[[140]]:
        c, dd = K.T @ d, float(d @ d)

        def energy_and_gradient(
            theta: np.ndarray, c: np.ndarray = c, dd: float = dd
        ) -> tuple[float, np.ndarray]:
            energy, b, hb = paper_energy(theta, gram, c, dd, beta=config.beta, r=config.r)
            return energy, paper_gradient(b, hb, c, diag_a, beta=config.beta, r=config.r)[0]

        result = minimize(
            energy_and_gradient,
            np.full(K.shape[1], REST_THETA / config.r),
            jac=True,
            method="L-BFGS-B",
            bounds=[(-limit, limit)] * K.shape[1],
            options={"maxiter": 20000, "maxfun": 40000, "ftol": 0.0, "gtol": 1e-14, "maxcor": 40},
        )
        ours = solver.stream(config).step(d)[solver.active]
        np.testing.assert_allclose(ours, sigmoid_weights(result.x, config.r), atol=1e-6, rtol=0)


def test_lbfgs_workspace_runs_the_documented_energy_and_gradient(rng: np.random.Generator) -> None:
    """The fused kernels of PaperLBFGS are paper_energy and paper_gradient (checked above by
    finite differences), to rounding."""
    K = _well_posed_key_shapes(rng)
    d = rng.normal(size=136) * 3.0
    gram, c, dd = K.T @ K, K.T @ d, float(d @ d)
    for r in (0.05, 0.2, 1.0):
        theta = rng.normal(size=(K.shape[1],)) * 3.0 / r
        energy, b, hb = paper_energy(theta, gram, c, dd, beta=10.0, r=r)
        grad, curvature, kkt = paper_gradient(b, hb, c, np.diagonal(gram) + 10.0, beta=10.0, r=r)
        workspace = PaperLBFGS(gram, beta=10.0, r=r)
        w_energy, w_b, w_ab = workspace.energy(theta, c, dd)
        w_grad, w_curvature, w_kkt = workspace.derivatives(w_b, w_ab, c)
        assert w_energy == pytest.approx(energy, rel=1e-13)
        np.testing.assert_allclose(w_b, b, rtol=1e-15)
        np.testing.assert_allclose(w_grad, grad, rtol=1e-12, atol=1e-14 * np.abs(grad).max())
        np.testing.assert_allclose(w_curvature, curvature, rtol=1e-12)
        assert w_kkt == pytest.approx(kkt, rel=1e-12)


def test_lbfgs_choice_runs_the_paper_lbfgs_and_stops_near_the_newton_answer(
    ict_setup: tuple[KeyShapes, list[str], np.ndarray],
) -> None:
    """solver='lbfgs' is the published L-BFGS (eq. 13-14) with its own 1e-3 stopping rule, on real
    GRID shape deltas: the same numbers as lbfgs_minimise frame by frame, streaming equal to
    batch, and near the converged 'paper' solve without being it."""
    ks, _, all_deltas = ict_setup
    deltas = all_deltas[:60].reshape(60, -1)
    solver = BlendshapeSolver(ks.K)
    lbfgs = SolverConfig(solver="lbfgs")
    batch = solver.solve(deltas, lbfgs)
    stream = solver.stream(lbfgs)
    np.testing.assert_array_equal(np.stack([stream.step(d) for d in deltas]), batch)
    theta = np.full(int(solver.active.sum()), REST_THETA / lbfgs.r)
    projection = np.ascontiguousarray(solver.key_shapes[:, solver.active]).T
    for t in range(len(deltas)):
        theta, _ = lbfgs_minimise(
            theta,
            solver.gram,
            projection @ deltas[t],
            float(deltas[t] @ deltas[t]),
            beta=lbfgs.beta,
            r=lbfgs.r,
            max_iter=lbfgs.max_iter,
        )
        np.testing.assert_allclose(batch[t, solver.active], sigmoid_weights(theta, lbfgs.r), atol=1e-12)
    gap = np.abs(batch - solver.solve(deltas, SolverConfig(solver="paper"))).max()
    assert 1e-6 < gap < 0.2, gap
