"""The 68 landmark vertices in the iBUG 68-point layout; the paper's 2-D key shapes
(eq. 12-14) are their frontal projections."""

from __future__ import annotations

import numpy as np

from lipsync_studio.headgen.anatomy import (
    EYE_CENTRE_X,
    EYE_CENTRE_Y,
    EYE_CENTRE_Z,
    FISSURE_HALF_WIDTH,
    MOUTH_HALF_WIDTH,
    MOUTH_Y,
)
from lipsync_studio.headgen.geometry import pick
from lipsync_studio.headgen.mesh import Skin
from lipsync_studio.headgen.sculpt import fissure, lower_vermilion, upper_vermilion


def _nearest(v: np.ndarray, candidates: np.ndarray, target_xy: tuple[float, float]) -> int:
    """The candidate (a mask (N,)) whose frontal projection is nearest ``target_xy``."""
    c = np.nonzero(candidates)[0]
    return pick(c, np.hypot(v[c, 0] - target_xy[0], v[c, 1] - target_xy[1]))


def landmark_vertices(v: np.ndarray, skin: Skin, skin_idx: np.ndarray, normals: np.ndarray) -> np.ndarray:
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
        # and below the chin it is the chin's front, not the fillet where the floor under the
        # jaw meets the neck (which faces forward too)
        min_z = 1.0 + 5.0 * max(0.0, -np.sin(np.radians(a))) ** 4
        face = on_skin & ~neck & (z > min_z) & (normals[:, 2] > min_nz)
        close = face & (np.abs(((ang - a) + 180.0) % 360.0 - 180.0) < 2.0)
        idx = np.nonzero(close)[0]
        lm[k] = pick(idx, -rad[idx])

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
    tip = pick(nose_col, -v[nose_col, 2])
    nasion_y = 3.65
    for k, t in enumerate((0.0, 1.0 / 3.0, 2.0 / 3.0)):
        target = nasion_y + t * (v[tip, 1] - nasion_y)
        lm[27 + k] = pick(nose_col, np.abs(v[nose_col, 1] - target))
    lm[30] = tip
    nose_base = on_skin & (z > 9.5)
    for k, nx in enumerate((-1.2, -0.6, 0.0, 0.6, 1.2)):
        lm[31 + k] = _nearest(v, nose_base, (nx, -1.05 if abs(nx) < 1.0 else -0.95))

    # eyes 36-47: corners and two points on each lid margin
    for side, first in ((-1.0, 36), (1.0, 42)):
        ex = side * EYE_CENTRE_X
        dx, dy = x - ex, y - EYE_CENTRE_Y
        y_up, y_lo, inside = fissure(dx, dy, side)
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
            u, lo_, _ = fissure(qx, np.zeros(1), side)
            if k in (0, 3):
                target_y = float(u[0])
                cand = near_eye
            elif k in (1, 2):
                target_y = float(u[0]) + 0.03
                # the snapped margin vertices sit at inside == 0 up to rounding: the tolerance
                # keeps them whatever the rounding
                cand = near_eye & (inside < 0.02) & (dy > 0)
            else:
                target_y = float(lo_[0]) - 0.03
                cand = near_eye & (inside < 0.02) & (dy < 0)
            lm[first + k] = _nearest(v, cand, (ex + float(qx[0]), EYE_CENTRE_Y + target_y))

    # lips: outer 48-59 on the vermilion border, inner 60-67 on the slit
    seam_u = skin_idx[skin.seam_upper]
    seam_l = skin_idx[skin.seam_lower]
    corner_r, corner_l = skin_idx[skin.corners[0]], skin_idx[skin.corners[1]]
    mouth = on_skin & (z > 7.5)
    lm[48] = _nearest(v, mouth, (-MOUTH_HALF_WIDTH - 0.12, MOUTH_Y - 0.05))
    lm[54] = _nearest(v, mouth, (MOUTH_HALF_WIDTH + 0.12, MOUTH_Y - 0.05))
    for k, ox in enumerate((-1.65, -0.62, 0.0, 0.62, 1.65)):
        lm[49 + k] = _nearest(v, mouth & ~lower, (ox, MOUTH_Y + float(upper_vermilion(np.array([ox]))[0])))
    for k, ox in enumerate((1.6, 0.8, 0.0, -0.8, -1.6)):
        lm[55 + k] = _nearest(v, mouth & lower, (ox, MOUTH_Y - float(lower_vermilion(np.array([ox]))[0])))
    lm[60], lm[64] = corner_r, corner_l
    for k, ox in enumerate((-1.0, 0.0, 1.0)):
        lm[61 + k] = pick(seam_u, np.abs(v[seam_u, 0] - ox))
        lm[65 + k] = pick(seam_l, np.abs(v[seam_l, 0] + ox))
    return lm
