"""The one vertex-normal function (core/head.py) against answers known without it."""

from __future__ import annotations

import numpy as np
import pytest

from lipsync_studio.core.head import NormalAccumulator, vertex_normals
from lipsync_studio.errors import HeadError


def _grid(nx: int, ny: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat grid of unit squares in z = 0, each split into two counter-clockwise triangles."""
    xs, ys = np.meshgrid(np.arange(float(nx)), np.arange(float(ny)))
    vertices = np.c_[xs.ravel(), ys.ravel(), np.zeros(nx * ny)]
    cells = [(r * nx + c, (r + 1) * nx + c) for r in range(ny - 1) for c in range(nx - 1)]
    tris = [(a, a + 1, b + 1) for a, b in cells] + [(a, b + 1, b) for a, b in cells]
    return vertices, np.array(tris)


def _icosahedron() -> tuple[np.ndarray, np.ndarray]:
    """The regular icosahedron on the unit sphere, faces wound outward."""
    g = (1.0 + 5.0**0.5) / 2.0
    v = np.array(
        [[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
         [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]],
        dtype=float,
    )
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    )
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def _uv_sphere(n_polar: int, n_azimuth: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A latitude-longitude sphere with a vertex at each pole, faces wound outward."""
    polar = np.linspace(0.0, np.pi, n_polar + 1)[1:-1]
    azimuth = np.linspace(0.0, 2.0 * np.pi, n_azimuth, endpoint=False)
    grid_p, grid_a = np.meshgrid(polar, azimuth, indexing="ij")
    p, a = grid_p.ravel(), grid_a.ravel()
    ring = np.c_[np.sin(p) * np.cos(a), np.sin(p) * np.sin(a), np.cos(p)]
    v = radius * np.vstack([[0.0, 0.0, 1.0], ring, [0.0, 0.0, -1.0]])
    south = len(v) - 1
    tris = []
    for j in range(n_azimuth):
        k = (j + 1) % n_azimuth
        tris.append((0, 1 + j, 1 + k))
        last = 1 + (n_polar - 2) * n_azimuth
        tris.append((south, last + k, last + j))
        for i in range(n_polar - 2):
            a0, a1 = 1 + i * n_azimuth + j, 1 + i * n_azimuth + k
            b0, b1 = a0 + n_azimuth, a1 + n_azimuth
            tris += [(a0, b0, b1), (a0, b1, a1)]
    return v, np.array(tris)


def test_a_flat_grid_points_up_z() -> None:
    vertices, tris = _grid(4, 3)
    np.testing.assert_allclose(vertex_normals(vertices, tris), np.tile([0.0, 0.0, 1.0], (12, 1)), atol=1e-6)


def test_raw_sums_weigh_each_triangle_by_twice_its_area() -> None:
    # Every triangle of the unit grid has area 1/2, so a vertex's raw z is its triangle count.
    vertices, tris = _grid(5, 4)
    raw = vertex_normals(vertices, tris, unit=False)
    count = np.bincount(tris.ravel(), minlength=len(vertices))
    np.testing.assert_allclose(raw, np.c_[np.zeros((20, 2)), count], atol=1e-12)


def test_an_octahedron_is_radial() -> None:
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    faces = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                      [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    np.testing.assert_allclose(vertex_normals(v, faces), v, atol=1e-6)


def test_an_icosahedron_is_radial() -> None:
    v, f = _icosahedron()
    np.testing.assert_allclose(vertex_normals(v, f), v, atol=1e-12)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_a_sphere_converges_to_its_analytic_normals(dtype: type) -> None:
    # Away from the poles' thin fan triangles the error is second order in the grid step:
    # halving the step quarters it.
    errors = []
    for n in (30, 60):
        v, f = _uv_sphere(n, 2 * n, radius=7.5)
        normals = vertex_normals(v.astype(dtype), f)
        assert normals.dtype == dtype
        error = np.linalg.norm(normals - v / 7.5, axis=1)
        assert error.max() < 0.02
        middle = np.abs(v[:, 2]) < 7.5 * np.cos(np.pi / 4)
        errors.append(error[middle].max())
        # Reversing the winding turns every normal inward.
        np.testing.assert_allclose(vertex_normals(v.astype(dtype), f[:, ::-1]), -normals, atol=1e-6)
    assert errors[1] < 1e-3
    assert 3.0 < errors[0] / errors[1] < 5.0


def test_it_agrees_with_a_scatter_add_of_cross_products(rng: np.random.Generator) -> None:
    # The sum written the slow, obvious way: each triangle's cross product added to its corners.
    v, f = _uv_sphere(12, 20, radius=3.0)
    v = v + rng.normal(scale=0.2, size=v.shape)
    face = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    expected = np.zeros_like(v)
    for c in range(3):
        np.add.at(expected, f[:, c], face)
    np.testing.assert_allclose(vertex_normals(v, f, unit=False), expected, rtol=1e-12, atol=1e-12)
    unit = expected / np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(vertex_normals(v, f), unit, atol=1e-12)


def test_a_deforming_mesh_reuses_one_accumulator() -> None:
    v, f = _icosahedron()
    normals = NormalAccumulator(f, len(v))
    for scale in (1.0, 2.5):
        stretched = v * np.array([scale, 1.0, 1.0])
        np.testing.assert_allclose(normals(stretched), vertex_normals(stretched, f), atol=1e-15)


def test_a_vertex_on_no_triangle_faces_the_camera() -> None:
    v, f = _icosahedron()
    v = np.vstack([v, [5.0, 5.0, 5.0]])
    normals = vertex_normals(v, f)
    np.testing.assert_array_equal(normals[-1], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)


def test_bad_triangles_name_the_fault() -> None:
    v, f = _icosahedron()
    with pytest.raises(HeadError, match=r"must lie in \[0, 12\)"):
        vertex_normals(v, f + 1)
    with pytest.raises(HeadError, match=r"\(F, 3\)"):
        vertex_normals(v, f[:, :2])
    with pytest.raises(HeadError, match=r"\(12, 3\)"):
        NormalAccumulator(f, 12)(v[:10])
