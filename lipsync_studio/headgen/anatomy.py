"""The default head's fixed choices: its 39 blendshape names, the anatomy (cm) every part is
placed by, and its materials, one per kind."""

from __future__ import annotations

import numpy as np

from lipsync_studio.core.head import Material
from lipsync_studio.data.heads import KIND_COLORS, MATERIAL_KINDS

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


def upper_vermilion(x: np.ndarray) -> np.ndarray:
    """Height (cm) of the upper lip's red above the slit, with a Cupid's bow."""
    q = np.clip(np.abs(x) / MOUTH_HALF_WIDTH, 0.0, 1.0)
    bow = -0.10 * np.exp(-((x / 0.32) ** 2)) + 0.07 * np.exp(-(((np.abs(x) - 0.62) / 0.3) ** 2))
    return (0.80 * (1.0 - q**2) ** 0.5 + bow) * (q < 1.0)


def lower_vermilion(x: np.ndarray) -> np.ndarray:
    q = np.clip(np.abs(x) / (MOUTH_HALF_WIDTH - 0.1), 0.0, 1.0)
    return 0.98 * (1.0 - q**2) ** 0.55 * (q < 1.0)


EYE_CENTRE_X = 3.15


EYE_CENTRE_Y = 3.45


EYE_CENTRE_Z = 8.1


EYE_RADIUS = 1.22


FISSURE_HALF_WIDTH = 1.48


FISSURE_UPPER = 0.66


FISSURE_LOWER = 0.46


LID_RADII = (2.45, 2.05)
"""Frontal half-axes (cm) of the lids' surface round each eye, an ellipsoid about the eye's centre."""


LID_DEPTH = 1.45
"""How far (cm) in front of the eye's centre the closed lids' surface stands."""


JAW_HINGE = np.array([0.0, 2.4, -0.6])


JAW_OPEN_DEGREES = 16.0


HAIRLINE_FRONT = 12.2
"""Height (cm) of the hairline above the forehead: a brow-to-nose-base third above the brows,
less the cap's own thickness, so the upper third of the face matches the other two."""

# Hairline height (cm) against the azimuth round the head (degrees from the front): down at the
# temples, over the ears, and to the nape behind.
_AZIMUTH = np.array([0.0, 22.0, 55.0, 80.0, 100.0, 125.0, 150.0, 180.0])
_HEIGHT = np.array([HAIRLINE_FRONT, HAIRLINE_FRONT - 0.5, 8.4, 6.3, 6.0, 3.0, -1.5, -2.5])


def hairline(v: np.ndarray) -> np.ndarray:
    """Height of the hairline (cm) at the azimuth of each point of v (N, 3)."""
    azimuth = np.degrees(np.abs(np.arctan2(v[:, 0], v[:, 2] + 0.5)))
    return np.interp(azimuth, _AZIMUTH, _HEIGHT)


def _skin_towards(color: tuple[float, float, float], share: float) -> tuple[float, float, float]:
    skin = KIND_COLORS["skin"]
    r, g, b = ((1.0 - share) * s + share * c for s, c in zip(skin, color, strict=True))
    return (r, g, b)


BROW_COLOR = (0.12, 0.07, 0.045)


HAIR_COLOR = (0.10, 0.055, 0.035)


HAIR_BANDS: tuple[tuple[str, float], ...] = (("hair", 0.6), ("hair_edge", 0.25))
"""(material, least mean hair cover of a triangle): the hairline in two steps of colour."""


BROW_BANDS: tuple[tuple[str, float], ...] = (("brows", 0.72), ("brows_mid", 0.42), ("brows_edge", 0.16))
"""(material, least mean brow density of a triangle) from the brow's middle out: the brow is
painted in steps of colour between the brow's and the skin's, so it fades into the skin."""


MATERIALS: tuple[Material, ...] = (
    *(Material(kind, kind, BROW_COLOR if kind == "brows" else KIND_COLORS[kind]) for kind in MATERIAL_KINDS),
    Material("brows_mid", "brows", _skin_towards(BROW_COLOR, 0.62)),
    Material("brows_edge", "brows", _skin_towards(BROW_COLOR, 0.28)),
    # a clay cap, shaded as skin is
    Material("hair", "skin", HAIR_COLOR),
    Material("hair_edge", "skin", _skin_towards(HAIR_COLOR, 0.5)),
)


MAT = {m.name: i for i, m in enumerate(MATERIALS)}
