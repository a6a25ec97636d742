"""Generate the bundled default head: our own procedural geometry, blendshapes and landmarks.

Run ``python -m lipsync_studio.data.default_head_builder -o assets/heads/default_head.npz``.

The head is built in centimetres, +y up, looking down +z, the character's left at +x:

* **Skin.** An implicit solid (smooth union of ellipsoids for cranium, face, jaw, chin, nose,
  cheekbones and brow ridge, a neck cylinder, eye sockets carved out) is ray-cast from a point
  behind the mouth along a latitude-longitude grid that is dense over the face. The mouth slit
  is the grid row at the level of the ray origin, cut open between the mouth corners so the two
  lips are separate surfaces. Lips are sculpted on top of the cast surface.
* **Eyes.** Eyeball spheres (sclera, iris and pupil as polar caps). Around each eye the skin is
  laid on a lid ellipsoid in front of the eyeball, recessed behind it inside an almond-shaped
  fissure, so the lid margins are where skin and eyeball meet.
* **Mouth.** A dark mouth bag facing inward, upper and lower rows of teeth on an arch, gums and a
  tongue. The lower teeth, lower gums, tongue and the floor of the bag follow the jaw.
* **Ears** as flattened ellipsoids with a hollow concha.

Blendshapes are smooth displacement fields with the names of section 3.2's 39-shape set in the
ARKit/ICT-FaceKit style (jawOpen, mouthSmile_L, ...). ``jawOpen`` rotates the lower face about a
hinge near the ears with a weight that is harmonic on the mesh (1 on the lower lip and chin, 0 on
the upper lip and skull), so the skin stretches smoothly round the mouth corners and the cheeks.
The 68 landmark vertices follow the iBUG 68-point layout; the paper's 2-D key shapes
(eq. 12-14) are their frontal projections.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from lipsync_studio.core.head import Head, Material
from lipsync_studio.data.heads import KIND_COLORS, MATERIAL_KINDS, save_npz_head

log = logging.getLogger(__name__)

BLENDSHAPE_NAMES: tuple[str, ...] = (
    "jawOpen",
    "jawForward",
    "jawLeft",
    "jawRight",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthLeft",
    "mouthRight",
    "mouthSmile_L",
    "mouthSmile_R",
    "mouthFrown_L",
    "mouthFrown_R",
    "mouthDimple_L",
    "mouthDimple_R",
    "mouthStretch_L",
    "mouthStretch_R",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthPress_L",
    "mouthPress_R",
    "mouthLowerDown_L",
    "mouthLowerDown_R",
    "mouthUpperUp_L",
    "mouthUpperUp_R",
    "cheekPuff",
    "cheekSquint_L",
    "cheekSquint_R",
    "noseSneer_L",
    "noseSneer_R",
    "browDown_L",
    "browDown_R",
    "browInnerUp",
    "browOuterUp_L",
    "browOuterUp_R",
    "eyeBlink_L",
    "eyeBlink_R",
)
"""The 39 blendshapes of the default head (the paper uses 39 as well, section 3.2)."""

# Anatomy of the default head (cm). The mouth slit is at height MOUTH_Y, the ray origin's height.
RAY_ORIGIN = np.array([0.0, -3.2, 0.0])
MOUTH_Y = float(RAY_ORIGIN[1])
MOUTH_HALF_WIDTH = 2.45
EYE_CENTRE_X = 3.15
EYE_CENTRE_Y = 3.45
EYE_CENTRE_Z = 8.25
EYE_RADIUS = 1.22
FISSURE_HALF_WIDTH = 1.32
FISSURE_UPPER = 0.43
FISSURE_LOWER = 0.40
JAW_HINGE = np.array([0.0, 2.4, -0.6])
JAW_OPEN_DEGREES = 16.0

MATERIALS: tuple[Material, ...] = tuple(Material(kind, kind, KIND_COLORS[kind]) for kind in MATERIAL_KINDS)
_MAT = {m.kind: i for i, m in enumerate(MATERIALS)}


# ---------------------------------------------------------------------------------------------
# small geometry helpers
# ---------------------------------------------------------------------------------------------


def _smoothstep(e0: float | np.ndarray, e1: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _smin(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """Polynomial smooth minimum: a union of two solids with a fillet of size ``k``."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1.0 - h) + a * h - k * h * (1.0 - h)


