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


MAT = {m.kind: i for i, m in enumerate(MATERIALS)}
