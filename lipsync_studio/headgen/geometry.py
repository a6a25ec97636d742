"""Small geometry helpers: smooth steps, smooth minimum and maximum, ellipsoid distances,
Gaussian bumps, rotations, and the one rule every choice of a vertex, row or column follows."""

from __future__ import annotations

import numpy as np

TIE = 1e-6
"""Scores (centimetres or degrees) closer than this are a tie. The mesh is mirror-symmetric, so
twins either side of the mid-line score the same but for rounding (on the skin their positions
differ by at most about 2e-12 cm), which differs from machine to machine; anything the build
tells apart differs by far more."""


def pick(candidates: np.ndarray, score: np.ndarray) -> int:
    """The candidate with the least score, ties (within ``TIE``) going to the first in order.

    Parameters
    ----------
    candidates : np.ndarray [shape=(K,), int]
        Vertex (row, column) indices in ascending order, or a boolean mask (N,) of them.
    score : np.ndarray [shape=(K,)]
        Each candidate's score; negate it to pick the greatest.

    Returns
    -------
    int
        The chosen index. Candidates are ascending, so of two mirror twins in a grid row this is
        the one on the subject's right (-x), whatever the rounding.
    """
    index = np.nonzero(candidates)[0] if candidates.dtype == bool else np.asarray(candidates)
    score = np.asarray(score, dtype=np.float64)
    if len(index) == 0 or len(index) != len(score):
        raise ValueError(f"pick needs one score per candidate, got {len(score)} for {len(index)}")
    return int(index[np.nonzero(score <= score.min() + TIE)[0][0]])


def smoothstep(e0: float | np.ndarray, e1: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum: a union of two solids with a fillet of size ``k``."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1.0 - h) + a * h - k * h * (1.0 - h)


def smax(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    return -smin(-a, -b, k)


def ellipsoid(
    p: np.ndarray, centre: tuple[float, float, float], radii: tuple[float, float, float]
) -> np.ndarray:
    """Approximate signed distance to an ellipsoid (negative inside), (...,) for p (..., 3)."""
    q = (p - np.asarray(centre)) / np.asarray(radii)
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / np.asarray(radii), axis=-1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-9)


def gauss(p: np.ndarray, centre: tuple[float, float, float], sigma: tuple[float, float, float]) -> np.ndarray:
    q = (p - np.asarray(centre)) / np.asarray(sigma)
    return np.exp(-0.5 * np.sum(q * q, axis=-1))


def rotation_x(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rotation_y(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
