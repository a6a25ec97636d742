"""The paper's per-frame solve (eq. 12-14) as a small-dimension L-BFGS on preallocated arrays.

One :class:`PaperLBFGS` holds everything that does not change from frame to frame (``A = H +
beta I`` and its diagonal, r, the theta clamp) and the workspace of the iteration. It minimises

    E(theta) = ||K b - d||^2 + beta ||b||^2,   b = sigmoid(r theta)              (eq. 12, 13)

with the gradient of eq. 14, by L-BFGS (the two-loop recursion) with a diagonal initial inverse
Hessian, an Armijo backtracking search from the full step, and theta held in
``|r theta| <= THETA_LIMIT``; :meth:`PaperLBFGS.minimise` says why and when it stops.
:func:`lipsync_studio.core.blendshape_solver.lbfgs_minimise` is the one-call form for a frame.
With ~40 unknowns a numpy call costs far more than its flops, so the arithmetic is laid out for
few calls:

* energy, gradient, diagonal curvature and KKT residual share their intermediates (``A b`` is
  formed once per trial point and ``e = A b - c`` reuses it);
* the two-loop recursion is done in compact form: ``S q``, ``Y r`` and the products
  ``s_i^T y_j`` (kept as pairs arrive) turn its two sequential loops over the m pairs into a
  few matrix-vector products and a handful of scalar recurrences in Python floats. It gives the
  same direction as the loops up to rounding.
"""

from __future__ import annotations

import math

import numpy as np

THETA_LIMIT = 9.0
"""Bound on ``|r theta|``: b stays within 1.3e-4 of the box, so G = r b (1 - b) never vanishes
and a weight parked on a bound climbs back within a few iterations (about one e-fold of b per
iteration near saturation) instead of staying trapped."""

B_MIN = 0.5 * (1.0 - math.tanh(0.5 * THETA_LIMIT))
"""The weight at ``r theta = -THETA_LIMIT`` (1.2e-4): the clamp's edge in b."""
LBFGS_MEMORY = 6
KKT_TOLERANCE = 1e-3
"""The paper's solver stops once no weight would move by more than this under a diagonal Newton
step of the box QP (the scaled KKT residual in b): invisible on a face."""
ARMIJO_C1 = 1e-4
MAX_BACKTRACKS = 30

_BOX_SCALE = 1.0 / (1.0 - 2.0 * B_MIN)


