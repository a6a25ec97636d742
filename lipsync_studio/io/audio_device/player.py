"""Playback of a clip held in memory, with seek, loop and a clock of the frames actually played."""

from __future__ import annotations

import logging
import threading
from typing import Any

import numpy as np

from lipsync_studio.config import SAMPLE_RATE
from lipsync_studio.errors import ParameterError
from lipsync_studio.io.audio_device.devices import BLOCK_FRAMES, DeviceStream

logger = logging.getLogger(__name__)


class Player(DeviceStream):
    """Play a mono clip from memory, with seek, loop and a clock of the frames actually played.

    Parameters
    ----------
    samples : np.ndarray [shape=(n,), float32], at ``sample_rate``
    sample_rate : int
    device : name, index or None (the default output)
    loop : bool, start again at the beginning after the end

    The clock: each callback records which clip frame it starts with and when PortAudio says
    that frame reaches the DAC; ``position_seconds`` interpolates from there with the stream's
    own time, so the picture follows the sound rather than a wall timer.
    """

    def __init__(
        self,
        samples: np.ndarray,
        sample_rate: int = SAMPLE_RATE,
        *,
        device: str | int | None = None,
        loop: bool = False,
        blocksize: int = BLOCK_FRAMES,
    ) -> None:
        samples = np.ascontiguousarray(samples, dtype=np.float32).reshape(-1)
        if samples.size == 0:
            raise ParameterError("nothing to play: the clip is empty")
        super().__init__(device, sample_rate=sample_rate, blocksize=blocksize)
        self.samples = samples
        self.loop = loop
        self.frames_played = 0
        self._next = 0
        self._seek_to: int | None = None
        self._anchor: tuple[int, float, int] | None = None
        self._floor: float | None = None
        """The last frame ``position_seconds`` gave since the stream (re)started or sought."""
        self._finished = threading.Event()

    # -- the callback: copies only -------------------------------------------------------------
    kind = "output"

    def _callback(self, outdata: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
        if status.output_underflow:
            self.xruns += 1
        seek = self._seek_to
        if seek is not None:
            self._seek_to = None
            self._next = seek
        start = self._next
        n = len(self.samples)
        out = outdata[:, 0]
        taken = min(frames, n - start)
        out[:taken] = self.samples[start : start + taken]
        if taken < frames:
            if self.loop:
                rest = frames - taken
                out[taken:] = np.resize(self.samples, rest) if rest > n else self.samples[:rest]
                self._next = rest % n
            else:
                out[taken:] = 0.0
                self._next = n
                self._finished.set()
        else:
            self._next = start + taken
        if start < n:
            # After the end only silence follows: the last block with sound keeps the clock.
            self._anchor = (start, float(time_info.outputBufferDacTime), taken)
        self.frames_played += frames

    # -- control (main thread) -----------------------------------------------------------------
    def start(self) -> None:
        """Open the output stream and start playing from the current position."""
        if self._stream is not None:
            return
        if self._next >= len(self.samples):
            self._next = 0
        self._finished.clear()
        self._anchor, self._floor = None, None
        self._start_stream("play on")
        logger.info("playing %.2f s on %s", len(self.samples) / self.sample_rate, self.device.label)

    def stop(self) -> None:
        """Stop and close the stream; the position stays where the sound stopped."""
        if self._stream is None:
            return
        here = self.position_seconds()
        stream, self._stream = self._stream, None
        try:
            stream.stop()
            stream.close()
        except Exception as exc:  # noqa: BLE001 - closing a dead device must not crash the app
            logger.warning("closing the output stream failed: %s", exc)
        self._next = min(int(round(here * self.sample_rate)), len(self.samples))
        self._anchor, self._floor = None, None

    @property
    def playing(self) -> bool:
        return self._stream is not None and self._stream.active and not self._finished.is_set()

    @property
    def finished(self) -> bool:
        """The clip has played to its end (never, when looping)."""
        return self._finished.is_set() and self.position_seconds() >= self.duration - 1e-3

    @property
    def duration(self) -> float:
        return len(self.samples) / self.sample_rate

    def seek(self, seconds: float) -> None:
        """Continue from ``seconds`` (clamped to the clip)."""
        frame = int(np.clip(round(seconds * self.sample_rate), 0, len(self.samples) - 1))
        if self._stream is None:
            self._next = frame
        else:
            self._anchor, self._floor = None, None
            self._seek_to = frame
        self._finished.clear()

    def position_seconds(self) -> float:
        """Where in the clip the sound now leaving the speaker is, in seconds."""
        n = len(self.samples)
        anchor, stream = self._anchor, self._stream
        if stream is None or anchor is None:
            pending = self._seek_to
            return min(pending if pending is not None else self._next, n) / self.sample_rate
        start, dac_time, frames = anchor
        # Negative while that block still waits in the device buffer; capped at the block's end
        # so a late callback cannot run the clock ahead of the frames handed to the device.
        elapsed = float(stream.time) - dac_time
        frame = start + min(elapsed * self.sample_rate, frames)
        # A new block's anchor puts the clock back a little while its first sample still waits
        # in the device buffer (the previous block's cap had it at that sample): hold the clock
        # there, so it never runs backwards. A jump back of more than a block is a loop's wrap.
        floor = self._floor
        if floor is not None and floor - frames <= frame < floor:
            frame = floor
        self._floor = frame
        if self.loop:
            frame %= n
        return float(np.clip(frame, 0, n)) / self.sample_rate

    def close(self) -> None:
        self.stop()
