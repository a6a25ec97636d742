"""What encoding a live frame costs, per protocol, for a head's channels (``lipsync bench``)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from lipsync_studio.io.live_out.livelink_face import LiveLinkFaceEncoder
from lipsync_studio.io.live_out.vmc import VmcEncoder


def _ms_per_frame(encode: Any, frames: np.ndarray) -> float:
    start = time.perf_counter()
    for i, weights in enumerate(frames):
        encode(weights, i / 100.0)
    return 1000.0 * (time.perf_counter() - start) / len(frames)


def bench_live_out(channel_names: Sequence[str], *, frames: int = 1000, seed: int = 0) -> dict[str, Any]:
    """Milliseconds to encode one frame, side by side in one run.

    Parameters
    ----------
    channel_names : the head's channels (``Pipeline.names``), [len C]
    frames : how many random frames [shape=(frames, C)] to encode with each encoder

    Returns
    -------
    {"live_out_encode_ms": {"vmc_bundled": ..., "vmc_unbundled": ..., "vmc_vrm": ...,
    "livelink_face": ..., "vmc_bundled_python_osc_builders": ...}}, the last being python-osc's
    builders run in full every frame, which the VMC encoder replaces (``vmc`` module docstring).
    """
    rng = np.random.default_rng(seed)
    weights = rng.random((frames, len(channel_names)))
    bundled = VmcEncoder(channel_names, casing="arkit", vrm_presets=False, bundled=True)
    unbundled = VmcEncoder(channel_names, casing="arkit", vrm_presets=False, bundled=False)
    vrm = VmcEncoder(channel_names, casing="arkit", vrm_presets=True, bundled=True)
    livelink = LiveLinkFaceEncoder(channel_names, subject="bench", fps=60.0)
    figures = {
        "vmc_bundled": _ms_per_frame(lambda w, t: bundled.datagrams(w), weights),
        "vmc_unbundled": _ms_per_frame(lambda w, t: unbundled.datagrams(w), weights),
        "vmc_vrm": _ms_per_frame(lambda w, t: vrm.datagrams(w), weights),
        "livelink_face": _ms_per_frame(lambda w, t: livelink.packet(w, frame_time=t), weights),
        "vmc_bundled_python_osc_builders": _ms_per_frame(
            lambda w, t: [p.dgram for p in bundled.packets(w)], weights[: max(frames // 10, 1)]
        ),
    }
    return {"live_out_encode_ms": {k: round(v, 4) for k, v in figures.items()}}
