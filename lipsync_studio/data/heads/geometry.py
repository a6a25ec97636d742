"""Geometry helpers for heads: a least-squares sphere and a point-in-polygon test.

Used to derive the materials ICT-FaceKit paints from textures (:mod:`.materials`): eyeball
spheres for the iris and pupil caps, the outer lip contour for the lips.
"""

from __future__ import annotations

import numpy as np

from lipsync_studio.errors import HeadError


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through ``points``.

    ``|p - c|^2 = r^2`` is linear in ``(c, r^2 - |c|^2)``: ``2 p.c + k = |p|^2``.

    Parameters
    ----------
    points : np.ndarray [shape=(P, 3)], P >= 4, not coplanar

    Returns
    -------
    centre : np.ndarray [shape=(3,), float64]
    radius : float
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 4:
        raise HeadError(f"a sphere needs at least 4 points of shape (P, 3), got {p.shape}")
    a = np.column_stack([2.0 * p, np.ones(p.shape[0])])
    solution, _, rank, _ = np.linalg.lstsq(a, (p**2).sum(axis=1), rcond=None)
    if rank < 4:
        raise HeadError(f"the {p.shape[0]} points are coplanar or collinear: no sphere fits them")
    centre = solution[:3]
    return centre, float(np.sqrt(max(solution[3] + centre @ centre, 0.0)))


def inside_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd test of points against a closed polygon.

    Parameters
    ----------
    points : np.ndarray [shape=(P, 2)]
    polygon : np.ndarray [shape=(K, 2)], vertices in order; the last joins the first

    Returns
    -------
    np.ndarray [shape=(P,), bool]
    """
    pts = np.asarray(points, dtype=np.float64)
    poly = np.asarray(polygon, dtype=np.float64)
    x, y = pts[:, 0:1], pts[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 > y) != (y1 > y)
    # only straddling edges are counted, so y1 != y0 wherever the quotient is used
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.count_nonzero(straddles & (x < x_cross), axis=1) % 2 == 1
