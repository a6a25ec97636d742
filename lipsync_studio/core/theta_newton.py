"""The paper's per-frame problem (eq. 12-14) solved to convergence by a projected Newton method in theta.

The objective is the paper's: with u = r theta and b = sigmoid(u) (eq. 13),

    F(theta) = ||K b - d||^2 + beta ||b||^2,    |r theta_j| <= THETA_LIMIT         (eq. 12)

whose gradient is eq. 14. The clamp keeps b in ``[B_MIN, 1 - B_MIN]``; on that box E is a
strictly convex quadratic in b when beta > 0 and sigmoid is monotone, so F has one minimiser,
the one every convergent method reaches. Each iteration of :meth:`PaperNewton.minimise`:

1. stops if the KKT residual at b (the one the L-BFGS uses, ``paper_gradient``) is at most tol;
2. holds the weights that sit within epsilon of a bound with the gradient pushing outwards
   (Bertsekas 1982; epsilon shrinks with the residual), and takes the Newton step of eq. 12 in b
   over the others, ``A_FF db_F = -e_F`` with ``A = K^T K + beta I`` and ``e = A b - K^T d``;
   held weights step to their bound;
3. carries that target back to theta through the inverse of eq. 13, ``u' = logit(b + db)``, and
   searches on F itself along the curve ``u(step) = logit(b + step db)`` from u to u' (Armijo,
   halving from the full step; the curve keeps a shortened step's weights in the proportions of
   the Newton step, which a straight line in theta does not, and that costs convergence). If
   that curve does not descend F (clipping at a bound can do that), the weights the step pushed
   past their bound are held and the step solved once more; failing that, the step is the
   diagonally scaled gradient of eq. 14.
   The energy changes are computed as ``(b' - b)^T (A (b' + b) - 2 c)``, free of the
   cancellation of ``d^T d``, so the search still resolves a frame's last digits.

Near the minimiser the step is Newton's step on F in theta (the logit only differs at second
order), so convergence is quadratic and a warm-started frame takes a few iterations; far from it
the logit lets a weight parked near 0 reach its target in one step, where a method that is
Newton-like in theta climbs one e-fold of b per iteration. Said plainly: the step is the one the
projected Newton method for the box QP would take in b; the iterates, the search and the
descent test are on theta and F, with eq. 14's gradient. The Cholesky factors of A_FF are kept
for the last few free sets (a frame often returns to one; about one factorisation in five is
saved on speech). Everything is done in u = r theta, so r changes nothing but the theta reported.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

from lipsync_studio.core.lbfgs import ARMIJO_C1, B_MIN, MAX_BACKTRACKS, THETA_LIMIT

NEWTON_TOLERANCE = 1e-10
"""Default KKT residual (weight units) at which the Newton solve stops: the weights are then within
about 1e-8 of the minimiser (the residual falls quadratically, so this costs about one iteration
more than 1e-3)."""
FACTOR_CACHE = 8
"""Cholesky factors of A_FF kept, one per free set, most recent first."""

_BOX_SCALE = 1.0 / (1.0 - 2.0 * B_MIN)
_U_EDGE = THETA_LIMIT * (1.0 - 1e-12)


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
        # A tiny ridge keeps the sub-block factorisations regular when beta = 0 and K is rank deficient.
        jitter = 1e-13 * float(np.trace(self._a)) / max(n, 1) + 1e-300
        self._a_reg = self._a + jitter * np.eye(n)
        self._factors: list[tuple[bytes, np.ndarray]] = []
        self.b = np.zeros(n)
        """The weights of eq. 13 at the theta :meth:`minimise` returned last."""

    def _weights(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b = 0.5 * (1.0 + np.tanh(0.5 * u))
        return b, self._a @ b

    def _factor(self, free: np.ndarray) -> np.ndarray:
        """Cholesky factor of A with the held rows and columns replaced by the identity."""
        key = free.tobytes()
        for k, (cached_key, factor) in enumerate(self._factors):
            if cached_key == key:
                if k:
                    self._factors.insert(0, self._factors.pop(k))
                return factor
        block = self._a_reg * np.multiply.outer(free, free)
        block[np.diag_indices(self.n)] += ~free
        factor, info = lapack.dpotrf(block, lower=1)
        if info != 0:  # not positive definite: cannot happen for beta > 0; use the diagonal
            factor = np.diag(np.sqrt(np.diagonal(block)))
        self._factors.insert(0, (key, factor))
        del self._factors[FACTOR_CACHE:]
        return factor

    def _newton_arc(
        self, held: np.ndarray, b: np.ndarray, e: np.ndarray, projected: np.ndarray, twice_b: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``2 (b_newton - b)`` and which weights the clamp's box clipped, for a held set.

        Free weights aim at the Newton point of eq. 12 over them, held ones at their bound (the
        projected gradient step, which is zero on held rows of the Newton solve)."""
        free = ~held
        newton, _ = lapack.dpotrs(self._factor(free), -e * free, lower=1)
        newton += (b - B_MIN) + projected * held
        # newton is now the target minus B_MIN; keep it inside the clamp's box.
        clipped = (newton < 0.0) | (newton > 1.0 - 2.0 * B_MIN)
        np.maximum(newton, 0.0, out=newton)
        np.minimum(newton, 1.0 - 2.0 * B_MIN, out=newton)
        # u = logit(b) = 2 artanh(2 b - 1), with 2 b - 1 = 2 (b - B_MIN) - (1 - 2 B_MIN).
        newton *= 2.0
        newton -= 1.0 - 2.0 * B_MIN
        newton -= twice_b
        return newton, clipped

    def _search(
        self,
        u: np.ndarray,
        b: np.ndarray,
        ab: np.ndarray,
        two_c: np.ndarray,
        grad_u: np.ndarray,
        origin: np.ndarray,
        vector: np.ndarray,
        tangent: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Armijo backtracking from the full step: (u, b, A b) at the accepted point, or None.

        With ``tangent`` (the slope of F at u along the path) the path is the arc
        ``u(step) = 2 artanh(origin + step vector)`` and the sufficient decrease is ``ARMIJO_C1
        step tangent``; without, it is the clamped line ``u + step vector`` (origin = u) and the
        decrease is measured on the chord ``grad_u^T (trial - u)``."""
        step = 1.0
        for _ in range(MAX_BACKTRACKS):
            trial = origin + step * vector
            if tangent is not None:
                trial = 2.0 * np.arctanh(trial)
            else:
                np.maximum(trial, -THETA_LIMIT, out=trial)
                np.minimum(trial, THETA_LIMIT, out=trial)
            t_b, t_ab = self._weights(trial)
            # E(trial) - E(u) = (b' - b)^T (A (b' + b) - 2 c): no d^T d to cancel, so the test
            # still resolves the last digits of a converging frame.
            change = float((t_b - b) @ (t_ab + ab - two_c))
            predicted = step * tangent if tangent is not None else float(grad_u @ (trial - u))
            if change <= ARMIJO_C1 * predicted:
                return trial, t_b, t_ab
            step *= 0.5
        return None

    def minimise(
        self,
        theta0: np.ndarray,
        projection: np.ndarray,
        delta_energy: float,
        *,
        max_iter: int,
        tol: float = NEWTON_TOLERANCE,
    ) -> tuple[np.ndarray, int]:
        """Minimise eq. 12 over theta from ``theta0`` (see the module docstring).

        Parameters
        ----------
        theta0 : np.ndarray [shape=(J,)], the start (the previous frame's theta)
        projection : np.ndarray [shape=(J,)], ``c = K^T d``
        delta_energy : float, ``d^T d``: it only shifts E, and the line search compares
            energy changes, so it is not used (the argument matches ``PaperLBFGS.minimise``)
        max_iter : int, iteration budget
        tol : float, stop once the KKT residual of the box QP at b is at most this (weight units)

        Returns
        -------
        theta : np.ndarray [shape=(J,)], a new array; :attr:`b` holds its weights
        iterations : int
        """
        c = projection
        limit = THETA_LIMIT
        u = np.minimum(np.maximum(self._r * np.asarray(theta0, dtype=np.float64), -limit), limit)
        b, ab = self._weights(u)
        two_c = 2.0 * c
        diag_a = self._diag_a
        iterations = 0
        while iterations < max_iter:
            e = ab - c
            centred = (b - B_MIN) * _BOX_SCALE - 0.5  # b on the clamp's box, mapped to [-1/2, 1/2]
            gradient_step = e / diag_a
            projected = centred - gradient_step
            np.maximum(projected, -0.5, out=projected)
            np.minimum(projected, 0.5, out=projected)
            projected -= centred
            kkt = float(np.abs(projected).max())
            if kkt <= tol:
                break
            # Held: within eps of a bound, with the gradient pushing outwards (e and centred of
            # opposite signs there).
            held = (np.abs(centred) >= 0.5 - min(kkt, 1e-3)) & (e * centred < 0.0)
            twice_b = 2.0 * b - 1.0
            slope = b * (1.0 - b)
            grad_u = 2.0 * slope * e
            trial = None
            for _attempt in range(2):
                arc, clipped = self._newton_arc(held, b, e, projected, twice_b)
                # The search path: the curve u(step) = logit(b + step (b_newton - b)), whose
                # tangent at u has slope 2 e^T (b_newton - b) on F; a shortened step keeps the
                # weights in proportion, as the Newton step in b has them.
                tangent = float(e @ arc)
                if tangent < 0.0:
                    trial = self._search(u, b, ab, two_c, grad_u, twice_b, arc, tangent)
                # Clipping at a bound can spoil the step: hold the weights that the Newton step
                # pushed past their bound, and solve once more for the others.
                pushed = clipped & ~held & (e * centred < 0.0)
                if trial is not None or not pushed.any():
                    break
                held = held | pushed
            if trial is None:
                # Not a descent path for F (clipping at a bound can do that): the diagonally
                # scaled gradient in u, with the clamp's outward-pushing coordinates held.
                held_out = (np.abs(u) >= _U_EDGE) & (grad_u * u < 0.0)
                curvature = 2.0 * slope * (slope * diag_a + np.abs((1.0 - 2.0 * b) * e)) + 1e-300
                direction = -grad_u / curvature
                direction[held_out] = 0.0
                trial = self._search(u, b, ab, two_c, grad_u, u, direction)
            iterations += 1
            if trial is None:
                break
            u, b, ab = trial
        self.b = b
        return u / self._r, iterations
