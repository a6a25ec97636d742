"""Frame-time conventions, and the one resampler of a (T, C) track onto a time grid.

MFCC frame k covers samples [k * hop, k * hop + win), so its centre is at
(k * hop + win / 2) / sample_rate seconds. Visual frame i of a track at ``fps`` is at i / fps,
and ``seconds`` of media make round(seconds * fps) frames (``frame_times``): conversion output,
exports at another rate, imported takes and read-back CSVs all count frames this way.
Between two source frames a track is interpolated linearly (``resample``; ``interpolate_track``
where some source frames are missing).
"""

from __future__ import annotations

import numpy as np

from lipsync_studio.config import FeatureConfig


def mfcc_frame_times(n_frames: int, config: FeatureConfig) -> np.ndarray:
    """Centre time in seconds of each MFCC frame, [shape=(n_frames,)]."""
    k = np.arange(n_frames)
    return (k * config.hop_length + config.win_length / 2) / config.sample_rate


def frame_times(seconds: float, fps: float) -> np.ndarray:
    """Frame i at i / fps, one frame per 1 / fps s of media (at least one).

    Returns
    -------
    np.ndarray [shape=(max(round(seconds * fps), 1),)], seconds
    """
    return np.arange(max(int(round(seconds * fps)), 1)) / fps


def _brackets(source_times: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each time, the source frame j at or before it (j + 1 after it, clipped to the
    track) and the fraction of the way from j to j + 1, clipped to [0, 1]."""
    lo = np.clip(np.searchsorted(source_times, times, side="right") - 1, 0, len(source_times) - 2)
    span = source_times[lo + 1] - source_times[lo]
    return lo, np.clip((times - source_times[lo]) / span, 0.0, 1.0)


def resample(values: np.ndarray, source_times: np.ndarray, times: np.ndarray) -> np.ndarray:
    """A track interpolated linearly at ``times``, holding its first and last frames outside.

    Parameters
    ----------
    values : np.ndarray [shape=(Tv, C)], the track
    source_times : np.ndarray [shape=(Tv,)], seconds, increasing
    times : np.ndarray [shape=(T,)], seconds

    Returns
    -------
    np.ndarray [shape=(T, C), float64]; NaN when the track has no frames
    """
    v = np.asarray(values, dtype=np.float64)
    t = np.asarray(times, dtype=np.float64)
    if len(v) < 2:
        return np.repeat(v[:1] if len(v) else np.full((1, v.shape[1]), np.nan), len(t), axis=0)
    lo, frac = _brackets(np.asarray(source_times, dtype=np.float64), t)
    a, b = v[lo], v[lo + 1]
    return a + frac[:, None] * (b - a)


def interpolate_track(
    values: np.ndarray, fps: float, valid: np.ndarray, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A track at ``fps`` interpolated linearly at ``times``, only between two valid frames.

    Parameters
    ----------
    values : np.ndarray [shape=(Tv, F)], the track (NaN rows allowed where ``valid`` is False)
    fps : float
    valid : np.ndarray [shape=(Tv,), bool]
    times : np.ndarray [shape=(T,)], seconds

    Returns
    -------
    resampled : np.ndarray [shape=(T, F)], NaN where not ``mask``
    mask : np.ndarray [shape=(T,), bool], True where a time lies within the track and both
        frames around it are valid
    """
    tv = values.shape[0]
    out = np.full((len(times), values.shape[1]), np.nan)
    if tv < 2:
        mask = np.zeros(len(times), dtype=bool)
        if tv == 1 and valid[0]:
            mask = times == 0.0
            out[mask] = values[0]
        return out, mask
    lo, frac = _brackets(np.arange(tv) / fps, times)
    inside = (times >= 0) & (times * fps <= tv - 1)
    mask = inside & valid[lo] & valid[lo + 1]
    a, b = values[lo[mask]], values[lo[mask] + 1]
    out[mask] = a + frac[mask, None] * (b - a)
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