class BoxResidual:
    """The scaled KKT residual of the box QP at b, on which both per-frame solvers stop.

    With b on the clamp's box mapped to [-1/2, 1/2] (``centred``) and ``e = A b - c`` (half the
    gradient of eq. 12 in b), the projected diagonal Newton step is ``clip(centred - e / A_jj,
    -1/2, 1/2) - centred``; its largest magnitude is zero only at the box-QP minimiser (the same
    quantity as :func:`~lipsync_studio.core.blendshape_solver.paper_gradient`'s ``kkt``).

    Parameters
    ----------
    diag_a : np.ndarray [shape=(J,)], the diagonal of ``A = H + beta I``, > 0
    """

    def __init__(self, diag_a: np.ndarray) -> None:
        n = diag_a.shape[0]
        self._inv_diag_a = 1.0 / diag_a
        # The constants as arrays: numpy broadcasts an array operand faster than it converts a
        # Python float, and this runs once an iteration.
        self._scale = np.full(n, _BOX_SCALE)
        self._centre = np.full(n, B_MIN * _BOX_SCALE + 0.5)
        self._half = np.full(n, 0.5)
        self._minus_half = np.full(n, -0.5)

    def __call__(self, b: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(centred, projected, kkt)`` at b [shape=(J,)] with ``e = A b - c`` [shape=(J,)]:
        two arrays [shape=(J,)] and the residual in weight units."""
        centred = b * self._scale
        centred -= self._centre
        projected = centred - e * self._inv_diag_a
        np.maximum(projected, self._minus_half, out=projected)
        np.minimum(projected, self._half, out=projected)
        projected -= centred
        return centred, projected, float(np.abs(projected).max())


class PaperLBFGS:
    """L-BFGS for eq. 12 over theta (eq. 13) for one key-shape Gram matrix, beta and r.

    Parameters
    ----------
    gram : np.ndarray [shape=(J, J)], ``H = K^T K``
    beta : float, >= 0, the shrinkage of eq. 12
    r : float, > 0, the sigmoid slope of eq. 13
    memory : int, number of (s, y) pairs kept
    """

    def __init__(self, gram: np.ndarray, *, beta: float, r: float, memory: int = LBFGS_MEMORY) -> None:
        gram = np.asarray(gram, dtype=np.float64)
        n = gram.shape[0]
        self.n = n
        self.memory = memory
        self._gram = np.ascontiguousarray(gram)
        self._beta = float(beta)
        self._r = float(r)
        self._half_r = 0.5 * self._r
        self.limit = THETA_LIMIT / self._r
        self._edge = self.limit * (1.0 - 1e-12)
        self._diag_a = np.diagonal(gram) + self._beta + 1e-300
        self._residual = BoxResidual(self._diag_a)
        self._s = np.zeros((memory, n))
        self._y = np.zeros((memory, n))
        self._rho = [0.0] * memory
        self._sy = [[0.0] * memory for _ in range(memory)]
        """``_sy[i][j] = s_i^T y_j``, kept for slot i older than slot j."""
        self._order: list[int] = []
        self.b = np.zeros(n)
        """The weights of eq. 13 at the theta :meth:`minimise` returned last."""

    def energy(
        self, theta: np.ndarray, projection: np.ndarray, delta_energy: float
    ) -> tuple[float, np.ndarray, np.ndarray]:
        """E of eq. 12 at b = sigmoid(r theta) (eq. 13), and ``A b`` (kept for :meth:`derivatives`).

        Parameters
        ----------
        theta : np.ndarray [shape=(J,)]
        projection : np.ndarray [shape=(J,)], ``c = K^T d``
        delta_energy : float, ``d^T d``

        Returns
        -------
        energy : float, ``b^T (H b + beta b) - 2 c^T b + d^T d``
        b : np.ndarray [shape=(J,)]
        ab : np.ndarray [shape=(J,)], ``A b = H b + beta b``
        """
        b = 0.5 * (1.0 + np.tanh(self._half_r * theta))
        ab = self._gram @ b + self._beta * b
        return float(b @ ab - 2.0 * (projection @ b) + delta_energy), b, ab

    def derivatives(
        self, b: np.ndarray, ab: np.ndarray, projection: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """The theta gradient of eq. 14, the positive diagonal curvature and the KKT residual at b.

        The same quantities as :func:`lipsync_studio.core.blendshape_solver.paper_gradient`:
        ``2 g e`` with ``g = r b (1 - b)`` and ``e = A b - c``; ``2 g (g A_jj + r |(1 - 2 b) e|)``;
        the :class:`BoxResidual` at b.

        Parameters
        ----------
        b, ab : np.ndarray [shape=(J,)], from :meth:`energy`
        projection : np.ndarray [shape=(J,)], ``c = K^T d``

        Returns
        -------
        gradient, curvature : np.ndarray [shape=(J,)]
        kkt : float, in weight units
        """
        e = ab - projection
        two_slope = 2.0 * (self._r * b * (1.0 - b))
        gradient = two_slope * e
        curvature = two_slope * (0.5 * two_slope * self._diag_a + self._r * np.abs((1.0 - 2.0 * b) * e))
        curvature += 1e-300
        return gradient, curvature, self._residual(b, e)[2]

    def minimise(
        self,
        theta0: np.ndarray,
        projection: np.ndarray,
        delta_energy: float,
        *,
        max_iter: int,
        tol: float = KKT_TOLERANCE,
    ) -> tuple[np.ndarray, int]:
        """Minimise eq. 12 over theta (eq. 13) from ``theta0`` by L-BFGS with the gradient of eq. 14.

        The initial inverse Hessian is diagonal: the inverse magnitude of each theta_j's own
        second derivative. The textbook scalar start ``s^T y / y^T y`` needs thousands of
        iterations here (``||K_j||^2`` spans three decades and b (1 - b) many more near
        saturation; scipy's L-BFGS-B behaves the same); the diagonal one needs tens from a cold
        start and a few from a warm one. The line search backtracks from the full step (Armijo).
        theta is kept in the box ``|r theta| <= THETA_LIMIT``; coordinates on that bound whose
        gradient pushes outwards are held for the iteration. The iteration is invariant to
        rescaling theta: r changes the iterates only by rounding.

        Parameters
        ----------
        theta0 : np.ndarray [shape=(J,)], the start (the previous frame's theta)
        projection : np.ndarray [shape=(J,)], ``c = K^T d``
        delta_energy : float, ``d^T d`` (only shifts E)
        max_iter : int, iteration budget
        tol : float, stop once the KKT residual of the box QP at b is at most this (weight units)

        Returns
        -------
        theta : np.ndarray [shape=(J,)], a new array; :attr:`b` holds its weights
        iterations : int
        """
        limit, edge = self.limit, self._edge
        theta = np.minimum(np.maximum(theta0, -limit), limit)
        energy, b, ab = self.energy(theta, projection, delta_energy)
        grad, curvature, kkt = self.derivatives(b, ab, projection)
        self._order.clear()
        iterations = 0
        while iterations < max_iter and kkt > tol:
            held = ((theta >= edge) & (grad < 0.0)) | ((theta <= -edge) & (grad > 0.0))
            free_grad = grad.copy()
            free_grad[held] = 0.0
            q = self._direction(free_grad, curvature)
            q[held] = 0.0
            if float(grad @ q) >= 0.0:
                self._order.clear()
                q = -free_grad / curvature
            step = 1.0
            accepted = False
            for _ in range(MAX_BACKTRACKS):
                trial = theta + step * q
                np.maximum(trial, -limit, out=trial)
                np.minimum(trial, limit, out=trial)
                # Only the energy decides the line search; derivatives are taken where it stops.
                t_energy, t_b, t_ab = self.energy(trial, projection, delta_energy)
                s_new = trial - theta
                if t_energy <= energy + ARMIJO_C1 * float(grad @ s_new):
                    accepted = True
                    break
                step *= 0.5
            iterations += 1
            if not accepted:
                if self._order:
                    # A stale curvature pair can spoil the direction; retry once from the diagonal.
                    self._order.clear()
                    continue
                break
            t_grad, t_curv, t_kkt = self.derivatives(t_b, t_ab, projection)
            y_new = t_grad - grad
            sy = float(s_new @ y_new)
            if sy > 1e-12 * math.sqrt(float(s_new @ s_new) * float(y_new @ y_new)):
                self._push_pair(s_new, y_new, sy)
            theta, energy, b, grad, curvature, kkt = trial, t_energy, t_b, t_grad, t_curv, t_kkt
        self.b = b
        return theta, iterations

    def _push_pair(self, s_new: np.ndarray, y_new: np.ndarray, sy: float) -> None:
        order = self._order
        slot = (
            order.pop(0)
            if len(order) == self.memory
            else next(k for k in range(self.memory) if k not in order)
        )
        self._s[slot] = s_new
        self._y[slot] = y_new
        self._rho[slot] = 1.0 / sy
        if order:
            column = (self._s @ y_new).tolist()
            for i in order:
                self._sy[i][slot] = column[i]
        order.append(slot)

    def _direction(self, free_grad: np.ndarray, curvature: np.ndarray) -> np.ndarray:
        """``-H_k free_grad`` by the two-loop recursion (initial ``H_0 = diag(1 / curvature)``),
        written as matrix-vector products over the stored pairs and scalar recurrences."""
        order = self._order
        if not order:
            return -free_grad / curvature
        rho, sy = self._rho, self._sy
        k = len(order)
        # First loop, newest to oldest: alpha_i = rho_i s_i^T (q0 - sum_{j newer} alpha_j y_j).
        s_q = (self._s @ free_grad).tolist()
        alpha = [0.0] * self.memory
        for pos in range(k - 1, -1, -1):
            i = order[pos]
            acc = -s_q[i]
            row = sy[i]
            for j in order[pos + 1 :]:
                acc -= alpha[j] * row[j]
            alpha[i] = rho[i] * acc
        r0 = (-free_grad - np.array(alpha) @ self._y) / curvature
        # Second loop, oldest to newest: beta_i = rho_i y_i^T (r0 + sum_{j older} coef_j s_j).
        y_r = (self._y @ r0).tolist()
        coef = [0.0] * self.memory
        for pos in range(k):
            i = order[pos]
            acc = y_r[i]
            for j in order[:pos]:
                acc += coef[j] * sy[j][i]
            coef[i] = alpha[i] - rho[i] * acc
        return r0 + np.array(coef) @ self._s
