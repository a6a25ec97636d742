"""The implicit skin solid: a smooth union of ellipsoids (cranium, face, jaw, chin, nose,
cheekbones, brow ridge), a neck and carved eye sockets, ray-cast from a point behind the mouth
and relaxed onto the surface."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from lipsync_studio.headgen.anatomy import (
    EYE_CENTRE_X,
    EYE_CENTRE_Y,
    EYE_CENTRE_Z,
    LID_DEPTH,
    LID_RADII,
    hairline,
)
from lipsync_studio.headgen.geometry import ellipsoid, smax, smin, smoothstep

JAW_FLOOR_SLOPE = 0.25
"""How much (cm per cm back) the floor under the jaw rises from the chin towards the jaw angles."""

JAW_FLOOR_CHIN = (9.0, -7.35)
"""(z, y) in cm where the floor under the jaw passes below the chin."""

NECK_FILLET = 0.9
"""Fillet (cm) where the floor under the jaw meets the neck: small, so the two read as planes."""

TORSO_CENTRE = (0.0, -19.8, -1.2)
TORSO_RADII = (16.0, 5.6, 6.8)
"""Centre and half-axes (cm) of the ellipsoid the shoulders and upper chest are cut from."""

BUST_BOTTOM = -23.5
"""Height (cm) of the flat cut under the bust."""


def bust_edge(theta: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Points (C, 3) of the bust's bottom edge (the torso ellipsoid cut by the flat bottom) at
    azimuths ``theta`` (C,) in degrees, seen from ``origin`` (3,)."""
    s = np.sqrt(1.0 - ((BUST_BOTTOM - TORSO_CENTRE[1]) / TORSO_RADII[1]) ** 2)
    a, b = TORSO_RADII[0] * s, TORSO_RADII[2] * s
    sin, cos = np.sin(np.radians(theta)), np.cos(np.radians(theta))
    x0, z0 = TORSO_CENTRE[0] - origin[0], TORSO_CENTRE[2] - origin[2]
    # where the horizontal ray from the origin's axis meets the cut's ellipse
    qa = (sin / a) ** 2 + (cos / b) ** 2
    qb = -2.0 * (sin * x0 / a**2 + cos * z0 / b**2)
    qc = (x0 / a) ** 2 + (z0 / b) ** 2 - 1.0
    t = (-qb + np.sqrt(qb**2 - 4.0 * qa * qc)) / (2.0 * qa)
    return np.stack([origin[0] + t * sin, np.full_like(t, BUST_BOTTOM), origin[2] + t * cos], axis=1)


def jaw_floor(p: np.ndarray) -> np.ndarray:
    """Signed distance to the half-space above the floor under the jaw (negative above), (...,)."""
    z0, y0 = JAW_FLOOR_CHIN
    floor = y0 + JAW_FLOOR_SLOPE * (z0 - p[..., 2])
    return (floor - p[..., 1]) / np.hypot(1.0, JAW_FLOOR_SLOPE)


