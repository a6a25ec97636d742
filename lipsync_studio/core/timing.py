"""Resampling visual tracks onto audio frame times, and frame-time conventions.

MFCC frame k covers samples [k * hop, k * hop + win), so its centre is at
(k * hop + win / 2) / sample_rate seconds. Visual frame i of a track at ``fps`` is at i / fps.
"""

from __future__ import annotations

import numpy as np

from lipsync_studio.config import FeatureConfig


def mfcc_frame_times(n_frames: int, config: FeatureConfig) -> np.ndarray:
    """Centre time in seconds of each MFCC frame, [shape=(n_frames,)]."""
    k = np.arange(n_frames)
    return (k * config.hop_length + config.win_length / 2) / config.sample_rate


def interpolate_track(
    values: np.ndarray, fps: float, valid: np.ndarray, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Linearly interpolate a track at ``times``, only between two valid neighbouring frames.

    Parameters
    ----------
    values : np.ndarray [shape=(Tv, F)], the track (NaN rows allowed where ``valid`` is False)
    fps : float
    valid : np.ndarray [shape=(Tv,), bool]
    times : np.ndarray [shape=(T,)], seconds

    Returns
    -------
    resampled : np.ndarray [shape=(T, F)], NaN where not ``mask``
    mask : np.ndarray [shape=(T,), bool], True where both bracketing frames are valid
    """
    tv = values.shape[0]
    pos = times * fps
    lo = np.floor(pos).astype(np.int64)
    inside = (pos >= 0) & (pos <= tv - 1)
    lo = np.clip(lo, 0, max(tv - 2, 0))
    hi = np.minimum(lo + 1, tv - 1)
    frac = np.clip(pos - lo, 0.0, 1.0)[:, None]
    mask = inside & valid[lo] & valid[hi]
    out = np.full((len(times), values.shape[1]), np.nan)
    a, b = values[lo[mask]], values[hi[mask]]
    out[mask] = a + frac[mask] * (b - a)
    return out, mask


def contiguous_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the True runs of a boolean mask."""
    if mask.size == 0:
        return []
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.diff(padded)
    starts = np.nonzero(edges == 1)[0]
    stops = np.nonzero(edges == -1)[0]
    return list(zip(starts.tolist(), stops.tolist(), strict=True))
