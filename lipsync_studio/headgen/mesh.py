"""Mesh assembly: a mesh grown part by part, the UV sphere the eyeballs are made from, and the
skin: the ray-cast latitude-longitude grid, with the mouth slit cut open between the corners."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from lipsync_studio.headgen.anatomy import (
    MOUTH_HALF_WIDTH,
    MOUTH_Y,
    RAY_ORIGIN,
    lower_vermilion,
    upper_vermilion,
)
from lipsync_studio.headgen.geometry import pick
from lipsync_studio.headgen.skin_solid import (
    bust_edge,
    cast_rays,
    face_parts,
    graded_samples,
    phi_density,
    project_to_surface,
    relax_onto_surface,
    row_step,
    theta_density,
)


@dataclass
class Mesh:
    """Vertices, triangles and per-triangle material, grown part by part; tags per vertex."""

    vertices: list[np.ndarray] = field(default_factory=list)
    triangles: list[np.ndarray] = field(default_factory=list)
    materials: list[np.ndarray] = field(default_factory=list)
    parts: dict[str, np.ndarray] = field(default_factory=dict)
    count: int = 0

    def add(self, name: str, verts: np.ndarray, tris: np.ndarray, material: np.ndarray | int) -> np.ndarray:
        idx = np.arange(self.count, self.count + len(verts))
        self.vertices.append(np.asarray(verts, dtype=np.float64))
        self.triangles.append(np.asarray(tris, dtype=np.int64) + self.count)
        mat = np.broadcast_to(np.asarray(material, dtype=np.int64), (len(tris),))
        self.materials.append(mat.copy())
        self.parts[name] = idx
        self.count += len(verts)
        return idx

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.concatenate(self.vertices), np.concatenate(self.triangles), np.concatenate(self.materials)


def uv_sphere(
    n_polar: int, n_azimuth: int, *, last_ring: float = np.pi
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit sphere around +z: vertices (V, 3), triangles, and each vertex's polar angle from +z.

    Rings past ``last_ring`` (radians from +z) are left out and the last one kept is closed
    straight onto the -z pole: for spheres whose back is always hidden, fewer triangles.
    """
    polar = np.linspace(0.0, np.pi, n_polar + 1)[1:-1]
    polar = polar[polar <= last_ring + 1e-9]
    az = np.linspace(0.0, 2.0 * np.pi, n_azimuth, endpoint=False)
    pp, aa = np.meshgrid(polar, az, indexing="ij")
    ring = np.stack([np.sin(pp) * np.cos(aa), np.sin(pp) * np.sin(aa), np.cos(pp)], axis=-1).reshape(-1, 3)
    verts = np.concatenate([[[0.0, 0.0, 1.0]], ring, [[0.0, 0.0, -1.0]]])
    tris = []
    rows = len(polar)
    for i in range(n_azimuth):
        j = (i + 1) % n_azimuth
        tris.append([0, 1 + i, 1 + j])
        last = 1 + (rows - 1) * n_azimuth
        tris.append([len(verts) - 1, last + j, last + i])
    for r in range(rows - 1):
        for i in range(n_azimuth):
            j = (i + 1) % n_azimuth
            a, b = 1 + r * n_azimuth + i, 1 + r * n_azimuth + j
            c, d = a + n_azimuth, b + n_azimuth
            tris.extend([[a, c, d], [a, d, b]])
    polar_all = np.arccos(np.clip(verts[:, 2], -1.0, 1.0))
    return verts, np.asarray(tris), polar_all


@dataclass
class Skin:
    """The ray-cast skin grid and what the blendshapes need to know about it."""

    vertices: np.ndarray
    triangles: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    lower_lip_side: np.ndarray
    seam_upper: np.ndarray
    seam_lower: np.ndarray
    corners: tuple[int, int]
    neck: np.ndarray
    centre_column: np.ndarray
    lip_red: np.ndarray
    """(V,) bool: the vertices on or inside the vermilion borders (the red of the lips)."""


