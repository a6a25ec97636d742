"""Separate parts: eyeballs (sclera, iris and pupil caps), the mouth interior (bag, teeth on an
arch, gums, tongue), the lip lining that closes the lips onto the bag, and the ears."""

from __future__ import annotations

import numpy as np

from lipsync_studio.headgen.anatomy import (
    EYE_CENTRE_X,
    EYE_CENTRE_Y,
    EYE_CENTRE_Z,
    EYE_RADIUS,
    MAT,
    MOUTH_HALF_WIDTH,
    MOUTH_Y,
)
from lipsync_studio.headgen.geometry import gauss, rotation_y, smoothstep
from lipsync_studio.headgen.mesh import Mesh, Skin, uv_sphere


def add_eyeballs(mesh: Mesh) -> None:
    # the back of the eyeball is always inside the head: the rings past 105 degrees from the
    # front are left out, closed onto the back pole
    verts, tris, polar = uv_sphere(24, 32, last_ring=np.radians(105.0))
    centroid_polar = polar[tris].mean(axis=1)
    mat = np.where(
        centroid_polar < np.radians(11.0),
        MAT["pupil"],
        np.where(centroid_polar < np.radians(27.0), MAT["iris"], MAT["sclera"]),
    )
    for side, tag in ((1.0, "L"), (-1.0, "R")):
        centre = np.array([side * EYE_CENTRE_X, EYE_CENTRE_Y, EYE_CENTRE_Z])
        # a slight outward gaze keeps the irises parallel-looking on a convex face
        rot = rotation_y(side * 2.0)
        mesh.add(f"eyeball_{tag}", centre + (verts @ rot.T) * EYE_RADIUS, tris, mat)


def _superellipsoid(n_polar: int, n_azimuth: int, exponent: float) -> tuple[np.ndarray, np.ndarray]:
    verts, tris, _ = uv_sphere(n_polar, n_azimuth)
    return np.sign(verts) * np.abs(verts) ** exponent, tris


def add_mouth(mesh: Mesh, lip_z: float) -> None:
    y0 = MOUTH_Y
    teeth_front = lip_z - 0.72

    def arch_z(x: np.ndarray, front: float) -> np.ndarray:
        return front - 0.30 * x**2

    # the mouth bag, bent to follow the face and facing inward so its inside is what is drawn
    bag_v, bag_t = _superellipsoid(11, 20, 0.6)
    # its front lies behind the incisors: the lip lining closes the gap from the lips to it
    bag_v = bag_v * np.array([3.4, 2.0, 2.6])
    bag_v[:, 2] += lip_z - 1.25 - 2.6
    bag_v[:, 2] -= 0.22 * bag_v[:, 0] ** 2
    bag_v[:, 1] += y0 - 0.15
    mesh.add("mouth_bag", bag_v, bag_t[:, ::-1], MAT["mouth"])

    # the three teeth nearest the mid-line on each side are the ones seen closely; the ones
    # behind, mostly hidden by the cheeks, are coarser
    fine_tooth, coarse_tooth = _superellipsoid(6, 10, 0.45), _superellipsoid(4, 8, 0.45)
    widths = np.array([0.43, 0.36, 0.38, 0.36, 0.40, 0.48])
    for row, (top, bottom, front, scale) in {
        "upper": (y0 + 0.95, y0 - 0.22, teeth_front, 1.0),
        "lower": (y0 - 0.12, y0 - 0.95, teeth_front - 0.14, 0.9),
    }.items():
        parts_v, parts_t = [], []
        base = 0
        for side in (1.0, -1.0):
            s_along = 0.0
            for k, w in enumerate(widths * scale):
                tooth_v, tooth_t = fine_tooth if k < 3 else coarse_tooth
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
                t = t @ rotation_y(-yaw).T
                t += np.array([side * xc, 0.5 * (top + bottom), zc])
                parts_v.append(t)
                parts_t.append(tooth_t + base)
                base += len(t)
        mesh.add(f"teeth_{row}", np.concatenate(parts_v), np.concatenate(parts_t), MAT["teeth"])
        # gums: a horseshoe band swept along the arch above (below) the teeth
        xs = np.linspace(-2.4, 2.4, 25)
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
        mesh.add(f"gums_{row}", gv, gt_arr, MAT["gums"])

    tongue_v, tongue_t, _ = uv_sphere(9, 16)
    tongue_v = tongue_v * np.array([1.65, 0.45, 1.9])
    tongue_v[:, 1] = np.where(tongue_v[:, 1] < 0, tongue_v[:, 1] * 0.5, tongue_v[:, 1])
    tongue_v += np.array([0.0, y0 - 0.85, teeth_front - 2.05])
    mesh.add("tongue", tongue_v, tongue_t, MAT["tongue"])


_LINING_ROWS = ((0.15, 0.35), (0.60, 0.55), (1.45, 0.68), (1.70, 1.60), (1.80, 2.80))
"""(rise, depth) in cm of each row of the inner lip lining behind the slit."""


def add_lip_lining(mesh: Mesh, skin: Skin, skin_idx: np.ndarray) -> dict[str, np.ndarray]:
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
        mat = np.where(np.arange(len(tris_arr)) < 2 * (n_cols - 1), MAT["lips"], MAT["mouth"])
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


def add_ears(mesh: Mesh) -> None:
    verts, tris, _ = uv_sphere(18, 24)
    for side, tag in ((1.0, "L"), (-1.0, "R")):
        # from the brow's height down to the nose base's, as ears are
        v = verts * np.array([0.6, 3.2, 1.9])
        outer = v[:, 0] > 0
        # a rolled rim (the helix) round a hollow concha, the lobe left plain
        r = np.hypot(v[:, 1] / 3.2, v[:, 2] / 1.9)
        rim = np.exp(-(((r - 0.8) / 0.12) ** 2)) * smoothstep(-2.2, -1.0, v[:, 1])
        v[:, 0] += outer * 0.35 * rim
        v[:, 0] -= outer * 0.55 * gauss(v, (0.6, -0.1, 0.2), (1.0, 1.0, 0.7))
        v = v @ rotation_y(-26.0).T
        v[:, 0] *= side
        v += np.array([side * 7.05, 2.4, -0.9])
        t = tris if side > 0 else tris[:, ::-1]
        mesh.add(f"ear_{tag}", v, t, MAT["skin"])
