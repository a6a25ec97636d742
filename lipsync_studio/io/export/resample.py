"""Resampling a weight track to another frame rate by linear interpolation over time."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from lipsync_studio.config import EXPORT_FPS
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ParameterError


def check_fps(fps: float) -> float:
    """``fps`` as a float if it is an export rate (config.EXPORT_FPS), else ParameterError."""
    value = float(fps)
    if not any(math.isclose(value, r) for r in EXPORT_FPS):
        rates = ", ".join(f"{r:g}" for r in EXPORT_FPS)
        raise ParameterError(f"fps {fps!r} is not an export rate; choose one of {rates}")
    return value


def resample_frames(
    values: np.ndarray, fps_in: float, fps_out: float, n_out: int | None = None
) -> np.ndarray:
    """Frames (T, C) at ``fps_in`` resampled to ``fps_out``.

    Frame k of the output is at time k / fps_out; the input is interpolated linearly between
    its frames at i / fps_in, and held at its last frame past the end. There is one output frame
    per 1 / fps_out of the input's duration T / fps_in (at least one).

    ``n_out`` fixes the number of output frames (a track knows its audio's length, which gives
    the same count as converting at ``fps_out`` directly: round(seconds * fps_out)).

    Returns
    -------
    np.ndarray [shape=(n_out or round(T * fps_out / fps_in), C), float64]
    """
    v = np.asarray(values, dtype=np.float64)
    n_in = v.shape[0]
    if n_in == 0:
        return v.copy()
    if n_out is None:
        n_out = int(round(n_in * fps_out / fps_in))
    n_out = max(1, int(n_out))
    pos = np.arange(n_out, dtype=np.float64) * (fps_in / fps_out)
    pos = np.minimum(pos, n_in - 1)
    i0 = np.floor(pos).astype(np.int64)
    i1 = np.minimum(i0 + 1, n_in - 1)
    frac = (pos - i0)[:, None]
    return v[i0] * (1.0 - frac) + v[i1] * frac


def resample_track(track: WeightTrack, fps: float) -> WeightTrack:
    """The track at ``fps`` (weights and PCA coefficients), or the track itself if already there."""
    if math.isclose(track.fps, fps):
        return track
    seconds = track.audio.get("seconds") if isinstance(track.audio, dict) else None
    n_out = int(round(float(seconds) * fps)) if seconds else None
    weights = np.clip(resample_frames(track.weights, track.fps, fps, n_out), 0.0, 1.0)
    pca = None if track.pca is None else resample_frames(track.pca, track.fps, fps, n_out)
    return replace(track, fps=float(fps), weights=weights, pca=pca)
