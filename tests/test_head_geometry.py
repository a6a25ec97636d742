"""The heads' geometry helpers on cases whose answer is known: spheres and polygons."""

from __future__ import annotations

import numpy as np
import pytest

from lipsync_studio.data.heads import fit_sphere, inside_polygon
from lipsync_studio.errors import HeadError


def test_fit_sphere_recovers_a_known_sphere(rng: np.random.Generator) -> None:
    centre, radius = np.array([3.0, -1.5, 8.0]), 1.6
    u = rng.normal(size=(300, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    cap = u[u[:, 2] > 0.2]  # a cap only, as an eyeball half hidden in its socket would give
    c, r = fit_sphere(centre + radius * cap)
    np.testing.assert_allclose(c, centre, atol=1e-9)
    assert r == pytest.approx(radius, abs=1e-9)


def test_fit_sphere_through_the_four_points_that_fix_it() -> None:
    # The unit sphere about (1, 2, 3) through four of its points, none three collinear.
    points = np.array([[2, 2, 3], [1, 3, 3], [1, 2, 4], [0, 2, 3]], dtype=float)
    c, r = fit_sphere(points)
    np.testing.assert_allclose(c, [1.0, 2.0, 3.0], atol=1e-12)
    assert r == pytest.approx(1.0, abs=1e-12)


def test_fit_sphere_averages_symmetric_noise(rng: np.random.Generator) -> None:
    # Points pushed in and out by the same amount in pairs: the best sphere is the true one.
    u = rng.normal(size=(200, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    points = np.vstack([5.0 * u * 1.01, 5.0 * u * 0.99])
    c, r = fit_sphere(points)
    np.testing.assert_allclose(c, 0.0, atol=1e-3)
    assert r == pytest.approx(5.0, abs=1e-3)


@pytest.mark.parametrize(
    "points",
    [
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0]], dtype=float),
        np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], dtype=float),
    ],
    ids=["coplanar", "collinear"],
)
def test_fit_sphere_refuses_points_that_fix_no_sphere(points: np.ndarray) -> None:
    with pytest.raises(HeadError, match="coplanar or collinear"):
        fit_sphere(points)


def test_fit_sphere_needs_four_points_in_three_dimensions() -> None:
    with pytest.raises(HeadError, match="at least 4 points"):
        fit_sphere(np.zeros((3, 3)))
    with pytest.raises(HeadError, match="at least 4 points"):
        fit_sphere(np.zeros((5, 2)))


def test_inside_polygon_on_a_concave_shape() -> None:
    ell = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]], dtype=float)
    points = np.array([[0.5, 0.5], [3.5, 0.5], [0.5, 2.5], [2.0, 2.0], [5.0, 0.5], [-0.1, 1.0]])
    np.testing.assert_array_equal(inside_polygon(points, ell), [True, True, True, False, False, False])


def test_inside_polygon_ignores_winding_and_the_starting_vertex() -> None:
    square = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], dtype=float)
    points = np.array([[1.0, 1.0], [0.1, 1.9], [2.5, 1.0], [1.0, -0.5], [-1.0, 1.0]])
    expected = [True, True, False, False, False]
    for polygon in (square, square[::-1], np.roll(square, 2, axis=0)):
        np.testing.assert_array_equal(inside_polygon(points, polygon), expected)


def test_inside_polygon_matches_a_circle() -> None:
    # A 400-gon inscribed in the unit circle: points well inside or outside the circle answer
    # as the circle would.
    angle = np.linspace(0.0, 2.0 * np.pi, 400, endpoint=False)
    circle = np.c_[np.cos(angle), np.sin(angle)]
    xs, ys = np.meshgrid(np.linspace(-1.5, 1.5, 41), np.linspace(-1.5, 1.5, 41))
    points = np.c_[xs.ravel(), ys.ravel()]
    radius = np.linalg.norm(points, axis=1)
    clear = np.abs(radius - 1.0) > 1e-3
    np.testing.assert_array_equal(inside_polygon(points[clear], circle), radius[clear] < 1.0)


def test_inside_polygon_of_a_star_counts_its_hole() -> None:
    # The pentagram drawn in one stroke: even-odd leaves its centre pentagon outside, its tips in.
    k = np.arange(5) * 4 * np.pi / 5 + np.pi / 2
    star = np.c_[np.cos(k), np.sin(k)]
    tip = 0.8 * np.array([np.cos(np.pi / 2), np.sin(np.pi / 2)])
    np.testing.assert_array_equal(inside_polygon(np.array([[0.0, 0.0], tip]), star), [False, True])
