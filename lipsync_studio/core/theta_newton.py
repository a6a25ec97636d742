"""The paper's per-frame problem (eq. 12-14) solved to convergence by a projected Newton method in theta.

The objective is the paper's: with u = r theta and b = sigmoid(u) (eq. 13),

    F(theta) = ||K b - d||^2 + beta ||b||^2,    |r theta_j| <= THETA_LIMIT         (eq. 12)

whose gradient is eq. 14. The clamp keeps b in ``[B_MIN, 1 - B_MIN]``; on that box E is a
strictly convex quadratic in b when beta > 0 and sigmoid is monotone, so F has one minimiser,
the one every convergent method reaches. Each iteration of :meth:`PaperNewton.minimise`:

1. stops if the KKT residual at b (the one the L-BFGS uses, ``paper_gradient``) is at most tol;
2. holds the weights that sit within epsilon of a bound with the gradient pushing outwards
   (Bertsekas 1982; epsilon shrinks with the residual), and takes the Newton step of eq. 12 in b
   over the others, ``A_FF db_F = -e_F`` with ``A = K^T K + beta I`` and ``e = A b - c``;
   held weights step to their bound;
3. carries that target back to theta through the inverse of eq. 13, ``u' = logit(b + db)``, and
   searches on F itself along the curve ``u(step) = logit(b + step db)`` from u to u' (Armijo,
   halving from the full step; the curve keeps a shortened step's weights in the proportions of
   the Newton step, which a straight line in theta does not, and that costs convergence). If
   that curve does not descend F (clipping at a bound can do that), the weights the step pushed
   past their bound are held and the step solved once more; failing that, the step is the
   diagonally scaled gradient of eq. 14.

On that curve b moves on a straight line, so F along it is a quadratic in the step, known
exactly from two numbers: ``F(u(step)) - F(u) = 2 step e^T db + step^2 db^T A db``. The search
evaluates that, in Python floats, instead of F at each trial point (no sigmoid, no product
with A, and no cancellation of ``d^T d``, so it still resolves a frame's last digits); the
iterate is carried as b (and ``A b``), and theta = logit(b) / r is formed once, at the end.

Near the minimiser the step is Newton's step on F in theta (the logit only differs at second
order), so convergence is quadratic and a warm-started frame takes a few iterations; far from it
the logit lets a weight parked near 0 reach its target in one step, where a method that is
Newton-like in theta climbs one e-fold of b per iteration. Said plainly: the step is the one the
projected Newton method for the box QP would take in b; the iterates, the search and the
descent test are on theta and F, with eq. 14's gradient. The Cholesky factors of A_FF are kept
for the last few free sets (a frame often returns to one; about one factorisation in five is
saved on speech). Everything is done in u = r theta, so r changes nothing but the theta reported.

With about 40 weights an iteration costs far more in numpy calls than in flops, so each
iteration is written in as few calls as it takes (``x.dot`` rather than ``@``, reused masks).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from lipsync_studio.core.lbfgs import ARMIJO_C1, B_MIN, MAX_BACKTRACKS, THETA_LIMIT, BoxResidual

NEWTON_TOLERANCE = 1e-10
"""Default KKT residual (weight units) at which the Newton solve stops: the weights are then within
about 1e-8 of the minimiser (the residual falls quadratically, so this costs about one iteration
more than 1e-3)."""
FACTOR_CACHE = 8
"""Cholesky factors of A_FF kept, one per free set, most recent last."""

_B_MAX = 1.0 - B_MIN
_U_EDGE = THETA_LIMIT * (1.0 - 1e-12)


def armijo_step(slope: float, curvature: float) -> float | None:
    """The first of 1, 1/2, 1/4, ... (``MAX_BACKTRACKS`` of them) at which a quadratic descends enough.

    Along a straight line in b, ``F(b + step db) - F(b) = 2 step slope + step^2 curvature`` with
    ``slope = e^T db`` and ``curvature = db^T A db``; the Armijo test asks for at most
    ``ARMIJO_C1`` times the first-order change ``2 step slope``.

    Parameters
    ----------
    slope : float, ``e^T db``, negative for a descent direction
    curvature : float, ``db^T A db``, >= 0

    Returns
    -------
    float or None, the accepted step, or None when none of them descends enough
    """
    step = 1.0
    bound = 2.0 * (1.0 - ARMIJO_C1) * -slope
    # 2 step slope + step^2 curvature <= 2 ARMIJO_C1 step slope, divided by step > 0.
    for _ in range(MAX_BACKTRACKS):
        if step * curvature <= bound:
            return step
        step *= 0.5
    return None


class PaperNewton:
    """Projected Newton minimiser of eq. 12 over theta (eq. 13) for one Gram matrix, beta and r.

    Parameters
    ----------
    gram : np.ndarray [shape=(J, J)], ``H = K^T K``
    beta : float, >= 0, the shrinkage of eq. 12
    r : float, > 0, the sigmoid slope of eq. 13
    """

    def __init__(self, gram: np.ndarray, *, beta: float, r: float) -> None:
        gram = np.asarray(gram, dtype=np.float64)
        n = gram.shape[0]
        self.n = n
        self._r = float(r)
        self._a = np.ascontiguousarray(gram + float(beta) * np.eye(n))
        self._diag_a = np.diagonal(self._a) + 1e-300
        self._residual = BoxResidual(self._diag_a)
        # A tiny ridge keeps the sub-block factorisations regular when beta = 0 and K is rank deficient.
        jitter = 1e-13 * float(np.trace(self._a)) / max(n, 1) + 1e-300
        self._a_reg = self._a + jitter * np.eye(n)
        # The clamp's box as arrays: numpy broadcasts an array operand faster than it converts a
        # Python float.
        self._b_min = np.full(n, B_MIN)
        self._b_max = np.full(n, _B_MAX)
        self._factors: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        self.b = np.zeros(n)
        """The weights of eq. 13 at the theta :meth:`minimise` returned last."""

    def _newton_step(self, held: np.ndarray, e: np.ndarray, projected: np.ndarray) -> np.ndarray:
        """``b_newton - b`` before the clamp: ``-A_FF^{-1} e_F`` on the free rows, the projected
        gradient step on the held ones. The Cholesky factor of A_FF is kept per held set."""
        key = held.tobytes()
        factors = self._factors
        step = projected.copy()
        entry = factors.pop(key, None)
        if entry is not None:
            free, factor = entry
            if free.size:
                step[free] = -lapack.dpotrs(factor, e.take(free), lower=1)[0]
        else:
            free = (~held).nonzero()[0]
            if free.size:
                # The free sub-block alone: taking it costs less than masking the whole of A,
                # and factoring and solving in one call saves a call.
                block = self._a_reg.take(free, 0).take(free, 1)
                factor, solution, info = lapack.dposv(block, e.take(free), lower=1, overwrite_a=1)
                if info != 0:  # not positive definite: cannot happen for beta > 0; use the diagonal
                    factor = np.diag(np.sqrt(np.diagonal(self._a_reg)[free]))
                    solution = lapack.dpotrs(factor, e.take(free), lower=1)[0]
                step[free] = -solution
            else:
                factor = np.zeros((0, 0))
            entry = free, factor
            if len(factors) >= FACTOR_CACHE:
                del factors[next(iter(factors))]
        factors[key] = entry
        return step

    def _gradient_step(
        self, b: np.ndarray, ab: np.ndarray, e: np.ndarray, two_c: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The diagonally scaled gradient of eq. 14 in u, the clamp's outward-pushing coordinates
        held, with an Armijo search on the clamped line: (b, A b) at the accepted point, or None."""
        u = 2.0 * np.arctanh(2.0 * b - 1.0)
        np.clip(u, -THETA_LIMIT, THETA_LIMIT, out=u)
        slope = b * (1.0 - b)
        grad_u = 2.0 * slope * e
        held_out = (np.abs(u) >= _U_EDGE) & (grad_u * u < 0.0)
        curvature = 2.0 * slope * (slope * self._diag_a + np.abs((1.0 - 2.0 * b) * e)) + 1e-300
        direction = -grad_u / curvature
        direction[held_out] = 0.0
        step = 1.0
        for _ in range(MAX_BACKTRACKS):
            trial = np.clip(u + step * direction, -THETA_LIMIT, THETA_LIMIT)
            t_b = 0.5 * (1.0 + np.tanh(0.5 * trial))
            t_ab = self._a.dot(t_b)
            # E(trial) - E(u) = (b' - b)^T (A (b' + b) - 2 c): no d^T d to cancel.
            change = float((t_b - b).dot(t_ab + ab - two_c))
            if change <= ARMIJO_C1 * float(grad_u.dot(trial - u)):
                return t_b, t_ab
            step *= 0.5
        return None

    def weights(self, theta: np.ndarray) -> np.ndarray:
        """b = sigmoid(r theta) (eq. 13) [shape=(J,)], theta [shape=(J,)] first held in the clamp."""
        u = self._r * np.asarray(theta, dtype=np.float64)
        np.maximum(u, -THETA_LIMIT, out=u)
        np.minimum(u, THETA_LIMIT, out=u)
        return 0.5 * (1.0 + np.tanh(0.5 * u))

    def theta(self, b: np.ndarray) -> np.ndarray:
        """theta = logit(b) / r, the inverse of eq. 13, for b [shape=(J,)] in the clamp's box."""
        u = 2.0 * np.arctanh(2.0 * b - 1.0)
        np.maximum(u, -THETA_LIMIT, out=u)
        np.minimum(u, THETA_LIMIT, out=u)
        return u / self._r

    def minimise(
        self, theta0: np.ndarray, projection: np.ndarray, *, max_iter: int, tol: float = NEWTON_TOLERANCE
    ) -> tuple[np.ndarray, int]:
        """Minimise eq. 12 over theta from ``theta0`` (see the module docstring): the weights'
        :meth:`minimise_weights` from ``b = sigmoid(r theta0)``, carried back to theta.

        The arguments and results are those of ``PaperLBFGS.minimise`` but for E's constant
        ``d^T d``, which the line search has no use for: it compares changes of energy.
        """
        b, iterations = self.minimise_weights(self.weights(theta0), projection, max_iter=max_iter, tol=tol)
        return self.theta(b), iterations

    def minimise_weights(
        self, b0: np.ndarray, projection: np.ndarray, *, max_iter: int, tol: float = NEWTON_TOLERANCE
    ) -> tuple[np.ndarray, int]:
        """:meth:`minimise` with the iterate given and returned as its weights b = sigmoid(r theta).

        A warm-started stream keeps b from frame to frame, and so spares the round trip through
        theta that the iteration does not need.

        Parameters
        ----------
        b0 : np.ndarray [shape=(J,)], the start, in the clamp's box ``[B_MIN, 1 - B_MIN]``
            (:meth:`weights` of a theta is)
        projection : np.ndarray [shape=(J,)], ``c = K^T d``
        max_iter : int, iteration budget
        tol : float, stop once the KKT residual of the box QP at b is at most this (weight units)

        Returns
        -------
        b : np.ndarray [shape=(J,)], also kept as :attr:`b`; ``theta = self.theta(b)``
        iterations : int
        """
        c = projection
        a, residual = self._a, self._residual
        b_min, b_max = self._b_min, self._b_max
        b = b0
        ab = a.dot(b)
        iterations = 0
        while True:
            e = ab - c
            # centred: b on the clamp's box mapped to [-1/2, 1/2]; projected: the projected
            # diagonal Newton step there, whose largest magnitude is the KKT residual.
            centred, projected, kkt = residual(b, e)
            if kkt <= tol or iterations >= max_iter:
                break
            # Held: within eps of a bound, with the gradient pushing outwards (e and centred of
            # opposite signs there).
            outward = e * centred < 0.0
            held = (np.abs(centred) >= 0.5 - min(kkt, 1e-3)) & outward
            accepted = None
            for _attempt in range(2):
                # Free weights aim at the Newton point of eq. 12 over them, held ones at their
                # bound (the projected gradient step).
                target = self._newton_step(held, e, projected)
                target += b
                clipped_target = np.maximum(target, b_min)
                np.minimum(clipped_target, b_max, out=clipped_target)
                db = clipped_target - b
                # The search path: the curve u(step) = logit(b + step db), whose tangent at u has
                # slope 2 e^T db on F; a shortened step keeps the weights in proportion, as the
                # Newton step in b has them.
                slope = float(e.dot(db))
                if slope < 0.0:
                    adb = a.dot(db)
                    step = armijo_step(slope, float(db.dot(adb)))
                    if step == 1.0:
                        accepted = clipped_target, ab + adb
                    elif step is not None:
                        trial = b + step * db
                        np.maximum(trial, B_MIN, out=trial)
                        np.minimum(trial, _B_MAX, out=trial)
                        accepted = trial, ab + step * adb
                if accepted is not None:
                    break
                # Clipping at a bound can spoil the step: hold the weights that the Newton step
                # pushed past their bound, and solve once more for the others.
                pushed = (clipped_target != target) & ~held & outward
                if not pushed.any():
                    break
                held = held | pushed
            if accepted is None:
                # Not a descent path for F (clipping at a bound can do that): the diagonally
                # scaled gradient in u.
                accepted = self._gradient_step(b, ab, e, 2.0 * c)
            iterations += 1
            if accepted is None:
                break
            b, ab = accepted
        self.b = b
        return b, iterations
