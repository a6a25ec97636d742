"""Where the live head's delay comes from: the audio block, the device, the analysis window and
the per-block compute, as the recording readout shows them.

No Qt here: the GUI formats a ``LiveLatency``; the arithmetic is tested on its own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from lipsync_studio.io.audio_device import Recorder


@dataclass(frozen=True)
class LiveLatency:
    """The live path's delays in milliseconds, and the recording's health.

    Attributes
    ----------
    block_ms : one input block, ``1000 * blocksize / sample_rate``
    device_ms : the input stream's latency as PortAudio reports it
    algorithmic_ms : one analysis window, ``1000 * win_length / feature rate``: the newest
        frame cannot be computed before its whole window has arrived
    compute_ms : mean conversion time per block so far (0 before the first block)
    xruns : input overflows counted by the stream
    recorded_seconds : what the WAV file holds so far
    """

    block_ms: float
    device_ms: float
    algorithmic_ms: float
    compute_ms: float
    xruns: int
    recorded_seconds: float

    @property
    def total_ms(self) -> float:
        """Block, device, window and compute added up: how far the head lags the voice."""
        return self.block_ms + self.device_ms + self.algorithmic_ms + self.compute_ms

    @classmethod
    def of(
        cls,
        recorder: Recorder,
        *,
        win_length: int,
        feature_rate: int,
        blocks: int,
        compute_seconds: float,
    ) -> LiveLatency:
        """The delays of ``recorder`` feeding a converter whose analysis window is ``win_length``
        samples at ``feature_rate`` Hz, which took ``compute_seconds`` for ``blocks`` blocks."""
        return cls(
            block_ms=1000.0 * recorder.blocksize / recorder.sample_rate,
            device_ms=1000.0 * recorder.latency_seconds,
            algorithmic_ms=1000.0 * win_length / feature_rate,
            compute_ms=1000.0 * compute_seconds / max(blocks, 1),
            xruns=recorder.xruns,
            recorded_seconds=recorder.frames_written / recorder.sample_rate,
        )
