"""The projected Newton solver in theta (core/theta_newton.py): its closed-form search, the factor
cache, the weights it carries from frame to frame, and its fallback step, on known answers and on
real GRID shape deltas."""

from __future__ import annotations

import numpy as np
import pytest
from shared_data import require_shared

from lipsync_studio.bench.solver import clamped_box_qp
from lipsync_studio.config import SolverConfig
from lipsync_studio.core.blendshape_solver import REST_THETA, BlendshapeSolver, sigmoid_weights
from lipsync_studio.core.key_shapes import fit_similarity, key_shapes
from lipsync_studio.core.lbfgs import ARMIJO_C1, B_MIN, MAX_BACKTRACKS, THETA_LIMIT
from lipsync_studio.core.theta_newton import FACTOR_CACHE, PaperNewton, armijo_step


def _energy(K: np.ndarray, d: np.ndarray, b: np.ndarray, beta: float) -> float:
    """Eq. 12 evaluated directly: ||K b - d||^2 + beta ||b||^2."""
    residual = K @ b - d
    return float(residual @ residual + beta * (b @ b))


@pytest.fixture(scope="module")
def grid_frames() -> tuple[BlendshapeSolver, np.ndarray]:
    """ICT-FaceKit key shapes for GRID s1 and the real shape deltas of one utterance (T, 136)."""
    with np.load(require_shared("ict_facekit", "ict_facekit_expressions.npz")) as z:
        lm = z["landmarks_multipie68"].astype(np.int64)
        neutral = z["neutral"][lm].astype(np.float64)
        deltas = z["expression_deltas"][:, lm].astype(np.float64)
    files = sorted(require_shared("grid_s1", "utts").glob("*.npz"))
    if not files:
        pytest.fail("need GRID landmark files (*.npz) in grid_s1/utts; check LIPSYNC_DATA")
    with np.load(files[0]) as z:
        frames = z["landmarks"].astype(np.float64)
    frames = frames[np.all(np.isfinite(frames), axis=(1, 2))]
    speaker_neutral = frames[0] - frames[0].mean(axis=0)
    ks = key_shapes(neutral, deltas, speaker_neutral)
    shape_deltas = np.array([fit_similarity(f, speaker_neutral).apply(f) - speaker_neutral for f in frames])
    return BlendshapeSolver(ks.K), shape_deltas.reshape(len(shape_deltas), -1)


@pytest.mark.parametrize("overshoot", [0.5, 1.0, 3.0, 10.0, 1000.0])
def test_search_takes_the_first_halving_that_descends_enough(
    rng: np.random.Generator, overshoot: float
) -> None:
    """Along ``db = overshoot x`` the exact Newton step of the quadratic, Armijo accepts every
    step up to ``2 (1 - c1) / overshoot``: the search returns the largest power of two below
    that (capped at 1), and eq. 12 evaluated directly agrees that it is the first to descend."""
    K = rng.normal(size=(136, 10)) * rng.uniform(0.5, 5.0, size=10)
    beta = 10.0
    d = rng.normal(size=136) * 3.0
    a = K.T @ K + beta * np.eye(10)
    b = rng.uniform(0.2, 0.8, size=10)
    e = a @ b - K.T @ d
    db = -overshoot * np.linalg.solve(a, e)
    step = armijo_step(float(e @ db), float(db @ a @ db))
    largest = min(1.0, 2.0 * (1.0 - ARMIJO_C1) / overshoot)
    assert step == 2.0 ** np.floor(np.log2(largest))
    e0 = _energy(K, d, b, beta)
    trials = [0.5**k for k in range(MAX_BACKTRACKS)]
    descends = [_energy(K, d, b + s * db, beta) - e0 <= ARMIJO_C1 * 2.0 * s * float(e @ db) for s in trials]
    assert trials[descends.index(True)] == step


def test_search_gives_up_when_no_halving_descends() -> None:
    # Curvature so large against the slope that even 2^-29 of the step overshoots.
    assert armijo_step(-1e-12, 1.0) is None
    assert armijo_step(-1.0, 1.0) == 1.0


def test_separable_problem_lands_on_the_clipped_targets(rng: np.random.Generator) -> None:
    """With orthogonal key shapes eq. 12 separates: without shrinkage each weight's minimiser over
    the clamp's box is its target clipped to [B_MIN, 1 - B_MIN], whether it starts at rest, at
    0.5 or from the answer of another frame."""
    q, _ = np.linalg.qr(rng.normal(size=(136, 12)))
    K = q * rng.uniform(5.0, 70.0, size=12)
    newton = PaperNewton(K.T @ K, beta=0.0, r=0.2)
    previous = np.full(12, 0.5)
    for _ in range(4):
        target = rng.uniform(-0.6, 1.6, size=12)
        c = K.T @ (K @ target)
        expected = np.clip(target, B_MIN, 1.0 - B_MIN)
        for start in (np.full(12, B_MIN), np.full(12, 0.5), previous):
            b, iterations = newton.minimise_weights(start, c, max_iter=30)
            np.testing.assert_allclose(b, expected, atol=1e-9, rtol=0)
            assert 1 <= iterations < 30
        previous = b


