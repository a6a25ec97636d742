"""From a head's channels to the names live receivers know: ARKit (in any casing) and VRM presets.

A head names its blendshapes its own way (``mouthSmile_L``); ``name_map.arkit_name`` gives the
ARKit name each stands for. :class:`ArkitMix` turns a frame of head weights into ARKit weights
with one matrix product (several channels on one ARKit name are merged by their mean, as the
exporters merge them), so the per-frame cost stays a few microseconds.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lipsync_studio.errors import ParameterError
from lipsync_studio.io.export.name_map import arkit_name

ARFACEANCHOR_ORDER: tuple[str, ...] = (
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft",
    "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight", "eyeLookOutRight", "eyeLookUpRight",
    "eyeSquintRight", "eyeWideRight",
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight",
    "mouthDimpleLeft", "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight",
    "mouthRollLower", "mouthRollUpper", "mouthShrugLower", "mouthShrugUpper",
    "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft", "mouthLowerDownRight",
    "mouthUpperUpLeft", "mouthUpperUpRight",
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight", "tongueOut",
)  # fmt: skip
"""The 52 ARKit shapes in the order of Apple's ``ARFaceAnchor.BlendShapeLocation`` list, which
is the order of Unreal's ``EARFaceBlendShape`` and so of a Live Link Face packet (jawLeft before
jawRight and mouthLeft before mouthRight, unlike the CSV's ``ARKIT_52``)."""

VRM_PRESETS: dict[str, dict[str, float]] = {
    "A": {"jawOpen": 1.0, "mouthFunnel": -0.5, "mouthPucker": -0.5},
    "I": {"mouthStretchLeft": 0.5, "mouthStretchRight": 0.5, "mouthSmileLeft": 0.25,
          "mouthSmileRight": 0.25, "jawOpen": -0.5},
    "U": {"mouthPucker": 1.0, "jawOpen": -0.25},
    "E": {"mouthStretchLeft": 0.5, "mouthStretchRight": 0.5, "mouthLowerDownLeft": 0.25,
          "mouthLowerDownRight": 0.25, "mouthPucker": -0.5},
    "O": {"mouthFunnel": 1.0, "jawOpen": 0.25, "mouthStretchLeft": -0.25, "mouthStretchRight": -0.25},
    "Blink": {"eyeBlinkLeft": 0.5, "eyeBlinkRight": 0.5},
}  # fmt: skip
"""VRM 0.x expression presets as clipped linear mixes of ARKit weights: an open jaw reads as A,
spread lips as I or E (E with the lower lip down), rounded lips as U (pucker) or O (funnel), and
Blink is the mean of the two lids. A heuristic for avatars without perfect-sync shapes, not a
viseme classifier."""


def cased(name: str, casing: str) -> str:
    """``jawOpen`` as ``casing`` spells it: "arkit" jawOpen, "pascal" JawOpen, "lower" jawopen."""
    if casing == "pascal":
        return name[:1].upper() + name[1:]
    if casing == "lower":
        return name.lower()
    return name


class ArkitMix:
    """Head weights -> ARKit weights, for one head's channels.

    Parameters
    ----------
    channel_names : the head's channels (``Pipeline.names``), [len C]

    Attributes
    ----------
    names : the ARKit names the channels reach, in ``ARFACEANCHOR_ORDER``, [len A]
    matrix : np.ndarray [shape=(A, C)], the mean over the channels of each name

    Raises
    ------
    ParameterError
        when no channel has an ARKit name (nothing a receiver could use).
    """

    def __init__(self, channel_names: Sequence[str]) -> None:
        channels = tuple(channel_names)
        arkit = [arkit_name(n) for n in channels]
        self.channel_names = channels
        self.names: tuple[str, ...] = tuple(n for n in ARFACEANCHOR_ORDER if n in arkit)
        if not self.names:
            shown = ", ".join(channels[:5]) or "none"
            raise ParameterError(
                f"none of the head's channels ({shown}) has an ARKit name, so a live receiver "
                "could not use them; use a head with ARKit-named blendshapes"
            )
        self.matrix = np.zeros((len(self.names), len(channels)))
        for row, name in enumerate(self.names):
            cols = [c for c, a in enumerate(arkit) if a == name]
            self.matrix[row, cols] = 1.0 / len(cols)

    def __call__(self, weights: np.ndarray) -> np.ndarray:
        """ARKit weights [shape=(A,)] in [0, 1] from head weights [shape=(C,)]."""
        return np.clip(self.matrix @ weights, 0.0, 1.0)

    def in_order(self, order: Sequence[str]) -> np.ndarray:
        """A (len(order), C) matrix giving ARKit weights in ``order``; names no channel reaches
        are rows of zeros."""
        rows = {n: i for i, n in enumerate(self.names)}
        out = np.zeros((len(order), self.matrix.shape[1]))
        for k, name in enumerate(order):
            if name in rows:
                out[k] = self.matrix[rows[name]]
        return out


def vrm_matrix(mix: ArkitMix) -> tuple[tuple[str, ...], np.ndarray]:
    """The VRM preset names and a (6, C) matrix from head weights to them (clip the product)."""
    arkit_rows = mix.in_order(ARFACEANCHOR_ORDER)
    index = {n: i for i, n in enumerate(ARFACEANCHOR_ORDER)}
    names = tuple(VRM_PRESETS)
    out = np.zeros((len(names), arkit_rows.shape[1]))
    for k, name in enumerate(names):
        for arkit, gain in VRM_PRESETS[name].items():
            out[k] += gain * arkit_rows[index[arkit]]
    return names, out