def _kept_rows(phi: np.ndarray, seam_row: int, step: np.ndarray) -> np.ndarray:
    """Rows (bool mask) of a column that keeps rows at least ``step`` (R,) degrees apart,
    counted out from the mouth's row; the first and last rows are always kept."""
    keep = np.zeros(len(phi), dtype=bool)
    keep[[0, seam_row, len(phi) - 1]] = True
    for rows in (range(seam_row + 1, len(phi)), range(seam_row - 1, -1, -1)):
        last = phi[seam_row]
        for r in rows:
            if abs(phi[r] - last) >= step[r] - 1e-6:
                keep[r] = True
                last = phi[r]
    return keep


EDGE_ROW = 2
"""The grid row on the bust's bottom edge; the rows below it lie on the flat underside."""

BUST_ROWS_TOP = -50.0
"""Elevation (degrees) from which down the rows follow the bust's bottom edge."""

LEVEL_ROWS = {1: (-34.0, 70.0)}
"""Elevations (degrees) between which the columns of each level run (1: every column, 2: every
second one, ...); the columns of the coarsest level, ``COARSEST``, run from pole to pole."""

COARSEST = 2


LIP_KEYS = (-12.0, -6.0, 5.0, 14.0)
"""Zip keys (degrees) of the lips' band: its bottom, the lower border, the upper border and
its top; every column's rows between are keyed onto these, so the borders line up."""


def _snap_lip_borders(grid: np.ndarray, seam_row: int) -> tuple[np.ndarray, np.ndarray]:
    """In each column over the mouth move the row nearest each vermilion border onto it (in
    ``grid`` (R, C, 3), in place); return the rows (C,) on the lower and upper borders (-1 where
    a column has none)."""
    borders = np.full((2, grid.shape[1]), -1)
    for c in np.nonzero((grid[seam_row, :, 2] > 8.0) & (np.abs(grid[seam_row, :, 0]) < MOUTH_HALF_WIDTH))[0]:
        x0 = grid[seam_row, c, 0:1]
        heights = (lower_vermilion(x0)[0], upper_vermilion(x0)[0])
        for side, (height, sign) in enumerate(zip(heights, (-1.0, 1.0), strict=True)):
            target = MOUTH_Y + sign * height
            rows = np.arange(seam_row + 1, len(grid)) if sign > 0 else np.arange(seam_row)
            k = pick(rows, np.abs(grid[rows, c, 1] - target))
            # a border nearer the slit than the next row would only make a sliver
            nearest_row = abs(grid[seam_row + int(sign), c, 1] - MOUTH_Y)
            if height > 0.5 * nearest_row and abs(k - seam_row) < 12:
                grid[k, c, 1] = target
                borders[side, c] = k
    return borders[0], borders[1]


