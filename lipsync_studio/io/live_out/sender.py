"""Sending live frames without ever blocking the caller: a sender thread and a bounded queue.

``LiveSender.send`` only copies the frame into a queue; the oldest waiting frame is dropped (a
receiver wants the newest face, not a backlog) once it has waited ``queue_seconds``, or when
``queue_frames`` wait, and ``frames_dropped`` counts it. The bound is in time: a frame that
has waited that long is stale for any receiver, whereas a bound of 32 frames (320 ms at the
live rate) can be shorter than a loaded two-core machine holds the sender thread up, or than
the burst the live path makes when it catches up with the recorder's backlog (it dropped 143
of 119,853 frames in a 20 minute soak at load 15-20). ``longest_wait_seconds`` and
``most_waiting`` say how near the bounds a stream has come. The sender thread sends every
waiting frame before it sleeps again, encoding each into its packets. A receiver that is
absent is not an error (this is UDP); a send the network refuses is counted in
``send_errors`` and logged once.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from lipsync_studio.errors import ParameterError

logger = logging.getLogger(__name__)

QUEUE_SECONDS = 2.0
"""How long a frame may wait for the sender thread before it is dropped: longer than a busy
two-core machine starves the thread, short enough that a receiver is never shown the past."""
QUEUE_FRAMES = 1000
"""The bound in frames, which keeps memory flat whatever the frame rate (10 s at 100 frames a
second, far beyond ``QUEUE_SECONDS`` at the live rate)."""

Encode = Callable[[np.ndarray, float], Sequence[Any]]
"""(weights [shape=(C,)], frame time in seconds) -> the packets of that frame, in order."""


class LiveSender:
    """A sender thread with a bounded queue of frames for one receiver.

    Parameters
    ----------
    encode : turns a frame into its packets
    transmit : sends one packet (may raise OSError)
    close_transport : closes the socket
    n_channels : C, the length of each frame's weights
    target_text : the receiver, for a status line ("VMC 127.0.0.1:39539")
    queue_frames : how many frames may wait before the oldest is dropped
    queue_seconds : how long a frame may wait before it is dropped
    """

    def __init__(
        self,
        *,
        encode: Encode,
        transmit: Callable[[Any], None],
        close_transport: Callable[[], None],
        n_channels: int,
        target_text: str,
        queue_frames: int = QUEUE_FRAMES,
        queue_seconds: float = QUEUE_SECONDS,
    ) -> None:
        if queue_frames < 1:
            raise ParameterError(f"queue_frames must be at least 1, got {queue_frames}")
        if not queue_seconds > 0:
            raise ParameterError(f"queue_seconds must be positive, got {queue_seconds}")
        self._encode = encode
        self._transmit = transmit
        self._close_transport = close_transport
        self.n_channels = int(n_channels)
        self.target_text = target_text
        self.queue_frames = int(queue_frames)
        self.queue_seconds = float(queue_seconds)
        self._waiting: deque[tuple[np.ndarray, float, float]] = deque()
        """(weights, frame time, ``time.monotonic`` when queued), oldest first."""
        self._ready = threading.Condition()
        self._packets_sent = 0
        self._frames_sent = 0
        self._frames_dropped = 0
        self._frames_queued = 0
        self._send_errors = 0
        self._longest_wait = 0.0
        self._most_waiting = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="lipsync-live-sender", daemon=True)
        self._thread.start()

    @property
    def packets_sent(self) -> int:
        """Datagrams handed to the network so far."""
        return self._packets_sent

    @property
    def frames_sent(self) -> int:
        """Frames whose every packet was sent."""
        return self._frames_sent

    @property
    def frames_dropped(self) -> int:
        """Frames dropped from the queue (the oldest waiting one each time)."""
        return self._frames_dropped

    @property
    def frames_queued(self) -> int:
        """Frames handed to :meth:`send` so far; once the queue has drained, this is
        ``frames_sent + frames_dropped`` (a frame that fails to encode is logged and skipped)."""
        return self._frames_queued

    @property
    def longest_wait_seconds(self) -> float:
        """The longest a frame has waited for the sender thread so far (against ``queue_seconds``)."""
        return self._longest_wait

    @property
    def most_waiting(self) -> int:
        """The most frames that have waited at once so far (against ``queue_frames``)."""
        return self._most_waiting

    @property
    def send_errors(self) -> int:
        """Packets the network refused (no route, buffer full); the frame counts as sent."""
        return self._send_errors

    def send(self, weights: np.ndarray, *, frame_time: float) -> None:
        """Queue one frame, weights [shape=(C,)] in the order of the channel names; never blocks.

        Raises
        ------
        ParameterError
            for weights of another length, or a sender already closed.
        """
        frame = np.array(weights, dtype=np.float64).reshape(-1)
        if frame.shape[0] != self.n_channels:
            raise ParameterError(
                f"a live frame needs {self.n_channels} weights (one per channel), got {frame.shape[0]}"
            )
        if self._closed:
            raise ParameterError(f"the stream to {self.target_text} is closed; open a new one")
        with self._ready:
            now = time.monotonic()
            waiting = self._waiting
            while waiting and (len(waiting) >= self.queue_frames or now - waiting[0][2] > self.queue_seconds):
                waiting.popleft()
                self._frames_dropped += 1
            waiting.append((frame, float(frame_time), now))
            self._most_waiting = max(self._most_waiting, len(waiting))
            self._frames_queued += 1
            self._ready.notify()

    def _run(self) -> None:
        while True:
            with self._ready:
                while not self._waiting and not self._closed:
                    self._ready.wait()
                if not self._waiting:
                    return
                weights, frame_time, queued = self._waiting.popleft()
                self._longest_wait = max(self._longest_wait, time.monotonic() - queued)
            try:
                packets = self._encode(weights, frame_time)
            except Exception:  # noqa: BLE001 - a bad frame must not end the stream
                logger.exception("encoding a live frame for %s failed", self.target_text)
                continue
            for packet in packets:
                try:
                    self._transmit(packet)
                    self._packets_sent += 1
                except OSError as exc:
                    self._send_errors += 1
                    if self._send_errors == 1:
                        logger.warning(
                            "sending to %s failed: %s (counting further failures)", self.target_text, exc
                        )
            self._frames_sent += 1

    def close(self, *, timeout: float = 2.0) -> None:
        """Send the frames still queued, stop the thread and close the socket (idempotent).

        Frames still waiting after ``timeout`` (the network has stalled) are dropped."""
        with self._ready:
            if self._closed:
                return
            self._closed = True
            self._ready.notify()
        self._thread.join(timeout)
        with self._ready:
            self._frames_dropped += len(self._waiting)
            self._waiting.clear()
        try:
            self._close_transport()
        except OSError as exc:
            logger.warning("closing the socket to %s failed: %s", self.target_text, exc)

    def __enter__(self) -> LiveSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
