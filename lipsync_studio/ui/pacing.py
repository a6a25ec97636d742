"""One heavy redraw per event-loop turn, at most about once a display frame.

New results touch the waveform, the PCA plot, the weight plot and the head view. Done in one
slot, their first paints land in one backing-store flush: on a software rasteriser that is
well over the 50 ms the event loop may be blocked (the app's budget). The pacer runs each redraw job on
its own timer tick instead, so Qt paints and composes the window between jobs and other events
(the audio clock, the mouse) get their turn.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from PySide6.QtCore import QObject, QTimer

PACE_MS = 16
"""Gap between two redraw jobs: about one frame of a 60 Hz display."""


class RedrawPacer(QObject):
    """A queue of named redraw jobs, run one per tick; scheduling a pending name again replaces
    its job in place, so a slider dragged across its range redraws only as often as painting
    keeps up.

    Parameters
    ----------
    interval_ms : the gap between two jobs
    """

    def __init__(self, parent: QObject | None = None, *, interval_ms: int = PACE_MS) -> None:
        super().__init__(parent)
        self._jobs: dict[str, Callable[[], object]] = {}
        self._interval = interval_ms
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.timeout.connect(self._run_one)
        self._last: float | None = None

    def schedule(self, name: str, job: Callable[[], object]) -> None:
        """Run ``job`` at a coming tick (first in, first out; the newest job of a name wins)."""
        self._jobs[name] = job
        if not self._timer.isActive():
            # Idle: at once, unless the last job ran so recently that its paint may be pending.
            since_ms = 1000.0 * (time.perf_counter() - self._last) if self._last is not None else 1e9
            self._timer.start(int(min(max(self._interval - since_ms, 0.0), self._interval)))

    def pending(self) -> list[str]:
        """Names of the jobs still to run, in order."""
        return list(self._jobs)

    def clear(self) -> None:
        self._jobs.clear()
        self._timer.stop()

    def _run_one(self) -> None:
        if not self._jobs:
            return
        name = next(iter(self._jobs))
        job = self._jobs.pop(name)
        try:
            job()
        finally:
            # A job that raises must not stop the ones queued behind it.
            self._last = time.perf_counter()
            if self._jobs:
                self._timer.start(self._interval)
