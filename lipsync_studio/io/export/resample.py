"""Resampling a weight track to another frame rate by linear interpolation over time."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from lipsync_studio.config import EXPORT_FPS
from lipsync_studio.core.timing import frame_times, resample
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ParameterError


def check_fps(fps: float) -> float:
    """``fps`` as a float if it is an export rate (config.EXPORT_FPS), else ParameterError."""
    value = float(fps)
    if not any(math.isclose(value, r) for r in EXPORT_FPS):
        rates = ", ".join(f"{r:g}" for r in EXPORT_FPS)
        raise ParameterError(f"fps {fps!r} is not an export rate; choose one of {rates}")
    return value


def resample_track(track: WeightTrack, fps: float) -> WeightTrack:
    """The track at ``fps`` (weights and PCA coefficients), or the track itself if already there.

    Frame k is at k / fps, interpolated linearly and holding the last frame
    (``core.timing.resample``). The frames cover the audio's length when the track knows it
    (else T / fps_in seconds), counted by ``core.timing.frame_times``: as many frames as a
    conversion at ``fps`` gives.
    """
    if math.isclose(track.fps, fps):
        return track
    if track.n_frames == 0:
        return replace(track, fps=float(fps))
    seconds = track.audio.get("seconds") if isinstance(track.audio, dict) else None
    source = np.arange(track.n_frames) / track.fps
    times = frame_times(float(seconds) if seconds else track.n_frames / track.fps, fps)
    weights = np.clip(resample(track.weights, source, times), 0.0, 1.0)
    pca = None if track.pca is None else resample(track.pca, source, times)
    return replace(track, fps=float(fps), weights=weights, pca=pca)
