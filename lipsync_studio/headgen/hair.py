"""The hair: a close clay cap raised a little off the cranium, and the brows painted in soft
bands that fade into the skin."""

from __future__ import annotations

import numpy as np

from lipsync_studio.headgen.geometry import smoothstep
from lipsync_studio.headgen.mesh import Skin
from lipsync_studio.headgen.skin_solid import field_normal

HAIRLINE_FRONT = 12.2
"""Height (cm) of the hairline above the forehead: a brow-to-nose-base third above the brows,
less the cap's own thickness, so the upper third of the face matches the other two."""

_CAP_THICKNESS = 0.38

# Hairline height (cm) against the azimuth round the head (degrees from the front): down at the
# temples, over the ears, and to the nape behind.
_AZIMUTH = np.array([0.0, 22.0, 55.0, 80.0, 100.0, 125.0, 150.0, 180.0])
_HEIGHT = np.array([HAIRLINE_FRONT, HAIRLINE_FRONT - 0.5, 8.4, 6.3, 6.0, 3.0, -1.5, -2.5])


def hairline(v: np.ndarray) -> np.ndarray:
    """Height of the hairline (cm) at the azimuth of each point of v (N, 3)."""
    azimuth = np.degrees(np.abs(np.arctan2(v[:, 0], v[:, 2] + 0.5)))
    return np.interp(azimuth, _AZIMUTH, _HEIGHT)


def raise_hair(skin: Skin) -> np.ndarray:
    """Raise the cap off the cranium along the surface normal; returns each vertex's hair
    cover in [0, 1] (1 under the cap, 0 on bare skin)."""
    v = skin.vertices
    cover = smoothstep(-0.15, 0.45, v[:, 1] - hairline(v))
    v += field_normal(v) * (_CAP_THICKNESS * cover)[:, None]
    v[skin.seam_lower] = v[skin.seam_upper]
    return cover


def brow_band(bx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre line and half height (cm) of a brow at distance ``bx`` from the mid-line: an arch
    that peaks two thirds of the way out and thins towards its tail."""
    t = np.clip((bx - 1.0) / 5.0, 0.0, 1.0)
    centre = 5.85 + 0.45 * np.sin(np.pi * t**0.8) - 0.25 * smoothstep(4.5, 6.0, bx)
    half = 0.36 - 0.17 * t
    return centre, half


def brow_density(v: np.ndarray) -> np.ndarray:
    """How much brow covers each vertex, in [0, 1]: full along the band's middle, fading over
    about its own half height above and below, and at the head and the tail."""
    bx = np.abs(v[:, 0])
    centre, half = brow_band(bx)
    across = np.abs(v[:, 1] - centre) / half
    density = smoothstep(1.6, 0.6, across) * smoothstep(0.9, 1.7, bx) * smoothstep(6.2, 5.2, bx)
    return density * (v[:, 2] > 6.0)
