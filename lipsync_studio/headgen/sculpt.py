"""Lips and eyes sculpted on the skin: the vermilion borders, and the lids laid on an ellipsoid
in front of each eyeball, recessed inside the almond-shaped fissure."""

from __future__ import annotations

import numpy as np

from lipsync_studio.headgen.anatomy import (
    EYE_CENTRE_X,
    EYE_CENTRE_Y,
    EYE_CENTRE_Z,
    FISSURE_HALF_WIDTH,
    FISSURE_LOWER,
    FISSURE_UPPER,
    LID_DEPTH,
    LID_RADII,
    MOUTH_HALF_WIDTH,
    MOUTH_Y,
    lower_vermilion,
    upper_vermilion,
)
from lipsync_studio.headgen.geometry import pick, smoothstep
from lipsync_studio.headgen.mesh import Skin
from lipsync_studio.headgen.skin_solid import field_normal


def sculpt_lips(skin: Skin) -> None:
    """Lip volume, the slit's crease, philtrum and mentolabial sulcus, along the surface normal."""
    v = skin.vertices
    x, my = v[:, 0], v[:, 1] - MOUTH_Y
    front = smoothstep(6.0, 8.0, v[:, 2])
    upper = ~skin.lower_lip_side
    env = np.clip(1.0 - (x / MOUTH_HALF_WIDTH) ** 2, 0.0, 1.0) ** 0.6
    hu = np.maximum(upper_vermilion(x), 1e-3)
    hl = np.maximum(lower_vermilion(x), 1e-3)
    tu = np.clip(my / hu, 0.0, 1.0)
    tl = np.clip(-my / hl, 0.0, 1.0)
    bulge = np.where(upper & (my >= 0), 0.30 * np.sin(np.pi * tu**0.8) ** 0.6, 0.0)
    bulge += np.where(~upper & (my <= 0), 0.36 * np.sin(np.pi * tl**0.75) ** 0.6, 0.0)
    corner = np.exp(-((np.maximum(np.abs(x) - MOUTH_HALF_WIDTH, 0.0) / 0.35) ** 2))
    crease = 0.20 * np.exp(-((my / 0.16) ** 2)) * corner * (np.abs(x) < MOUTH_HALF_WIDTH + 0.8)
    philtrum = -0.07 * np.exp(-((x / 0.28) ** 2)) * smoothstep(0.7, 1.0, my) * smoothstep(2.3, 1.8, my)
    sulcus = -0.16 * np.exp(-(((my + 1.75) / 0.4) ** 2)) * np.exp(-((x / 1.9) ** 2))
    disp = (bulge * env - crease + philtrum + sulcus) * front
    v += field_normal(v) * disp[:, None]
    seam = skin.seam_upper
    v[skin.seam_lower] = v[seam]


def fissure(dx: np.ndarray, dy: np.ndarray, side: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


_RECESS_DEPTH = 0.25


def eye_surface_z(dx: np.ndarray, dy: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Depth (relative to the eye centre) of the lid skin: in front of the eyeball outside the
    fissure, behind it inside, with a short smooth wall that forms the lid margin."""
    rho2 = (dx / LID_RADII[0]) ** 2 + (dy / LID_RADII[1]) ** 2
    depth = LID_DEPTH + (_RECESS_DEPTH - LID_DEPTH) * smoothstep(-0.05, 0.07, inside)
    return depth * np.sqrt(np.clip(1.0 - rho2, 0.02, None))


def eye_region(v: np.ndarray, side: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ex = side * EYE_CENTRE_X
    dx, dy = v[:, 0] - ex, v[:, 1] - EYE_CENTRE_Y
    rho = np.sqrt((dx / LID_RADII[0]) ** 2 + (dy / LID_RADII[1]) ** 2)
    blend = smoothstep(1.0, 0.62, rho) * (v[:, 2] > EYE_CENTRE_Z - 1.0)
    return dx, dy, blend


def _snap_eye_margins(skin: Skin) -> None:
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
            if col.size < 2:
                continue
            dx = v[col, 0] - side * EYE_CENTRE_X
            dy = v[col, 1] - EYE_CENTRE_Y
            y_up, y_lo, _ = fissure(dx, dy, side)
            free = np.ones(col.size, dtype=bool)
            for margin in (y_up, y_lo):
                k = pick(free, np.abs(dy - margin)[free])
                free[k] = False
                v[col[k], 1] = EYE_CENTRE_Y + margin[k]


def sculpt_eyes(skin: Skin) -> dict[str, np.ndarray]:
    """Lay the skin round each eye on the lid surface; return each side's blend weight."""
    _snap_eye_margins(skin)
    v = skin.vertices
    out = {}
    for side, tag in ((1.0, "L"), (-1.0, "R")):
        dx, dy, blend = eye_region(v, side)
        _, _, inside = fissure(dx, dy, side)
        z_eye = EYE_CENTRE_Z + eye_surface_z(dx, dy, inside)
        # Towards the rim the lid surface gives way to the skin wherever the skin stands in
        # front of it, so the lids do not sit in a groove that reads as a dark ring.
        rho = np.sqrt((dx / LID_RADII[0]) ** 2 + (dy / LID_RADII[1]) ** 2)
        z_eye = z_eye + smoothstep(0.25, 0.8, rho) * np.maximum(v[:, 2] - z_eye, 0.0)
        v[:, 2] = v[:, 2] + blend * (z_eye - v[:, 2])
        out[tag] = blend
    return out