def _smax(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    return -_smin(-a, -b, k)


def _ellipsoid(
    p: np.ndarray, centre: tuple[float, float, float], radii: tuple[float, float, float]
) -> np.ndarray:
    """Approximate signed distance to an ellipsoid (negative inside), (...,) for p (..., 3)."""
    q = (p - np.asarray(centre)) / np.asarray(radii)
    k0 = np.linalg.norm(q, axis=-1)
    k1 = np.linalg.norm(q / np.asarray(radii), axis=-1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-9)


def _gauss(
    p: np.ndarray, centre: tuple[float, float, float], sigma: tuple[float, float, float]
) -> np.ndarray:
    q = (p - np.asarray(centre)) / np.asarray(sigma)
    return np.exp(-0.5 * np.sum(q * q, axis=-1))


def _rotation_x(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rotation_y(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


# ---------------------------------------------------------------------------------------------
# the implicit skin solid
# ---------------------------------------------------------------------------------------------


def _face_parts(p: np.ndarray) -> dict[str, np.ndarray]:
    """Signed distances of the primitives of the skin solid at points p (..., 3)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    # The lower face narrows towards the chin: evaluate the face ellipsoid in x-stretched space.
    taper = 1.0 - 0.36 * _smoothstep(0.0, -8.5, y)
    pf = np.stack([x / taper, y, z], axis=-1)
    parts = {
        "cranium": _ellipsoid(p, (0.0, 4.9, -0.4), (7.3, 8.9, 10.0)),
        "face": _ellipsoid(pf, (0.0, -0.4, 2.6), (6.3, 7.2, 7.9)),
        "jaw": _ellipsoid(pf, (0.0, -4.4, 4.4), (5.0, 2.7, 5.6)),
        "chin": _ellipsoid(p, (0.0, -6.4, 8.3), (2.5, 1.95, 1.9)),
        "muzzle": _ellipsoid(p, (0.0, -2.9, 7.9), (3.3, 2.9, 3.2)),
        "cheek_l": _ellipsoid(p, (4.4, 1.2, 6.6), (2.2, 2.0, 2.2)),
        "cheek_r": _ellipsoid(p, (-4.4, 1.2, 6.6), (2.2, 2.0, 2.2)),
        "brow": _ellipsoid(p, (0.0, 5.7, 7.6), (5.6, 1.6, 2.6)),
        "nose_bridge": _ellipsoid(
            np.stack(
                [x, (y - 1.7) * 0.94 - (z - 11.3) * 0.34, (y - 1.7) * 0.34 + (z - 11.3) * 0.94], axis=-1
            ),
            (0.0, 0.0, 0.0),
            (0.72, 2.55, 1.0),
        ),
        "nose_tip": _ellipsoid(p, (0.0, 0.2, 12.15), (0.95, 0.78, 0.85)),
        "ala_l": _ellipsoid(p, (1.0, -0.5, 11.0), (0.72, 0.5, 0.8)),
        "ala_r": _ellipsoid(p, (-1.0, -0.5, 11.0), (0.72, 0.5, 0.8)),
        "neck": np.maximum(np.hypot(x / 5.3, (z + 0.9) / 5.0) * 5.0 - 5.0, np.maximum(y - 0.5, -(y + 19.0))),
        "socket_l": _ellipsoid(p, (EYE_CENTRE_X, EYE_CENTRE_Y + 0.1, EYE_CENTRE_Z + 0.4), (1.9, 1.35, 1.3)),
        "socket_r": _ellipsoid(p, (-EYE_CENTRE_X, EYE_CENTRE_Y + 0.1, EYE_CENTRE_Z + 0.4), (1.9, 1.35, 1.3)),
    }
    return parts


def skin_field(p: np.ndarray) -> np.ndarray:
    """The skin solid: negative inside, about a signed distance in cm, for p (..., 3)."""
    d = _face_parts(p)
    f = _smin(d["cranium"], d["face"], 2.5)
    f = _smin(f, d["jaw"], 1.5)
    f = _smin(f, d["chin"], 1.9)
    f = _smin(f, d["muzzle"], 1.0)
    f = _smin(f, _smin(d["cheek_l"], d["cheek_r"], 0.1), 1.4)
    f = _smin(f, d["brow"], 1.2)
    f = _smin(f, d["nose_bridge"], 0.8)
    f = _smin(f, d["nose_tip"], 0.45)
    f = _smin(f, _smin(d["ala_l"], d["ala_r"], 0.1), 0.5)
    f = _smin(f, d["neck"], 1.6)
    return f


def _field_normal(p: np.ndarray, h: float = 1e-3) -> np.ndarray:
    g = np.zeros_like(p)
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        g[:, axis] = skin_field(p + e) - skin_field(p - e)
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)


def _cast_rays(
    origin: np.ndarray, dirs: np.ndarray, *, r_max: float = 24.0, step: float = 0.04
) -> np.ndarray:
    """Outermost crossing of the skin along each ray from ``origin``: distances (R,)."""
    r_out = np.full(dirs.shape[0], r_max)
    inside_found = np.zeros(dirs.shape[0], dtype=bool)
    r = r_max
    while r > 0.0 and not inside_found.all():
        todo = ~inside_found
        f = skin_field(origin + dirs[todo] * r)
        hit = f < 0.0
        idx = np.nonzero(todo)[0][hit]
        r_out[idx] = r
        inside_found[idx] = True
        r -= step
    lo = r_out.copy()
    hi = r_out + step
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        inside = skin_field(origin + dirs * mid[:, None]) < 0.0
        lo = np.where(inside, mid, lo)
        hi = np.where(inside, hi, mid)
    return 0.5 * (lo + hi)


def _adjacency(n: int, tris: np.ndarray) -> sp.csr_matrix:
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    a = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(np.float64)
    return sp.csr_matrix(a)


def _project_to_surface(p: np.ndarray, steps: int = 4) -> np.ndarray:
    for _ in range(steps):
        p = p - skin_field(p)[:, None] * _field_normal(p)
    return p


def _relax_onto_surface(
    verts: np.ndarray, tris: np.ndarray, fixed: np.ndarray, iterations: int = 12
) -> np.ndarray:
    """Even out a ray-cast mesh: Laplacian smoothing, each step projected back onto the skin.

    Ray casting cannot see under overhangs (nostrils, brow ridge); smoothing spreads the
    vertices over them and the projection keeps every vertex on the implicit surface.
    """
    a = _adjacency(len(verts), tris)
    deg = np.asarray(a.sum(axis=1)).ravel()
    v = verts.copy()
    free = ~fixed
    for _ in range(iterations):
        mean = (a @ v) / deg[:, None]
        v[free] = v[free] + 0.6 * (mean[free] - v[free])
        v[free] = _project_to_surface(v[free])
    return v


def _graded_samples(lo: float, hi: float, density: Callable[[np.ndarray], np.ndarray], n: int) -> np.ndarray:
    """n samples in [lo, hi] spaced inversely to ``density`` (samples per degree)."""
    fine = np.linspace(lo, hi, 4001)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (density(fine[1:]) + density(fine[:-1])) * np.diff(fine))])
    return np.interp(np.linspace(0.0, cum[-1], n), cum, fine)


def _theta_density(t: np.ndarray) -> np.ndarray:
    return 1.0 / 4.5 + (1.0 / 1.25 - 1.0 / 4.5) * _smoothstep(68.0, 52.0, np.abs(t))


def _phi_density(p: np.ndarray) -> np.ndarray:
    face = _smoothstep(-48.0, -36.0, p) * _smoothstep(60.0, 48.0, p)
    return 1.0 / 3.5 + (1.0 / 1.2 - 1.0 / 3.5) * face


# ---------------------------------------------------------------------------------------------
# mesh assembly
# ---------------------------------------------------------------------------------------------


@dataclass
class _Mesh:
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


def _uv_sphere(n_polar: int, n_azimuth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
class _Skin:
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


def _build_skin() -> _Skin:
    # Mirror-symmetric columns with one on the mid-sagittal plane, and a row exactly at the ray
    # origin's height for the mouth slit, so left and right shapes are exact mirror images.
    half = _graded_samples(0.0, 180.0, _theta_density, 83)
    theta = np.concatenate([-half[::-1][:-1], half[:-1]])
    phi = np.concatenate(
        [_graded_samples(-86.0, 0.0, _phi_density, 45), _graded_samples(0.0, 86.0, _phi_density, 57)[1:]]
    )
    n_rows, n_cols = len(phi), len(theta)
    tt, pp = np.meshgrid(np.radians(theta), np.radians(phi))
    dirs = np.stack([np.cos(pp) * np.sin(tt), np.sin(pp), np.cos(pp) * np.cos(tt)], axis=-1).reshape(-1, 3)
    pole_dirs = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    all_dirs = np.concatenate([dirs, pole_dirs])
    r = _cast_rays(RAY_ORIGIN, all_dirs)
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
    verts = _relax_onto_surface(verts, tris_arr, fixed)
    verts[n_grid + 2 :] = verts[[vid(seam_row, c) for c in span]]
    n_all = len(verts)
    theta_v = np.concatenate([np.tile(theta, n_rows), [0.0, 0.0], theta[span]])
    phi_v = np.concatenate([np.repeat(phi, n_cols), [-90.0, 90.0], np.zeros(len(span))])
    lower_side = np.zeros(n_all, dtype=bool)
    lower_side[:n_grid] = np.repeat(phi < 0, n_cols)
    lower_side[bottom_pole] = True
    lower_side[n_grid + 2 :] = True
    parts = _face_parts(verts)
    neck = parts["neck"] < np.minimum.reduce([parts[k] for k in ("face", "jaw", "chin", "cranium")]) - 0.05
    return _Skin(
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


# ---------------------------------------------------------------------------------------------
# lips and eyes sculpted on the skin
# ---------------------------------------------------------------------------------------------


def _upper_vermilion(x: np.ndarray) -> np.ndarray:
    """Height (cm) of the upper lip's red above the slit, with a Cupid's bow."""
    q = np.clip(np.abs(x) / MOUTH_HALF_WIDTH, 0.0, 1.0)
    bow = -0.10 * np.exp(-((x / 0.32) ** 2)) + 0.07 * np.exp(-(((np.abs(x) - 0.62) / 0.3) ** 2))
    return (0.80 * (1.0 - q**2) ** 0.5 + bow) * (q < 1.0)


def _lower_vermilion(x: np.ndarray) -> np.ndarray:
    q = np.clip(np.abs(x) / (MOUTH_HALF_WIDTH - 0.1), 0.0, 1.0)
    return 0.98 * (1.0 - q**2) ** 0.55 * (q < 1.0)


def _sculpt_lips(skin: _Skin) -> None:
    """Lip volume, the slit's crease, philtrum and mentolabial sulcus, along the surface normal."""
    v = skin.vertices
    x, my = v[:, 0], v[:, 1] - MOUTH_Y
    front = _smoothstep(6.0, 8.0, v[:, 2])
    upper = ~skin.lower_lip_side
    env = np.clip(1.0 - (x / MOUTH_HALF_WIDTH) ** 2, 0.0, 1.0) ** 0.6
    hu = np.maximum(_upper_vermilion(x), 1e-3)
    hl = np.maximum(_lower_vermilion(x), 1e-3)
    tu = np.clip(my / hu, 0.0, 1.0)
    tl = np.clip(-my / hl, 0.0, 1.0)
    bulge = np.where(upper & (my >= 0), 0.30 * np.sin(np.pi * tu**0.8) ** 0.6, 0.0)
    bulge += np.where(~upper & (my <= 0), 0.36 * np.sin(np.pi * tl**0.75) ** 0.6, 0.0)
    corner = np.exp(-((np.maximum(np.abs(x) - MOUTH_HALF_WIDTH, 0.0) / 0.35) ** 2))
    crease = 0.20 * np.exp(-((my / 0.16) ** 2)) * corner * (np.abs(x) < MOUTH_HALF_WIDTH + 0.8)
    philtrum = -0.07 * np.exp(-((x / 0.28) ** 2)) * _smoothstep(0.7, 1.0, my) * _smoothstep(2.3, 1.8, my)
    sulcus = -0.16 * np.exp(-(((my + 1.75) / 0.4) ** 2)) * np.exp(-((x / 1.9) ** 2))
    disp = (bulge * env - crease + philtrum + sulcus) * front
    v += _field_normal(v) * disp[:, None]
    seam = skin.seam_upper
    v[skin.seam_lower] = v[seam]


def _fissure(dx: np.ndarray, dy: np.ndarray, side: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The palpebral fissure around one eye: (upper margin, lower margin, signed inside-ness).

    ``dx, dy`` are frontal offsets from the eye centre; ``side`` is +1 for the left eye (+x).
    The outer corner sits a little higher than the inner one.
    """
    q = np.clip(dx / FISSURE_HALF_WIDTH, -1.0, 1.0)
    outward = side * q
    tilt = 0.10 * outward
    medial_peak = 1.0 - 0.12 * outward
    y_up = tilt + FISSURE_UPPER * (1.0 - q**2) ** 0.75 * medial_peak
    y_lo = tilt - FISSURE_LOWER * (1.0 - q**2) ** 0.9
    inside = np.minimum(y_up - dy, dy - y_lo)
    inside = np.where(np.abs(dx) < FISSURE_HALF_WIDTH, inside, -(np.abs(dx) - FISSURE_HALF_WIDTH))
    return y_up, y_lo, inside


_LID_RADII = (2.45, 2.05)
_LID_DEPTH = 1.45
_RECESS_DEPTH = 0.25


def _eye_surface_z(dx: np.ndarray, dy: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Depth (relative to the eye centre) of the lid skin: in front of the eyeball outside the
    fissure, behind it inside, with a short smooth wall that forms the lid margin."""
    rho2 = (dx / _LID_RADII[0]) ** 2 + (dy / _LID_RADII[1]) ** 2
    depth = _LID_DEPTH + (_RECESS_DEPTH - _LID_DEPTH) * _smoothstep(-0.05, 0.07, inside)
    return depth * np.sqrt(np.clip(1.0 - rho2, 0.02, None))


def _eye_region(v: np.ndarray, side: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ex = side * EYE_CENTRE_X
    dx, dy = v[:, 0] - ex, v[:, 1] - EYE_CENTRE_Y
    rho = np.sqrt((dx / _LID_RADII[0]) ** 2 + (dy / _LID_RADII[1]) ** 2)
    blend = _smoothstep(1.0, 0.62, rho) * (v[:, 2] > EYE_CENTRE_Z - 1.0)
    return dx, dy, blend


def _snap_eye_margins(skin: _Skin) -> None:
    """In each grid column crossing a fissure, move the vertices nearest the upper and lower lid
    margins onto them, so the margins (and the eye landmarks) are clean curves."""
    v = skin.vertices
    n_grid = len(skin.theta) - len(skin.seam_lower) - 2
    for side in (1.0, -1.0):
        dx_all = v[:n_grid, 0] - side * EYE_CENTRE_X
        near = (np.abs(dx_all) < FISSURE_HALF_WIDTH * 0.995) & (np.abs(v[:n_grid, 1] - EYE_CENTRE_Y) < 1.2)
        near &= v[:n_grid, 2] > EYE_CENTRE_Z
        for t in np.unique(skin.theta[:n_grid][near]):
            col = np.nonzero(near & (skin.theta[:n_grid] == t))[0]
            dx = v[col, 0] - side * EYE_CENTRE_X
            dy = v[col, 1] - EYE_CENTRE_Y
            y_up, y_lo, _ = _fissure(dx, dy, side)
            taken: set[int] = set()
            for margin in (y_up, y_lo):
                order = np.argsort(np.abs(dy - margin))
                k = next(int(i) for i in order if int(i) not in taken)
                taken.add(k)
                v[col[k], 1] = EYE_CENTRE_Y + margin[k]


def _sculpt_eyes(skin: _Skin) -> dict[str, np.ndarray]:
    """Lay the skin round each eye on the lid surface; return each side's blend weight."""
    _snap_eye_margins(skin)
    v = skin.vertices
    out = {}
    for side, tag in ((1.0, "L"), (-1.0, "R")):
        dx, dy, blend = _eye_region(v, side)
        _, _, inside = _fissure(dx, dy, side)
        z_eye = EYE_CENTRE_Z + _eye_surface_z(dx, dy, inside)
        v[:, 2] = v[:, 2] + blend * (z_eye - v[:, 2])
        out[tag] = blend
    return out


# ---------------------------------------------------------------------------------------------
# separate parts: eyeballs, mouth interior, ears
# ---------------------------------------------------------------------------------------------


def _add_eyeballs(mesh: _Mesh) -> None:
    verts, tris, polar = _uv_sphere(24, 32)
    centroid_polar = polar[tris].mean(axis=1)
    mat = np.where(
        centroid_polar < np.radians(11.0),
        _MAT["pupil"],
        np.where(centroid_polar < np.radians(27.0), _MAT["iris"], _MAT["sclera"]),
    )
    for side, tag in ((1.0, "L"), (-1.0, "R")):
        centre = np.array([side * EYE_CENTRE_X, EYE_CENTRE_Y, EYE_CENTRE_Z])
        # a slight outward gaze keeps the irises parallel-looking on a convex face
        rot = _rotation_y(side * 2.0)
        mesh.add(f"eyeball_{tag}", centre + (verts @ rot.T) * EYE_RADIUS, tris, mat)


def _superellipsoid(n_polar: int, n_azimuth: int, exponent: float) -> tuple[np.ndarray, np.ndarray]:
    verts, tris, _ = _uv_sphere(n_polar, n_azimuth)
    return np.sign(verts) * np.abs(verts) ** exponent, tris


def _add_mouth(mesh: _Mesh, lip_z: float) -> None:
    y0 = MOUTH_Y
    teeth_front = lip_z - 0.72

    def arch_z(x: np.ndarray, front: float) -> np.ndarray:
        return front - 0.30 * x**2

    # the mouth bag, bent to follow the face and facing inward so its inside is what is drawn
    bag_v, bag_t = _superellipsoid(14, 24, 0.6)
    # its front lies behind the incisors: the lip lining closes the gap from the lips to it
    bag_v = bag_v * np.array([3.4, 2.0, 2.6])
    bag_v[:, 2] += lip_z - 1.25 - 2.6
    bag_v[:, 2] -= 0.22 * bag_v[:, 0] ** 2
    bag_v[:, 1] += y0 - 0.15
    mesh.add("mouth_bag", bag_v, bag_t[:, ::-1], _MAT["mouth"])

    tooth_v, tooth_t = _superellipsoid(6, 10, 0.45)
    widths = np.array([0.43, 0.36, 0.38, 0.36, 0.40, 0.48])
    for row, (top, bottom, front, scale) in {
        "upper": (y0 + 0.95, y0 - 0.22, teeth_front, 1.0),
        "lower": (y0 - 0.12, y0 - 0.95, teeth_front - 0.14, 0.9),
    }.items():
        parts_v, parts_t = [], []
        base = 0
        for side in (1.0, -1.0):
            s_along = 0.0
            for w in widths * scale:
                centre_s = s_along + 0.5 * w
                s_along += w
                # invert arc length on the arch numerically
                xs = np.linspace(0.0, 3.0, 301)
                arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xs), np.diff(arch_z(xs, front))))])
                xc = float(np.interp(centre_s, arc, xs))
                zc = float(arch_z(np.array(xc), front))
                slope = -0.60 * xc
                yaw = np.degrees(np.arctan(slope)) * side
                depth = 0.28 + 0.25 * min(centre_s / 2.0, 1.0)
                t = tooth_v * np.array([0.47 * w, 0.5 * (top - bottom), depth])
                t[:, 2] -= depth
                t = t @ _rotation_y(-yaw).T
                t += np.array([side * xc, 0.5 * (top + bottom), zc])
                parts_v.append(t)
                parts_t.append(tooth_t + base)
                base += len(t)
        mesh.add(f"teeth_{row}", np.concatenate(parts_v), np.concatenate(parts_t), _MAT["teeth"])
        # gums: a horseshoe band swept along the arch above (below) the teeth
        xs = np.linspace(-2.4, 2.4, 33)
        zs = arch_z(xs, front) - 0.05
        tang = np.stack([np.ones_like(xs), np.zeros_like(xs), -0.60 * xs], axis=1)
        tang /= np.linalg.norm(tang, axis=1, keepdims=True)
        normal = np.stack([-tang[:, 2], np.zeros_like(xs), tang[:, 0]], axis=1)
        y_near, y_far = (top - 0.15, top + 0.45) if row == "upper" else (bottom + 0.15, bottom - 0.45)
        ring = [(0.05, y_near), (0.05, y_far), (-0.9, y_far), (-0.9, y_near)]
        gv = np.concatenate(
            [np.stack([xs, np.full_like(xs, yy), zs], axis=1) + normal * off for off, yy in ring]
        )
        n = len(xs)
        gt = []
        for k in range(4):
            a0, b0 = k * n, ((k + 1) % 4) * n
            for i in range(n - 1):
                gt.extend([[a0 + i, a0 + i + 1, b0 + i + 1], [a0 + i, b0 + i + 1, b0 + i]])
        gt_arr = np.asarray(gt)
        if row == "lower":
            gt_arr = gt_arr[:, ::-1]
        mesh.add(f"gums_{row}", gv, gt_arr, _MAT["gums"])

    tongue_v, tongue_t, _ = _uv_sphere(12, 20)
    tongue_v = tongue_v * np.array([1.65, 0.45, 1.9])
    tongue_v[:, 1] = np.where(tongue_v[:, 1] < 0, tongue_v[:, 1] * 0.5, tongue_v[:, 1])
    tongue_v += np.array([0.0, y0 - 0.85, teeth_front - 2.05])
    mesh.add("tongue", tongue_v, tongue_t, _MAT["tongue"])