def mandible(p: np.ndarray, *, half_width: float = 5.1, front: float = 8.4, back: float = -0.2) -> np.ndarray:
    """The jaw's body: a squared U seen from above, from the chin back to the jaw angles below
    the ears, cut off behind by the ramus (leaning back as it rises), above the mouth and
    below by the floor under the jaw; signed distance about in cm (...,)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    zc = 0.3
    az = front - zc
    ax, e = half_width, 3.0
    ux, uz = np.abs(x) / ax, (z - zc) / az
    u = ux**e + uz**2
    grad = np.hypot(e * ux ** (e - 1.0) / ax, 2.0 * uz / az)
    d = (u - 1.0) / np.maximum(grad, 1e-6)
    ramus = back - 0.25 * (y + 5.0) - z
    top = y + 1.8
    return smax(smax(smax(d, ramus, 0.8), top, 1.5), jaw_floor(p), 0.7)


def face_parts(p: np.ndarray) -> dict[str, np.ndarray]:
    """Signed distances of the primitives of the skin solid at points p (..., 3)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    # The lower face narrows towards the chin: evaluate the face ellipsoid in x-stretched space.
    taper = 1.0 - 0.36 * smoothstep(0.0, -8.5, y)
    pf = np.stack([x / taper, y, z], axis=-1)
    parts = {
        "cranium": ellipsoid(p, (0.0, 5.0, -0.4), (7.3, 9.3, 10.0)),
        "face": ellipsoid(pf, (0.0, -0.4, 2.6), (6.3, 7.2, 7.9)),
        "jaw": ellipsoid(pf, (0.0, -4.4, 4.2), (4.7, 2.6, 5.5)),
        "chin": ellipsoid(p, (0.0, -6.0, 8.2), (2.6, 1.7, 1.7)),
        "mandible": mandible(p),
        "muzzle": ellipsoid(p, (0.0, -2.9, 7.9), (3.3, 2.9, 3.2)),
        "cheek_l": ellipsoid(p, (4.4, 1.2, 6.6), (2.2, 2.0, 2.2)),
        "cheek_r": ellipsoid(p, (-4.4, 1.2, 6.6), (2.2, 2.0, 2.2)),
        # the fuller cheeks of a young face, below the cheekbones
        "cheek_fat_l": ellipsoid(p, (3.3, -2.0, 7.0), (2.3, 2.0, 2.2)),
        "cheek_fat_r": ellipsoid(p, (-3.3, -2.0, 7.0), (2.3, 2.0, 2.2)),
        "brow": ellipsoid(p, (0.0, 5.7, 7.6), (5.6, 1.6, 2.6)),
        "nose_bridge": ellipsoid(
            np.stack(
                [x, (y - 1.7) * 0.94 - (z - 11.05) * 0.34, (y - 1.7) * 0.34 + (z - 11.05) * 0.94], axis=-1
            ),
            (0.0, 0.0, 0.0),
            (0.72, 2.55, 1.0),
        ),
        "nose_tip": ellipsoid(p, (0.0, 0.2, 11.75), (0.84, 0.74, 0.8)),
        "ala_l": ellipsoid(p, (0.9, -0.4, 10.75), (0.6, 0.46, 0.72)),
        "ala_r": ellipsoid(p, (-0.9, -0.4, 10.75), (0.6, 0.46, 0.72)),
        # the neck leans forward a little as it rises, and narrows below the jaw
        "neck": np.maximum(
            np.hypot(x / 4.5, (z + 1.0 - 0.12 * (y + 8.0)) / 4.5) * 4.5 - 4.5,
            np.maximum(y - 0.5, -(y + 20.0)),
        ),
        # shoulders and upper chest, cut flat below as a bust is
        "torso": np.maximum(ellipsoid(p, TORSO_CENTRE, TORSO_RADII), BUST_BOTTOM - y),
        # the lids' own surface (sculpt.eye_surface_z outside the fissure): the skin round each
        # eye rises to meet it, so the lids do not stand off the face on a dark rim
        "orbit_l": ellipsoid(p, (EYE_CENTRE_X, EYE_CENTRE_Y, EYE_CENTRE_Z), (*LID_RADII, LID_DEPTH)),
        "orbit_r": ellipsoid(p, (-EYE_CENTRE_X, EYE_CENTRE_Y, EYE_CENTRE_Z), (*LID_RADII, LID_DEPTH)),
    }
    return parts


def skin_field(p: np.ndarray) -> np.ndarray:
    """The skin solid: negative inside, about a signed distance in cm, for p (..., 3)."""
    d = face_parts(p)
    lower = smin(d["face"], d["mandible"], 1.2)
    lower = smin(lower, d["jaw"], 1.5)
    lower = smin(lower, d["chin"], 1.2)
    lower = smin(lower, d["muzzle"], 1.0)
    lower = smin(lower, smin(d["cheek_fat_l"], d["cheek_fat_r"], 0.1), 1.6)
    # the lower face ends on the floor under the jaw, so it cannot hang over the neck
    lower = smax(lower, jaw_floor(p), 0.9)
    f = smin(d["cranium"], lower, 2.5)
    f = smin(f, smin(d["cheek_l"], d["cheek_r"], 0.1), 1.4)
    f = smin(f, d["brow"], 1.2)
    f = smin(f, smin(d["orbit_l"], d["orbit_r"], 0.1), 1.4)
    f = smin(f, d["nose_bridge"], 0.8)
    f = smin(f, d["nose_tip"], 0.6)
    f = smin(f, smin(d["ala_l"], d["ala_r"], 0.1), 0.8)
    f = smin(f, smin(d["neck"], d["torso"], 3.2), NECK_FILLET)
    return f


