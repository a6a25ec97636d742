"""The hair: a close clay cap raised a little off the cranium, and the brows painted in soft
bands that fade into the skin."""

from __future__ import annotations

import numpy as np

from lipsync_studio.headgen.anatomy import hairline
from lipsync_studio.headgen.geometry import smoothstep
from lipsync_studio.headgen.mesh import Skin
from lipsync_studio.headgen.skin_solid import field_normal

_CAP_THICKNESS = 0.38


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
