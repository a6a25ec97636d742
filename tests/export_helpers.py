"""The synthetic weight track of the exporter tests (the head is ``readers.heads.small_head``)."""

from __future__ import annotations

import numpy as np

from lipsync_studio.core.track import WeightTrack


def smooth_track(
    names: tuple[str, ...], n_frames: int, fps: float, rng: np.random.Generator
) -> WeightTrack:
    """Weights of sinusoids with random phases and rates, in [0, 1]."""
    t = np.arange(n_frames)[:, None] / fps
    rate = rng.uniform(0.3, 2.0, size=len(names))
    phase = rng.uniform(0, 2 * np.pi, size=len(names))
    w = 0.5 + 0.5 * np.sin(2 * np.pi * rate * t + phase)
    pca = rng.normal(size=(n_frames, 10))
    return WeightTrack(
        fps=fps,
        names=names,
        weights=w,
        pca=pca,
        audio={"path": "speech.wav", "sample_rate": 16000, "seconds": n_frames / fps},
        model={"name": "test"},
        head={"name": "small"},
        params={"method": "proposed", "beta": 10.0, "r": 0.2, "history": 11, "max_iter": 30},
    )