def _lip_keys(phi_grid: np.ndarray, seam_row: int, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Zip keys (R, C): the rows' elevations, except in the lips' band (``LIP_KEYS``), where each
    column's rows are keyed piecewise linearly so that every border row has the same key. A
    column without a border keys its slit row just below the other's lower border and its
    next row just above the upper one, so the red ends in a fan at its slit vertex."""
    bottom, k_lo, k_up, top = LIP_KEYS
    gap = 0.01
    keys = phi_grid.copy()
    for c in range(phi_grid.shape[1]):
        col = phi_grid[:, c]
        band = (col >= bottom) & (col <= top)
        if lower[c] >= 0:
            knots_p, knots_k = [bottom, col[lower[c]], 0.0], [bottom, k_lo, 0.0]
        else:
            knots_p, knots_k = [bottom, -1e-6, 0.0], [bottom, k_lo - 2.0 * gap, k_lo - gap]
        if upper[c] >= 0:
            knots_p, knots_k = knots_p + [col[upper[c]], top], knots_k + [k_up, top]
        else:
            knots_p, knots_k = knots_p + [1e-6, top], knots_k + [k_up + gap, top]
        keys[band, c] = np.interp(col[band], knots_p, knots_k)
    return keys


def _column_levels(theta: np.ndarray) -> np.ndarray:
    """Each column's level: the largest power of two (up to ``COARSEST``) that divides its
    count from the mid-line; the sparse columns at the sides and back are all coarsest."""
    k = np.arange(len(theta)) - pick(np.arange(len(theta)), np.abs(theta))
    level = np.ones(len(theta), dtype=np.int64)
    step = 2
    while step <= COARSEST:
        level[k % step == 0] = step
        step *= 2
    return np.where(np.abs(theta) > 56.0, COARSEST, level)


def _zip(
    left: np.ndarray, right: np.ndarray, key_l: np.ndarray, key_r: np.ndarray, *, left_first: bool
) -> list[tuple[int, int, int]]:
    """Triangulate the strip between two columns of vertices, each ordered by ``key`` from
    bottom to top, advancing on whichever side comes next, so no vertex is left hanging on an
    edge (no T-junction) even where the two columns keep different rows. Triangles (L, R, next)
    wind as the grid's quads do; ``left_first`` breaks ties, which picks the quads' diagonal."""
    i = j = 0
    tris = []
    while i < len(left) - 1 or j < len(right) - 1:
        if j == len(right) - 1:
            step_left = True
        elif i == len(left) - 1:
            step_left = False
        else:
            a, b = key_l[i + 1], key_r[j + 1]
            step_left = a < b or (a == b and left_first)
        if step_left:
            tris.append((int(left[i]), int(right[j]), int(left[i + 1])))
            i += 1
        else:
            tris.append((int(left[i]), int(right[j]), int(right[j + 1])))
            j += 1
    return tris


def _grid_triangles(
    *,
    kept: np.ndarray,
    index: np.ndarray,
    keys: np.ndarray,
    theta: np.ndarray,
    level: np.ndarray,
    bounds: dict[int, tuple[int, int]],
    below_slit: Callable[[tuple[int, ...]], bool],
    lower_copy: dict[int, int],
    poles: tuple[int, int],
) -> list[tuple[int, ...]]:
    """The skin grid's triangles: the strips between neighbouring columns of each level (the
    kept rows (R, C) of ``kept``, vertex ``index`` (R, C), ordered by ``keys`` (R, C)), one
    triangle across each column that stops at its level's ``bounds``, and the fans round the
    poles. Triangles ``below_slit`` take the lower lip's copies of the slit's vertices."""
    n_rows, n_cols = kept.shape
    rows = np.arange(n_rows)
    bottom_pole, top_pole = poles

    def vid(row: int, col: int) -> int:
        return int(index[row, col % n_cols])

    tris: list[tuple[int, ...]] = []
    for k in sorted(bounds):
        ring = [int(c) for c in np.nonzero(level >= k)[0]]
        f = k // 2 if k > 1 else None
        spans = [bounds[k]] if f is None else [(bounds[k][0], bounds[f][0]), (bounds[f][1], bounds[k][1])]
        for i, col in enumerate(ring):
            nxt = ring[(i + 1) % len(ring)]
            for lo, hi in spans:
                rows_l = np.nonzero(kept[:, col] & (rows >= lo) & (rows <= hi))[0]
                rows_r = np.nonzero(kept[:, nxt] & (rows >= lo) & (rows <= hi))[0]
                # mirror the diagonals across the mid-sagittal plane so the mesh, and every
                # field computed on it, is left-right symmetric
                strip = _zip(
                    index[rows_l, col],
                    index[rows_r, nxt],
                    keys[rows_l, col],
                    keys[rows_r, nxt],
                    left_first=theta[col] < 0.0,
                )
                # triangles just below the slit use the lower lip's copies of its vertices
                tris.extend(
                    tuple(lower_copy.get(v, v) for v in tri) if below_slit(tri) else tri for tri in strip
                )
            if f is not None:
                for m in range(col + 1, nxt):
                    if level[m] == f:
                        lo, hi = bounds[f]
                        tris.append((vid(lo, col), vid(lo, nxt), vid(lo, m)))
                        tris.append((vid(hi, col), vid(hi, m), vid(hi, nxt)))
        if k == COARSEST:
            for i, col in enumerate(ring):
                nxt = ring[(i + 1) % len(ring)]
                tris.append((bottom_pole, vid(0, nxt), vid(0, col)))
                tris.append((top_pole, vid(n_rows - 1, col), vid(n_rows - 1, nxt)))
    return tris


def build_skin() -> Skin:
    # Mirror-symmetric columns with one on the mid-sagittal plane, and a row exactly at the ray
    # origin's height for the mouth slit, so left and right shapes are exact mirror images.
    half = graded_samples(0.0, 180.0, theta_density, 86)
    theta = np.concatenate([-half[::-1][:-1], half[:-1]])
    phi = np.concatenate(
        [graded_samples(-86.0, 0.0, phi_density, 46), graded_samples(0.0, 86.0, phi_density, 64)[1:]]
    )
    n_rows, n_cols = len(phi), len(theta)
    seam_row = pick(np.arange(n_rows), np.abs(phi))
    # Below the chest the rows follow the bust's bottom edge: in every column one row lies on
    # the edge, the rows above it are spread evenly up to the first row at BUST_ROWS_TOP and
    # those below over the flat underside, so the edge is a clean line of the mesh.
    edge = bust_edge(theta, RAY_ORIGIN)
    edge_phi = np.degrees(np.arctan2(edge[:, 1] - RAY_ORIGIN[1], np.hypot(edge[:, 0], edge[:, 2])))
    top = int(np.searchsorted(phi, BUST_ROWS_TOP))
    phi_grid = np.repeat(phi[:, None], n_cols, axis=1)
    phi_grid[:EDGE_ROW] = np.linspace(-90.0, edge_phi, EDGE_ROW + 1)[1:]
    phi_grid[EDGE_ROW:top] = np.linspace(edge_phi, phi[top], top - EDGE_ROW + 1)[:-1]
    tt, pp = np.radians(np.broadcast_to(theta, phi_grid.shape)), np.radians(phi_grid)
    dirs = np.stack([np.cos(pp) * np.sin(tt), np.sin(pp), np.cos(pp) * np.cos(tt)], axis=-1).reshape(-1, 3)
    pole_dirs = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    all_dirs = np.concatenate([dirs, pole_dirs])
    hits = RAY_ORIGIN + all_dirs * cast_rays(RAY_ORIGIN, all_dirs)[:, None]
    grid = hits[:-2].reshape(n_rows, n_cols, 3)
    grid[EDGE_ROW] = edge
    lower_border, upper_border = _snap_lip_borders(grid, seam_row)
    steps = [row_step(float(t), phi, grid[:, c]) for c, t in enumerate(theta)]
    kept = np.stack([_kept_rows(phi, seam_row, step) for step in steps], axis=1)
    kept[:top] = True
    # Column levels: over the neck and chest and over the crown, where the front's columns
    # crowd together, only every second one goes on, each thinning closed by one triangle
    # across the dropped column, so there are no T-junctions.
    level = _column_levels(theta)
    bounds = {
        k: (pick(np.arange(n_rows), np.abs(phi - lo)), pick(np.arange(n_rows), np.abs(phi - hi)))
        for k, (lo, hi) in LEVEL_ROWS.items()
    }
    bounds[COARSEST] = (0, n_rows - 1)
    for k in LEVEL_ROWS:
        kept[list(bounds[k]), :] = True
    for k in LEVEL_ROWS:
        lo, hi = bounds[k]
        kept[:lo, level == k] = False
        kept[hi + 1 :, level == k] = False
    rows_k, cols_k = np.nonzero(kept)
    n_grid = len(rows_k)
    index = np.full((n_rows, n_cols), -1)
    index[rows_k, cols_k] = np.arange(n_grid)
    verts = np.concatenate([grid[rows_k, cols_k], hits[-2:]])

    def vid(row: int, col: int) -> int:
        return int(index[row, col % n_cols])

    # Mouth corners: the columns whose surface point lies nearest the mouth's half width.
    seam_x = verts[[vid(seam_row, c) for c in range(n_cols)], 0]
    front = np.abs(theta) < 60.0
    left, right = front & (theta > 0), front & (theta < 0)
    col_l = pick(left, np.abs(seam_x[left] - MOUTH_HALF_WIDTH))
    col_r = pick(right, np.abs(seam_x[right] + MOUTH_HALF_WIDTH))
    span = [c for c in range(n_cols) if theta[col_r] < theta[c] < theta[col_l]]
    bottom_pole, top_pole = n_grid, n_grid + 1
    lower_copy = {vid(seam_row, c): n_grid + 2 + k for k, c in enumerate(span)}
    verts = np.concatenate([verts, verts[[vid(seam_row, c) for c in span]]])
    row_of = np.concatenate([rows_k, [-1, n_rows]])

    tris = _grid_triangles(
        kept=kept,
        index=index,
        keys=_lip_keys(phi_grid, seam_row, lower_border, upper_border),
        theta=theta,
        level=level,
        bounds=bounds,
        below_slit=lambda tri: max(row_of[list(tri)]) <= seam_row,
        lower_copy=lower_copy,
        poles=(bottom_pole, top_pole),
    )
    tris_arr = np.asarray(tris)
    # Faces must wind counter-clockwise seen from outside; check one against the outward ray.
    v0, v1, v2 = (verts[tris_arr[:, k]] for k in range(3))
    facing = np.einsum("ij,ij->i", np.cross(v1 - v0, v2 - v0), v0 - RAY_ORIGIN)
    if np.median(facing) < 0:
        tris_arr = tris_arr[:, ::-1]

    fixed = np.zeros(len(verts), dtype=bool)
    fixed[[vid(seam_row, c) for c in range(n_cols)]] = True
    fixed[index[EDGE_ROW, np.arange(n_cols)]] = True
    fixed[n_grid:] = True
    red = np.zeros(len(verts), dtype=bool)
    for m in np.nonzero((lower_border >= 0) | (upper_border >= 0))[0]:
        lo = int(lower_border[m]) if lower_border[m] >= 0 else seam_row
        hi = int(upper_border[m]) if upper_border[m] >= 0 else seam_row
        col = index[lo : hi + 1, m]
        red[col[col >= 0]] = True
        fixed[index[[lo, hi], m]] = True
    red[[vid(seam_row, col_l), vid(seam_row, col_r)]] = True
    red[n_grid + 2 :] = red[[vid(seam_row, c) for c in span]]
    verts = relax_onto_surface(verts, tris_arr, fixed)
    # The rows inside the red are spaced evenly between the slit and each border, so every
    # column samples the lip's profile at the same fractions and its shading runs smoothly.
    for c in range(n_cols):
        for border in (int(lower_border[c]), int(upper_border[c])):
            if border < 0:
                continue
            rows = index[min(border, seam_row) : max(border, seam_row) + 1, c]
            height = verts[vid(border, c), 1] - MOUTH_Y
            inner = rows[1:-1]
            if inner.size:
                frac = np.linspace(0.0, 1.0, len(rows))[1:-1]
                frac = frac if border > seam_row else frac[::-1]
                verts[inner, 1] = MOUTH_Y + height * frac
                verts[inner] = project_to_surface(verts[inner])
    verts[n_grid + 2 :] = verts[[vid(seam_row, c) for c in span]]
    n_all = len(verts)
    centre = pick(np.arange(n_cols), np.abs(theta))
    theta_v = np.concatenate([theta[cols_k], [0.0, 0.0], theta[span]])
    phi_v = np.concatenate([phi_grid[rows_k, cols_k], [-90.0, 90.0], np.zeros(len(span))])
    lower_side = np.zeros(n_all, dtype=bool)
    lower_side[:n_grid] = phi_v[:n_grid] < 0
    lower_side[bottom_pole] = True
    lower_side[n_grid + 2 :] = True
    parts = face_parts(verts)
    body = np.minimum(parts["neck"], parts["torso"])
    neck = body < np.minimum.reduce([parts[k] for k in ("face", "jaw", "chin", "mandible", "cranium")]) - 0.05
    return Skin(
        vertices=verts,
        triangles=tris_arr,
        theta=theta_v,
        phi=phi_v,
        lower_lip_side=lower_side,
        seam_upper=np.array([vid(seam_row, c) for c in span]),
        seam_lower=np.array([lower_copy[vid(seam_row, c)] for c in span]),
        corners=(vid(seam_row, col_r), vid(seam_row, col_l)),
        neck=neck,
        centre_column=index[kept[:, centre], centre],
        lip_red=red,
    )
