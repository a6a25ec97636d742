"""A weight track: what conversion produces and every exporter consumes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

TRACK_FORMAT = "lipsync-studio.weights"
TRACK_VERSION = 1


@dataclass(frozen=True)
class WeightTrack:
    """Blendshape weights over time.

    Attributes
    ----------
    fps : float, frames per second of ``weights`` and ``pca``
    names : tuple[str, ...] [len J], blendshape names
    weights : np.ndarray [shape=(T, J)], each in [0, 1]
    pca : np.ndarray [shape=(T, D)] or None, the visual PCA coefficients the weights came from
    audio, model, head, params : dict, provenance written to the JSON file
    """

    fps: float
    names: tuple[str, ...]
    weights: np.ndarray
    pca: np.ndarray | None = None
    audio: dict[str, Any] = field(default_factory=dict)
    model: dict[str, Any] = field(default_factory=dict)
    head: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.weights.shape[0])

    @property
    def seconds(self) -> float:
        return self.n_frames / self.fps