_LINING_ROWS = ((0.15, 0.35), (0.60, 0.55), (1.45, 0.68), (1.70, 1.60), (1.80, 2.80))
"""(rise, depth) in cm of each row of the inner lip lining behind the slit."""


def _add_lip_lining(mesh: _Mesh, skin: _Skin, skin_idx: np.ndarray) -> dict[str, np.ndarray]:
    """The inside of the lips: strips from the slit up (down) in front of the teeth, then back
    over them into the mouth bag.

    Both strips start at the slit and share their vertices at the mouth corners, so they form a
    tube closed at the sides whatever the lips do, and every line of sight through the open
    mouth ends on the lining, the teeth, the tongue or the bag. Returns, per strip, the slit
    vertex each lining vertex follows (the blendshapes copy that vertex's motion).
    """
    v = skin.vertices
    order_u = skin.seam_upper[np.argsort(v[skin.seam_upper, 0])]
    order_l = skin.seam_lower[np.argsort(v[skin.seam_lower, 0])]
    corner_r, corner_l = skin.corners
    cols_u = np.concatenate([[corner_r], order_u, [corner_l]])
    cols_l = np.concatenate([[corner_r], order_l, [corner_l]])
    n_cols = len(cols_u)
    profile = np.sqrt(np.clip(1.0 - (v[cols_u, 0] / (MOUTH_HALF_WIDTH + 0.05)) ** 2, 0.0, 1.0))
    profile[[0, -1]] = 0.0
    out: dict[str, np.ndarray] = {}
    corner_rows: dict[int, np.ndarray] = {}
    for tag, cols, sign in (("upper", cols_u, 1.0), ("lower", cols_l, -1.0)):
        verts = []
        follow = []
        for rise, depth in _LINING_ROWS:
            row = v[cols].copy()
            row[:, 1] += sign * rise * profile
            row[:, 2] -= depth
            verts.append(row)
            follow.append(cols)
        verts_arr = np.concatenate(verts)
        follow_arr = np.concatenate(follow)
        # grid of (rows + slit) x cols; the slit row is the skin's own vertices
        n_rows = len(_LINING_ROWS)
        base = mesh.count
        index = np.zeros((n_rows + 1, n_cols), dtype=np.int64)
        index[0] = skin_idx[cols]
        index[1:] = base + np.arange(n_rows * n_cols).reshape(n_rows, n_cols)
        if tag == "lower":
            # share the corner columns with the upper strip
            for r in range(1, n_rows + 1):
                index[r, 0], index[r, -1] = corner_rows[r]
        else:
            for r in range(1, n_rows + 1):
                corner_rows[r] = np.array([index[r, 0], index[r, -1]])
        tris = []
        for r in range(n_rows):
            for c in range(n_cols - 1):
                a, b = index[r, c], index[r, c + 1]
                cc, d = index[r + 1, c], index[r + 1, c + 1]
                tris.extend([[a, b, d], [a, d, cc]])
        tris_arr = np.asarray(tris) - base
        mat = np.where(np.arange(len(tris_arr)) < 2 * (n_cols - 1), _MAT["lips"], _MAT["mouth"])
        # winding: the lining faces into the mouth opening (down for the upper, up for the lower)
        pts = np.concatenate([mesh.arrays()[0], verts_arr])
        glob = tris_arr + base
        normals = np.cross(pts[glob[:, 1]] - pts[glob[:, 0]], pts[glob[:, 2]] - pts[glob[:, 0]])
        # one winding for the whole strip, chosen by its majority, so no triangle is left facing out
        if np.median(normals @ np.array([0.0, -sign, 0.6])) < 0:
            tris_arr = tris_arr[:, ::-1]
        idx = mesh.add(f"lining_{tag}", verts_arr, tris_arr, mat)
        out[tag] = follow_arr
        out[f"{tag}_index"] = idx
    return out