def test_theta_and_weights_are_one_state(rng: np.random.Generator) -> None:
    """minimise (theta in, theta out) and minimise_weights (b in, b out) are the same iteration:
    the same weights, and theta = logit(b) / r within the clamp |r theta| <= THETA_LIMIT."""
    K = rng.normal(size=(136, 12)) * rng.uniform(0.5, 5.0, size=12)
    truth = rng.uniform(-0.3, 1.3, size=12)
    c = K.T @ (K @ truth)
    for r in (0.05, 0.2, 1.0):
        newton = PaperNewton(K.T @ K, beta=1.0, r=r)
        theta0 = rng.normal(size=12) * 20.0 / r  # some beyond the clamp
        theta, _ = newton.minimise(theta0, c, max_iter=30)
        from_theta = newton.b.copy()
        b, _ = newton.minimise_weights(newton.weights(theta0), c, max_iter=30)
        np.testing.assert_array_equal(b, from_theta)
        assert np.all(np.abs(r * theta) <= THETA_LIMIT)
        np.testing.assert_allclose(sigmoid_weights(theta, r), b, rtol=1e-12, atol=1e-15)


def test_cached_factors_give_the_weights_of_fresh_ones(
    grid_frames: tuple[BlendshapeSolver, np.ndarray],
) -> None:
    """Warm-started over real speech, a solver reusing its Cholesky factors gives the weights a
    solver with none cached gives from the same start; solving a frame again from the same
    start reuses every factor, and the cache keeps FACTOR_CACHE of them."""
    solver, frames = grid_frames
    config = SolverConfig()
    cached = PaperNewton(solver.gram, beta=config.beta, r=config.r)
    kt = solver.key_shapes[:, solver.active].T
    b = cached.weights(np.full(int(solver.active.sum()), REST_THETA / config.r))
    moved = 0
    for d in frames[:120]:
        c = kt @ d
        fresh = PaperNewton(solver.gram, beta=config.beta, r=config.r)
        expected, fresh_iterations = fresh.minimise_weights(b, c, max_iter=config.max_iter)
        got, iterations = cached.minimise_weights(b, c, max_iter=config.max_iter)
        np.testing.assert_allclose(got, expected, atol=1e-13, rtol=0)
        assert iterations == fresh_iterations
        if 2 <= iterations <= 6:
            factors = dict(cached._factors)
            again, _ = cached.minimise_weights(b, c, max_iter=config.max_iter)
            np.testing.assert_array_equal(again, got)
            assert cached._factors.keys() == factors.keys()  # every free set of the frame was cached
            moved += 1
        assert len(cached._factors) <= FACTOR_CACHE
        b = got
    assert moved > 30


def test_stream_reaches_the_minimiser_on_real_frames(
    grid_frames: tuple[BlendshapeSolver, np.ndarray],
) -> None:
    """The warm-started stream, carrying b from frame to frame, lands within 1e-6 of the exact
    minimiser over the clamp's box on every frame, and its theta is the logit of its weights."""
    solver, frames = grid_frames
    config = SolverConfig()
    stream = solver.stream(config)
    got = np.array([stream.step(d) for d in frames])
    exact = clamped_box_qp(solver, frames, beta=config.beta)
    assert np.abs(got - exact).max() <= 1e-6
    np.testing.assert_allclose(sigmoid_weights(stream.theta, config.r), got[-1, solver.active], atol=1e-15)
    stream.reset()
    assert np.all(stream.theta == REST_THETA / config.r)


def test_gradient_fallback_descends_within_the_clamp(
    grid_frames: tuple[BlendshapeSolver, np.ndarray],
) -> None:
    """The diagonally scaled gradient step of eq. 14, taken when the Newton path does not
    descend, lowers eq. 12 (evaluated directly) and keeps b within the clamp's box."""
    solver, frames = grid_frames
    config = SolverConfig()
    K = solver.key_shapes[:, solver.active]
    newton = PaperNewton(solver.gram, beta=config.beta, r=config.r)
    for d, start in zip(frames[::15], (B_MIN, 0.5, 1.0 - B_MIN, 0.01, 0.3), strict=False):
        b = np.full(K.shape[1], start)
        c = K.T @ d
        ab = newton._a @ b
        stepped = newton._gradient_step(b, ab, ab - c, 2.0 * c)
        assert stepped is not None
        new_b, new_ab = stepped
        assert _energy(K, d, new_b, config.beta) < _energy(K, d, b, config.beta)
        assert np.all((new_b >= B_MIN * (1 - 1e-9)) & (new_b <= 1.0 - B_MIN * (1 - 1e-9)))
        np.testing.assert_allclose(new_ab, newton._a @ new_b, rtol=1e-12)
