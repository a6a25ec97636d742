"""Export speed: seconds of wall time per minute of track, for each format."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.io.export import write_exports


def synthetic_track(head: Head, *, minutes: float, fps: float = 100.0, seed: int = 0) -> WeightTrack:
    """A track on ``head``'s channels: sinusoids of random rate and phase, ``minutes`` long."""
    rng = np.random.default_rng(seed)
    n = int(round(minutes * 60.0 * fps))
    t = np.arange(n)[:, None] / fps
    rate = rng.uniform(0.2, 3.0, size=head.n_blendshapes)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=head.n_blendshapes)
    weights = 0.5 + 0.5 * np.sin(2.0 * np.pi * rate * t + phase)
    return WeightTrack(
        fps=fps,
        names=head.blendshape_names,
        weights=weights,
        pca=rng.normal(size=(n, 10)),
        head={"name": head.name},
    )


def bench_export(head: Head, *, minutes: float = 10.0, fps: float = 30.0) -> dict[str, Any]:
    """Time each exporter on a ``minutes``-long 100 fps track resampled to ``fps``.

    Returns
    -------
    dict with ``export_seconds_per_minute`` ({json, fbx, gltf, csv} -> seconds of wall time per
    minute of track, resampling included), ``file_megabytes`` per format, and the track's size.
    """
    track = synthetic_track(head, minutes=minutes)
    per_minute: dict[str, float] = {}
    sizes: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="lipsync-bench-") as tmp:
        for fmt, suffix in (("json", "json"), ("fbx", "fbx"), ("gltf", "glb"), ("csv", "csv")):
            path = Path(tmp) / f"bench.{suffix}"
            start = time.perf_counter()
            write_exports(track, head, fps=fps, **{fmt: path})
            per_minute[fmt] = (time.perf_counter() - start) / minutes
            sizes[fmt] = path.stat().st_size / 1e6
    return {
        "export_seconds_per_minute": per_minute,
        "export_file_megabytes": sizes,
        "export_track_minutes": minutes,
        "export_fps": fps,
        "export_head": head.name,
        "export_channels": head.n_blendshapes,
    }
