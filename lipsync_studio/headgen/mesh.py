"""Mesh assembly: a mesh grown part by part, the UV sphere the eyeballs are made from, and the
skin: the ray-cast latitude-longitude grid, with the mouth slit cut open between the corners."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lipsync_studio.headgen.anatomy import MOUTH_HALF_WIDTH, RAY_ORIGIN
from lipsync_studio.headgen.skin_solid import (
    cast_rays,
    face_parts,
    graded_samples,
    phi_density,
    relax_onto_surface,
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


def uv_sphere(n_polar: int, n_azimuth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit sphere around +z: vertices (V, 3), triangles, and each vertex's polar angle from +z."""
    polar = np.linspace(0.0, np.pi, n_polar + 1)[1:-1]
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


def build_skin() -> Skin:
    # Mirror-symmetric columns with one on the mid-sagittal plane, and a row exactly at the ray
    # origin's height for the mouth slit, so left and right shapes are exact mirror images.
    half = graded_samples(0.0, 180.0, theta_density, 86)
    theta = np.concatenate([-half[::-1][:-1], half[:-1]])
    phi = np.concatenate(
        [graded_samples(-86.0, 0.0, phi_density, 46), graded_samples(0.0, 86.0, phi_density, 64)[1:]]
    )
    n_rows, n_cols = len(phi), len(theta)
    tt, pp = np.meshgrid(np.radians(theta), np.radians(phi))
    dirs = np.stack([np.cos(pp) * np.sin(tt), np.sin(pp), np.cos(pp) * np.cos(tt)], axis=-1).reshape(-1, 3)
    pole_dirs = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    all_dirs = np.concatenate([dirs, pole_dirs])
    r = cast_rays(RAY_ORIGIN, all_dirs)
    verts = RAY_ORIGIN + all_dirs * r[:, None]

    def vid(row: int, col: int) -> int:
        return row * n_cols + (col % n_cols)

    seam_row = int(np.argmin(np.abs(phi)))
    # Mouth corners: the columns whose surface point lies nearest the mouth's half width.
    seam_x = verts[[vid(seam_row, c) for c in range(n_cols)], 0]
    front = np.abs(theta) < 60.0
    col_l = int(np.argmin(np.where(front & (theta > 0), np.abs(seam_x - MOUTH_HALF_WIDTH), np.inf)))
    col_r = int(np.argmin(np.where(front & (theta < 0), np.abs(seam_x + MOUTH_HALF_WIDTH), np.inf)))
    span = [c for c in range(n_cols) if theta[col_r] < theta[c] < theta[col_l]]
    n_grid = n_rows * n_cols
    bottom_pole, top_pole = n_grid, n_grid + 1
    lower_copy = {c: n_grid + 2 + k for k, c in enumerate(span)}
    verts = np.concatenate([verts, verts[[vid(seam_row, c) for c in span]]])

    tris: list[list[int]] = []
    for row in range(n_rows - 1):
        for col in range(n_cols):
            a, b = vid(row, col), vid(row, col + 1)
            c, d = vid(row + 1, col), vid(row + 1, col + 1)
            if row + 1 == seam_row:
                # cells just below the slit use the lower lip's copies of the slit vertices
                c = lower_copy.get(col % n_cols, c)
                d = lower_copy.get((col + 1) % n_cols, d)
            # mirror the quad diagonals across the mid-sagittal plane so the mesh, and every
            # field computed on it, is left-right symmetric
            if theta[col] >= 0.0:
                tris.extend([[a, b, d], [a, d, c]])
            else:
                tris.extend([[a, b, c], [b, d, c]])
    for col in range(n_cols):
        tris.append([bottom_pole, vid(0, col + 1), vid(0, col)])
        tris.append([top_pole, vid(n_rows - 1, col), vid(n_rows - 1, col + 1)])
    tris_arr = np.asarray(tris)
    # Faces must wind counter-clockwise seen from outside; check one against the outward ray.
    v0, v1, v2 = (verts[tris_arr[:, k]] for k in range(3))
    facing = np.einsum("ij,ij->i", np.cross(v1 - v0, v2 - v0), v0 - RAY_ORIGIN)
    if np.median(facing) < 0:
        tris_arr = tris_arr[:, ::-1]

    fixed = np.zeros(len(verts), dtype=bool)
    fixed[[vid(seam_row, c) for c in range(n_cols)]] = True
    fixed[n_grid:] = True
    verts = relax_onto_surface(verts, tris_arr, fixed)
    verts[n_grid + 2 :] = verts[[vid(seam_row, c) for c in span]]
    n_all = len(verts)
    theta_v = np.concatenate([np.tile(theta, n_rows), [0.0, 0.0], theta[span]])
    phi_v = np.concatenate([np.repeat(phi, n_cols), [-90.0, 90.0], np.zeros(len(span))])
    lower_side = np.zeros(n_all, dtype=bool)
    lower_side[:n_grid] = np.repeat(phi < 0, n_cols)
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
        seam_lower=np.array([lower_copy[c] for c in span]),
        corners=(vid(seam_row, col_r), vid(seam_row, col_l)),
        neck=neck,
        centre_column=np.array([vid(row, int(np.argmin(np.abs(theta)))) for row in range(n_rows)]),
    )