def field_normal(p: np.ndarray, h: float = 1e-3) -> np.ndarray:
    g = np.zeros_like(p)
    for axis in range(3):
        e = np.zeros(3)
        e[axis] = h
        g[:, axis] = skin_field(p + e) - skin_field(p - e)
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)


def cast_rays(origin: np.ndarray, dirs: np.ndarray, *, r_max: float = 30.0, step: float = 0.04) -> np.ndarray:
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


def adjacency(n: int, tris: np.ndarray) -> sp.csr_matrix:
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    a = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(np.float64)
    return sp.csr_matrix(a)


def project_to_surface(p: np.ndarray, steps: int = 4) -> np.ndarray:
    for _ in range(steps):
        p = p - skin_field(p)[:, None] * field_normal(p)
    return p


def relax_onto_surface(
    verts: np.ndarray, tris: np.ndarray, fixed: np.ndarray, iterations: int = 20
) -> np.ndarray:
    """Even out a ray-cast mesh: Laplacian smoothing, each step projected back onto the skin.

    Ray casting cannot see under overhangs (nostrils, brow ridge); smoothing spreads the
    vertices over them and the projection keeps every vertex on the implicit surface.
    """
    a = adjacency(len(verts), tris)
    deg = np.asarray(a.sum(axis=1)).ravel()
    v = verts.copy()
    free = ~fixed
    for _ in range(iterations):
        mean = (a @ v) / deg[:, None]
        v[free] = v[free] + 0.6 * (mean[free] - v[free])
        v[free] = project_to_surface(v[free])
    return v


def graded_samples(lo: float, hi: float, density: Callable[[np.ndarray], np.ndarray], n: int) -> np.ndarray:
    """n samples in [lo, hi] spaced inversely to ``density`` (samples per degree)."""
    fine = np.linspace(lo, hi, 4001)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (density(fine[1:]) + density(fine[:-1])) * np.diff(fine))])
    return np.interp(np.linspace(0.0, cum[-1], n), cum, fine)


def theta_density(t: np.ndarray) -> np.ndarray:
    # the back of the head and the shoulders are smooth: most columns go to the face
    return 1.0 / 7.0 + (1.0 / 1.25 - 1.0 / 7.0) * smoothstep(68.0, 52.0, np.abs(t))


CHEEK_X = (3.4, 4.7)
CHEEK_Y = (-4.2, 1.6)
"""Where (|x|, y in cm) the cheeks are plain skin, clear of the mouth, the lids and the jaw line."""

BROWS_TOP = 7.5
"""Height (cm) above which the forehead is plain skin up to the hairline."""


def row_step(theta: float, phi: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Least spacing (degrees) between the grid rows kept at elevations ``phi`` (R,) in the
    column at azimuth ``theta``, whose rays meet the skin at ``points`` (R, 3): 0 keeps every
    row. The face (brows to chin, ear to ear) and the hairline keep all but the plain cheeks;
    the plain forehead, the hair, the underside of the jaw and the back of the head, where no
    camera looks as closely, keep fewer: the face's fine rows would only make thin slivers
    between the columns. Fewer rows on the smooth parts draw faster (each visible triangle costs
    set-up time) and shade the same."""
    a = abs(theta)
    behind = 0.0 if a < 95.0 else (2.0 if a < 115.0 else 4.0)
    above_line = points[:, 1] - hairline(points)
    forehead = (points[:, 1] > BROWS_TOP) & (above_line < -1.0)
    hair = above_line > 1.0
    # the cheeks between the mouth's corners and the jaw line are smooth: every second row
    x, y = np.abs(points[:, 0]), points[:, 1]
    cheek = (x > CHEEK_X[0]) & (x < CHEEK_X[1]) & (y > CHEEK_Y[0]) & (y < CHEEK_Y[1]) & (points[:, 2] > 0.0)
    step = np.where(forehead | (phi < -28.0), 2.0, np.where(cheek, 2.4, 0.0))
    return np.maximum(behind, np.where(hair, 3.0, step))


def phi_density(p: np.ndarray) -> np.ndarray:
    # the face, up to the hairline
    face = smoothstep(-48.0, -36.0, p) * smoothstep(74.0, 62.0, p)
    return 1.0 / 5.0 + (1.0 / 1.2 - 1.0 / 5.0) * face