def _add_ears(mesh: _Mesh) -> None:
    verts, tris, _ = _uv_sphere(14, 18)
    for side, tag in ((1.0, "L"), (-1.0, "R")):
        v = verts * np.array([0.55, 3.0, 1.75])
        outer = v[:, 0] > 0
        # the concha: a hollow on the outer face, above the lobe
        v[:, 0] -= outer * 0.5 * _gauss(v, (0.5, -0.2, 0.2), (1.0, 1.1, 0.8))
        v[:, 0] += outer * 0.25 * _gauss(v, (0.5, 0.0, 0.0), (1.0, 2.2, 1.4)) * (np.abs(v[:, 1]) > 2.0)
        v = v @ _rotation_y(-18.0).T
        v[:, 0] *= side
        v += np.array([side * 6.95, 2.2, -0.9])
        t = tris if side > 0 else tris[:, ::-1]
        mesh.add(f"ear_{tag}", v, t, _MAT["skin"])


# ---------------------------------------------------------------------------------------------
# smooth weight fields on the skin
# ---------------------------------------------------------------------------------------------


def harmonic_field(n: int, tris: np.ndarray, values: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Solve the graph Laplace equation: ``values`` where ``known``, harmonic elsewhere, (n,).

    Because the mouth slit is cut in the mesh, a field fixed to 1 on the lower lip and 0 on the
    upper lip flows round the mouth corners instead of jumping across the slit.
    """
    a = _adjacency(n, tris)
    lap = sp.diags(np.asarray(a.sum(axis=1)).ravel()) - a
    lap = lap.tocsr()
    free = np.nonzero(~known)[0]
    fixed = np.nonzero(known)[0]
    out = np.zeros(n)
    out[fixed] = values[fixed]
    if free.size:
        rhs = -lap[free][:, fixed] @ values[fixed]
        isolated = np.asarray(lap[free][:, free].diagonal()) == 0
        system = lap[free][:, free] + sp.diags(isolated.astype(np.float64))
        out[free] = spla.spsolve(system.tocsc(), rhs)
    return np.clip(out, 0.0, 1.0)


@dataclass
class _Fields:
    jaw: np.ndarray
    upper_lip: np.ndarray
    lower_lip: np.ndarray
    upper_red: np.ndarray
    lower_red: np.ndarray


def _skin_fields(skin: _Skin) -> _Fields:
    v = skin.vertices
    n = len(v)
    x, my, z = v[:, 0], v[:, 1] - MOUTH_Y, v[:, 2]
    lower = skin.lower_lip_side
    w = MOUTH_HALF_WIDTH
    in_span = np.abs(x) < w
    front = z > 7.0

    known = np.zeros(n, dtype=bool)
    val = np.zeros(n)
    one = (lower & (np.abs(x) < 0.45 * w) & front & (my > -1.2)) | (
        (my < -2.2) & (z > 2.5) & ~skin.neck & (np.abs(x) < 5.2)
    )
    zero = (~lower & in_span & front) | (my > 1.6) | (skin.neck & (v[:, 1] < -10.5)) | (z < -2.0)
    known |= one | zero
    val[one] = 1.0
    jaw = harmonic_field(n, skin.triangles, val, known)

    def lip_field(own_side: np.ndarray, reach: float) -> np.ndarray:
        kn = np.zeros(n, dtype=bool)
        vv = np.zeros(n)
        dist = np.hypot(x / 1.25, my)
        on = own_side & (np.abs(x) < w - 0.15) & front & (np.abs(my) < 1.0)
        off = (~own_side & (np.abs(x) < w + 0.3) & front & (np.abs(my) < 1.5)) | (dist > reach) | (z < 5.0)
        kn |= on | off
        vv[on] = 1.0
        return harmonic_field(n, skin.triangles, vv, kn)

    # sculpting moved the slit a little off MOUTH_Y; a tolerance keeps it on its own lip
    upper_side = ~lower & (my >= -0.3)
    lower_side = lower & (my <= 0.3)
    upper_lip = lip_field(upper_side, 3.4)
    lower_lip = lip_field(lower_side, 3.4)
    hu, hl = _upper_vermilion(x), _lower_vermilion(x)
    upper_red = upper_lip * _smoothstep(hu + 0.35, hu * 0.6, my) * upper_side
    lower_red = lower_lip * _smoothstep(-hl - 0.35, -hl * 0.6, my) * lower_side
    return _Fields(jaw, upper_lip, lower_lip, upper_red, lower_red)


# ---------------------------------------------------------------------------------------------
# blendshapes
# ---------------------------------------------------------------------------------------------


def _blink_delta(v: np.ndarray, side: float) -> np.ndarray:
    """eyeBlink: the upper lid slides down to just above the lower margin, staying in front of
    the eyeball; the lower lid rises a little."""
    dx, dy, blend = _eye_region(v, side)
    y_up, y_lo, inside = _fissure(dx, dy, side)
    top = _LID_RADII[1] * np.sqrt(np.clip(1.0 - (dx / _LID_RADII[0]) ** 2, 0.0, 1.0)) * 0.92
    closed = y_lo + 0.08 * (y_up - y_lo)
    # the snapped margin vertices sit at inside == 0 up to rounding: the tolerance takes them all
    upper_lid = (dy >= y_up - 0.02) & (inside <= 0.02) & (dy > y_lo + 0.02) & (np.abs(dx) < _LID_RADII[0])
    span = np.maximum(top - y_up, 1e-3)
    dy_new = np.where(upper_lid & (dy < top), top - (top - dy) * (top - closed) / span, dy)
    lower_lid = (dy <= y_lo + 0.02) & (inside <= 0.02) & ~upper_lid
    dy_new = np.where(lower_lid, dy + 0.10 * _smoothstep(-1.6, y_lo.min() if y_lo.size else 0.0, dy), dy_new)
    _, _, inside_new = _fissure(dx, dy_new, side)
    moved = upper_lid | lower_lid
    z_old = EYE_CENTRE_Z + _eye_surface_z(dx, dy, inside)
    z_new = EYE_CENTRE_Z + _eye_surface_z(
        dx, dy_new, np.where(moved, np.minimum(inside_new, -0.2), inside_new)
    )
    d = np.zeros_like(v)
    d[:, 1] = (dy_new - dy) * blend * moved
    d[:, 2] = (z_new - z_old) * blend * moved
    return d


def _blendshapes(
    v: np.ndarray, skin_idx: np.ndarray, fields: _Fields, rigid_jaw: np.ndarray, jaw_weight: np.ndarray
) -> dict[str, np.ndarray]:
    """Deltas (N, 3) per blendshape name for the whole head ``v``."""
    n = len(v)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    on_skin = np.zeros(n, dtype=bool)
    on_skin[skin_idx] = True

    def skin_only(f: np.ndarray) -> np.ndarray:
        return np.where(on_skin, f, 0.0)

    def full(field_on_skin: np.ndarray) -> np.ndarray:
        out = np.zeros(n)
        out[skin_idx] = field_on_skin
        return out

    ul, ll = full(fields.upper_lip), full(fields.lower_lip)
    ur, lr = full(fields.upper_red), full(fields.lower_red)
    jw = jaw_weight
    lip_left = _smoothstep(-1.2, 1.4, x)
    lip_right = _smoothstep(1.2, -1.4, x)
    lips = np.maximum(ul, ll)
    mouth_area = skin_only(_gauss(v, (0.0, MOUTH_Y - 0.3, 10.5), (2.2, 1.5, 2.5))) * (z > 6.0)

    def vec(w: np.ndarray, d: tuple[float, float, float]) -> np.ndarray:
        return w[:, None] * np.asarray(d)[None, :]

    shapes: dict[str, np.ndarray] = {}
    rot = _rotation_x(JAW_OPEN_DEGREES)
    jaw_open = ((v - JAW_HINGE) @ rot.T + JAW_HINGE) - v
    shapes["jawOpen"] = jw[:, None] * jaw_open
    shapes["jawForward"] = vec(jw, (0.0, -0.05, 0.65))
    shapes["jawLeft"] = vec(jw, (0.75, 0.0, -0.05))
    shapes["jawRight"] = vec(jw, (-0.75, 0.0, -0.05))
    # mouthClose (as in ICT-FaceKit): the lips close against an open jaw, so jawOpen + mouthClose
    # leaves the jaw down and the lips together; alone it presses the lips into each other.
    closing = np.where(rigid_jaw, 0.0, ll) * _smoothstep(MOUTH_Y - 2.4, MOUTH_Y - 0.5, y)
    lower_close = -(closing * jw)[:, None] * jaw_open * 0.9
    upper_close = vec(ul, (0.0, -0.35, 0.05)) * 0.5
    shapes["mouthClose"] = lower_close + upper_close

    corner_l = skin_only(_gauss(v, (MOUTH_HALF_WIDTH, MOUTH_Y, 9.9), (0.95, 0.9, 1.2)))
    corner_r = skin_only(_gauss(v, (-MOUTH_HALF_WIDTH, MOUTH_Y, 9.9), (0.95, 0.9, 1.2)))
    corner_wide_l = skin_only(_gauss(v, (MOUTH_HALF_WIDTH + 0.3, MOUTH_Y, 9.6), (1.5, 1.3, 1.6)))
    corner_wide_r = skin_only(_gauss(v, (-MOUTH_HALF_WIDTH - 0.3, MOUTH_Y, 9.6), (1.5, 1.3, 1.6)))
    toward_centre = -np.clip(x / MOUTH_HALF_WIDTH, -1.2, 1.2)

    funnel = vec(ur, (0.0, 0.30, 0.45)) + vec(lr, (0.0, -0.35, 0.45))
    funnel[:, 0] += 0.45 * toward_centre * np.maximum(lips, mouth_area) * _smoothstep(4.2, 2.6, np.abs(x))
    funnel[:, 2] += 0.25 * mouth_area
    shapes["mouthFunnel"] = funnel
    pucker = vec(lips, (0.0, 0.0, 0.55)) + vec(mouth_area, (0.0, 0.0, 0.35))
    pucker[:, 0] += 0.75 * toward_centre * np.maximum(lips, mouth_area) * _smoothstep(4.2, 2.6, np.abs(x))
    pucker[:, 1] += -0.08 * ur + 0.10 * lr
    shapes["mouthPucker"] = pucker
    shift = skin_only(_gauss(v, (0.0, MOUTH_Y - 0.2, 10.5), (2.4, 1.7, 2.8)))
    shapes["mouthLeft"] = vec(shift, (0.80, 0.0, -0.12))
    shapes["mouthRight"] = vec(shift, (-0.80, 0.0, -0.12))

    cheek_l = skin_only(_gauss(v, (3.2, MOUTH_Y + 2.6, 8.6), (1.3, 1.2, 1.6)))
    cheek_r = skin_only(_gauss(v, (-3.2, MOUTH_Y + 2.6, 8.6), (1.3, 1.2, 1.6)))
    shapes["mouthSmile_L"] = vec(corner_l, (0.55, 0.75, -0.35)) + vec(cheek_l, (0.08, 0.40, 0.22))
    shapes["mouthSmile_R"] = vec(corner_r, (-0.55, 0.75, -0.35)) + vec(cheek_r, (-0.08, 0.40, 0.22))
    shapes["mouthFrown_L"] = vec(corner_l, (0.08, -0.50, -0.05)) + vec(lr * lip_left, (0.0, -0.10, 0.05))
    shapes["mouthFrown_R"] = vec(corner_r, (-0.08, -0.50, -0.05)) + vec(lr * lip_right, (0.0, -0.10, 0.05))
    shapes["mouthDimple_L"] = vec(corner_l, (0.25, 0.05, -0.40))
    shapes["mouthDimple_R"] = vec(corner_r, (-0.25, 0.05, -0.40))
    shapes["mouthStretch_L"] = vec(corner_wide_l, (0.50, -0.28, -0.18)) + vec(
        ll * lip_left, (0.0, -0.18, 0.0)
    )
    shapes["mouthStretch_R"] = vec(corner_wide_r, (-0.50, -0.28, -0.18)) + vec(
        ll * lip_right, (0.0, -0.18, 0.0)
    )

    shapes["mouthRollLower"] = vec(lr, (0.0, 0.22, -0.50))
    shapes["mouthRollUpper"] = vec(ur, (0.0, -0.18, -0.45))
    chin = skin_only(_gauss(v, (0.0, MOUTH_Y - 3.2, 10.0), (1.8, 1.3, 2.0))) * (z > 6.0)
    shapes["mouthShrugLower"] = vec(ll, (0.0, 0.32, 0.22)) + vec(chin, (0.0, 0.25, 0.12))
    shapes["mouthShrugUpper"] = vec(ul, (0.0, 0.28, 0.18))
    press_u = vec(ur, (0.0, -0.10, -0.16)) + vec(ul, (0.0, -0.04, 0.0))
    press_l = vec(lr, (0.0, 0.12, -0.16)) + vec(ll, (0.0, 0.04, 0.0))
    shapes["mouthPress_L"] = (press_u + press_l) * lip_left[:, None]
    shapes["mouthPress_R"] = (press_u + press_l) * lip_right[:, None]
    shapes["mouthLowerDown_L"] = vec(ll * lip_left, (0.0, -0.55, -0.08))
    shapes["mouthLowerDown_R"] = vec(ll * lip_right, (0.0, -0.55, -0.08))
    shapes["mouthUpperUp_L"] = vec(ul * lip_left, (0.0, 0.50, 0.06))
    shapes["mouthUpperUp_R"] = vec(ul * lip_right, (0.0, 0.50, 0.06))

    puff_l = skin_only(_gauss(v, (4.3, MOUTH_Y + 0.9, 6.8), (1.7, 1.8, 2.0)))
    puff_r = skin_only(_gauss(v, (-4.3, MOUTH_Y + 0.9, 6.8), (1.7, 1.8, 2.0)))
    shapes["cheekPuff"] = vec(puff_l, (0.85, 0.0, 0.30)) + vec(puff_r, (-0.85, 0.0, 0.30))
    squint_l = skin_only(_gauss(v, (3.4, 1.9, 8.6), (1.3, 0.75, 1.4)))
    squint_r = skin_only(_gauss(v, (-3.4, 1.9, 8.6), (1.3, 0.75, 1.4)))
    shapes["cheekSquint_L"] = vec(squint_l, (0.0, 0.35, 0.12))
    shapes["cheekSquint_R"] = vec(squint_r, (0.0, 0.35, 0.12))
    sneer_l = skin_only(_gauss(v, (1.15, -0.2, 10.9), (0.7, 0.9, 1.0)))
    sneer_r = skin_only(_gauss(v, (-1.15, -0.2, 10.9), (0.7, 0.9, 1.0)))
    shapes["noseSneer_L"] = vec(sneer_l, (0.06, 0.32, 0.02))
    shapes["noseSneer_R"] = vec(sneer_r, (-0.06, 0.32, 0.02))

    brow_l = skin_only(_gauss(v, (3.1, 5.9, 9.3), (1.7, 0.9, 1.6)))
    brow_r = skin_only(_gauss(v, (-3.1, 5.9, 9.3), (1.7, 0.9, 1.6)))
    shapes["browDown_L"] = vec(brow_l, (-0.15, -0.45, 0.12))
    shapes["browDown_R"] = vec(brow_r, (0.15, -0.45, 0.12))
    inner = skin_only(
        _gauss(v, (1.4, 5.9, 10.2), (0.9, 1.1, 1.3)) + _gauss(v, (-1.4, 5.9, 10.2), (0.9, 1.1, 1.3))
    )
    shapes["browInnerUp"] = vec(inner, (0.0, 0.55, 0.02))
    outer_l = skin_only(_gauss(v, (4.6, 5.8, 8.4), (1.1, 1.0, 1.3)))
    outer_r = skin_only(_gauss(v, (-4.6, 5.8, 8.4), (1.1, 1.0, 1.3)))
    shapes["browOuterUp_L"] = vec(outer_l, (0.0, 0.50, 0.0))
    shapes["browOuterUp_R"] = vec(outer_r, (0.0, 0.50, 0.0))

    for side, tag in ((1.0, "L"), (-1.0, "R")):
        shapes[f"eyeBlink_{tag}"] = np.where(on_skin[:, None], _blink_delta(v, side), 0.0)
    return shapes


# ---------------------------------------------------------------------------------------------
# landmarks
# ---------------------------------------------------------------------------------------------


def _nearest(v: np.ndarray, candidates: np.ndarray, target_xy: tuple[float, float]) -> int:
    c = np.nonzero(candidates)[0]
    d = np.hypot(v[c, 0] - target_xy[0], v[c, 1] - target_xy[1])
    return int(c[np.argmin(d)])


def _landmarks(v: np.ndarray, skin: _Skin, skin_idx: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """The 68 iBUG landmark vertices (image-left is the subject's right, i.e. -x)."""
    n = len(v)
    on_skin = np.zeros(n, dtype=bool)
    on_skin[skin_idx] = True
    neck = np.zeros(n, dtype=bool)
    neck[skin_idx] = skin.neck
    lower = np.zeros(n, dtype=bool)
    lower[skin_idx] = skin.lower_lip_side
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    lm = np.zeros(68, dtype=np.int64)

    # jaw 0-16: the face outline seen from the front, from the right ear round the chin
    centre = np.array([0.0, 0.9])
    ang = np.degrees(np.arctan2(y - centre[1], x - centre[0])) % 360.0
    rad = np.hypot(x - centre[0], y - centre[1])
    for k, a in enumerate(np.linspace(157.0, 383.0, 17)):
        a = a % 360.0
        # at the sides the outline is the silhouette; round the chin it is where the front of
        # the chin turns under, not the underside of the jaw further back
        min_nz = -0.25 + 0.6 * max(0.0, -np.sin(np.radians(a)))
        face = on_skin & ~neck & (z > 1.0) & (normals[:, 2] > min_nz)
        close = face & (np.abs(((ang - a) + 180.0) % 360.0 - 180.0) < 2.0)
        idx = np.nonzero(close)[0]
        lm[k] = idx[np.argmax(rad[idx])]

    # brows 17-26: along the brow's middle line, outer to inner on the right then inner to outer
    front = on_skin & (z > 6.0)
    brow_pts = [(5.75, 5.25), (4.85, 5.9), (3.75, 6.2), (2.45, 6.15), (1.2, 5.85)]
    for k, (bx, by) in enumerate(brow_pts):
        lm[17 + k] = _nearest(v, front, (-bx, by))
        lm[26 - k] = _nearest(v, front, (bx, by))

    # nose: bridge 27-30 on the mid-sagittal column, tip the most forward; base 31-35
    col = skin.centre_column
    col_v = v[col]
    nose_col = col[(col_v[:, 1] > -0.5) & (col_v[:, 1] < 4.5)]
    tip = int(nose_col[np.argmax(v[nose_col, 2])])
    nasion_y = 3.65
    for k, t in enumerate((0.0, 1.0 / 3.0, 2.0 / 3.0)):
        target = nasion_y + t * (v[tip, 1] - nasion_y)
        lm[27 + k] = int(nose_col[np.argmin(np.abs(v[nose_col, 1] - target))])
    lm[30] = tip
    nose_base = on_skin & (z > 9.5)
    for k, nx in enumerate((-1.2, -0.6, 0.0, 0.6, 1.2)):
        lm[31 + k] = _nearest(v, nose_base, (nx, -1.05 if abs(nx) < 1.0 else -0.95))

    # eyes 36-47: corners and two points on each lid margin
    for side, first in ((-1.0, 36), (1.0, 42)):
        ex = side * EYE_CENTRE_X
        dx, dy = x - ex, y - EYE_CENTRE_Y
        y_up, y_lo, inside = _fissure(dx, dy, side)
        near_eye = on_skin & (np.hypot(dx, dy) < 2.0) & (z > EYE_CENTRE_Z)
        outer_q, inner_q = -1.0, 1.0
        if side > 0:
            outer_q, inner_q = 1.0, -1.0
        # iBUG order per eye: the right eye starts at its outer corner, the left at its inner one
        qs = [outer_q, outer_q * 0.38, inner_q * 0.30, inner_q, inner_q * 0.30, outer_q * 0.38]
        if side > 0:
            qs = [inner_q, inner_q * 0.30, outer_q * 0.38, outer_q, outer_q * 0.38, inner_q * 0.30]
        for k, q in enumerate(qs):
            qx = np.array([q * FISSURE_HALF_WIDTH * 0.97])
            u, lo_, _ = _fissure(qx, np.zeros(1), side)
            if k in (0, 3):
                target_y = float(u[0])
                cand = near_eye
            elif k in (1, 2):
                target_y = float(u[0]) + 0.03
                cand = near_eye & (inside < 0) & (dy > 0)
            else:
                target_y = float(lo_[0]) - 0.03
                cand = near_eye & (inside < 0) & (dy < 0)
            lm[first + k] = _nearest(v, cand, (ex + float(qx[0]), EYE_CENTRE_Y + target_y))

    # lips: outer 48-59 on the vermilion border, inner 60-67 on the slit
    seam_u = skin_idx[skin.seam_upper]
    seam_l = skin_idx[skin.seam_lower]
    corner_r, corner_l = skin_idx[skin.corners[0]], skin_idx[skin.corners[1]]
    mouth = on_skin & (z > 7.5)
    lm[48] = _nearest(v, mouth, (-MOUTH_HALF_WIDTH - 0.12, MOUTH_Y - 0.05))
    lm[54] = _nearest(v, mouth, (MOUTH_HALF_WIDTH + 0.12, MOUTH_Y - 0.05))
    for k, ox in enumerate((-1.65, -0.62, 0.0, 0.62, 1.65)):
        lm[49 + k] = _nearest(v, mouth & ~lower, (ox, MOUTH_Y + float(_upper_vermilion(np.array([ox]))[0])))
    for k, ox in enumerate((1.6, 0.8, 0.0, -0.8, -1.6)):
        lm[55 + k] = _nearest(v, mouth & lower, (ox, MOUTH_Y - float(_lower_vermilion(np.array([ox]))[0])))
    lm[60], lm[64] = corner_r, corner_l
    for k, ox in enumerate((-1.0, 0.0, 1.0)):
        lm[61 + k] = seam_u[np.argmin(np.abs(v[seam_u, 0] - ox))]
        lm[65 + k] = seam_l[np.argmin(np.abs(v[seam_l, 0] + ox))]
    return lm


# ---------------------------------------------------------------------------------------------
# putting it together
# ---------------------------------------------------------------------------------------------


def _vertex_normals(v: np.ndarray, tris: np.ndarray) -> np.ndarray:
    fn = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, tris[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-12)


def _snap_lip_borders(skin: _Skin) -> np.ndarray:
    """Move, in each grid column over the mouth, the vertex nearest each vermilion border onto
    it, and return the vertices on or inside the red of the lips (before sculpting)."""
    v = skin.vertices
    n_grid = len(skin.theta) - len(skin.seam_lower) - 2
    grid = np.arange(len(v)) < n_grid
    red = np.zeros(len(v), dtype=bool)
    for t in np.unique(skin.theta[:n_grid][np.abs(skin.theta[:n_grid]) < 40.0]):
        col = np.nonzero(grid & (skin.theta == t) & (v[:, 2] > 8.0))[0]
        xs = v[col, 0]
        if col.size == 0 or np.abs(xs).min() >= MOUTH_HALF_WIDTH - 0.05:
            continue
        x0 = float(xs[np.argmin(np.abs(v[col, 1] - MOUTH_Y))])
        for border, sign in (
            (float(_upper_vermilion(np.array([x0]))[0]), 1.0),
            (float(_lower_vermilion(np.array([x0]))[0]), -1.0),
        ):
            if border <= 0.05:
                continue
            target = MOUTH_Y + sign * border
            k = col[np.argmin(np.abs(v[col, 1] - target))]
            v[k, 1] = target
            inside = col[(sign * (v[col, 1] - MOUTH_Y) >= -1e-6) & (sign * (v[col, 1] - target) <= 1e-6)]
            red[inside] = True
    red[skin.seam_lower] = red[skin.seam_upper]
    v[skin.seam_lower] = v[skin.seam_upper]
    return red


def _brow_band(bx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper edge (y, cm) of a brow at distance ``bx`` from the mid-line: an arch that
    peaks two thirds of the way out and thins towards its tail."""
    t = np.clip((bx - 1.0) / 5.0, 0.0, 1.0)
    centre = 5.85 + 0.45 * np.sin(np.pi * t**0.8) - 0.25 * _smoothstep(4.5, 6.0, bx)
    half = 0.34 - 0.16 * t
    return centre - half, centre + half


def _snap_brows(skin: _Skin) -> np.ndarray:
    """Snap, per grid column over each brow, the vertices nearest its two edges onto them and
    return the vertices on or inside the brows, so the brows have clean outlines."""
    v = skin.vertices
    n_grid = len(skin.theta) - len(skin.seam_lower) - 2
    inside = np.zeros(len(v), dtype=bool)
    grid = np.arange(len(v)) < n_grid
    for t in np.unique(skin.theta[:n_grid][np.abs(skin.theta[:n_grid]) < 45.0]):
        col = np.nonzero(grid & (skin.theta == t) & (v[:, 2] > 6.0) & (v[:, 1] > 4.0) & (v[:, 1] < 8.0))[0]
        if col.size == 0:
            continue
        bx = float(np.abs(v[col, 0]).mean())
        if not 0.95 < bx < 6.0:
            continue
        lo, hi = (float(e[0]) for e in _brow_band(np.array([bx])))
        taken: set[int] = set()
        for edge in (lo, hi):
            order = np.argsort(np.abs(v[col, 1] - edge))
            k = next(int(c) for c in col[order] if int(c) not in taken)
            taken.add(k)
            v[k, 1] = edge
        inside[col[(v[col, 1] >= lo - 1e-6) & (v[col, 1] <= hi + 1e-6)]] = True
    return inside


def _skin_materials(tris: np.ndarray, red: np.ndarray, brows: np.ndarray) -> np.ndarray:
    """Lips and brows painted on the skin's triangles from their vertex masks."""
    mat = np.full(len(tris), _MAT["skin"])
    mat[red[tris].all(axis=1)] = _MAT["lips"]
    mat[brows[tris].all(axis=1)] = _MAT["brows"]
    return mat


def build_default_head() -> Head:
    """Build the default head from scratch (about 20 s); deterministic."""
    skin = _build_skin()
    _sculpt_eyes(skin)
    red = _snap_lip_borders(skin)
    brows = _snap_brows(skin)
    _sculpt_lips(skin)
    mesh = _Mesh()
    skin_mat = _skin_materials(skin.triangles, red, brows)
    skin_idx = mesh.add("skin", skin.vertices, skin.triangles, skin_mat)
    lining = _add_lip_lining(mesh, skin, skin_idx)
    _add_eyeballs(mesh)
    centre_seam = skin.seam_upper[np.argmin(np.abs(skin.vertices[skin.seam_upper, 0]))]
    _add_mouth(mesh, float(skin.vertices[centre_seam, 2]))
    _add_ears(mesh)
    verts, tris, face_mat = mesh.arrays()

    fields = _skin_fields(skin)
    jaw_weight = np.zeros(len(verts))
    jaw_weight[skin_idx] = fields.jaw
    rigid_jaw = np.zeros(len(verts), dtype=bool)
    for name in ("teeth_lower", "gums_lower", "tongue"):
        rigid_jaw[mesh.parts[name]] = True
    jaw_weight[rigid_jaw] = 1.0
    bag = mesh.parts["mouth_bag"]
    jaw_weight[bag] = _smoothstep(MOUTH_Y + 0.4, MOUTH_Y - 0.6, verts[bag, 1])

    shapes = _blendshapes(verts, skin_idx, fields, rigid_jaw, jaw_weight)
    deltas = np.stack([shapes[name] for name in BLENDSHAPE_NAMES]).astype(np.float32)
    for tag in ("upper", "lower"):
        deltas[:, lining[f"{tag}_index"]] = deltas[:, skin_idx[lining[tag]]]
    normals = _vertex_normals(verts, tris)
    landmarks = _landmarks(verts, skin, skin_idx, normals)
    return Head(
        name="default head",
        neutral=verts.astype(np.float32),
        triangles=tris.astype(np.int32),
        blendshape_names=BLENDSHAPE_NAMES,
        deltas=deltas,
        landmark_vertices=landmarks,
        face_material=face_mat.astype(np.int16),
        materials=MATERIALS,
        uv=None,
        source="lipsync_studio.data.default_head_builder",
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Generate the bundled default head (npz).")
    parser.add_argument("-o", "--output", type=Path, required=True, help="where to write the .npz")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    head = build_default_head()
    path = save_npz_head(head, args.output)
    log.info(
        "wrote %s: %d vertices, %d triangles, %d blendshapes, %.2f MB",
        path,
        head.n_vertices,
        len(head.triangles),
        head.n_blendshapes,
        path.stat().st_size / 1e6,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
