"""What the GUI thread was doing during its worst stall: a sampler of its Python stack.

``lipsync bench --gui --trace`` starts a ``StackSampler`` beside the stall probe: a thread that
records the GUI thread's innermost frames every ``SAMPLE_MS`` (and which other thread was last
seen running Python). When the probe finds a new worst stall, it keeps the samples taken during
it. A stall spent in one slot shows that slot's frames; one spent inside Qt (painting, say)
shows the Python call that entered Qt; one spent waiting for the interpreter lock shows few
samples, since the sampler needs the lock too, and the frames the other threads were in.
"""

from __future__ import annotations

import collections
import sys
import threading
import time
from types import FrameType

SAMPLE_MS = 2.0
"""How often the GUI thread's stack is sampled."""
FRAMES = 6
"""Innermost frames kept from each sample."""
KEEP_SECONDS = 2.0
"""How long the samples are kept (the stalls looked for are far shorter)."""


def _frames(frame: FrameType | None, depth: int = FRAMES) -> tuple[str, ...]:
    """The innermost ``depth`` frames of a stack as ``module:function:line``, innermost first."""
    out: list[str] = []
    while frame is not None and len(out) < depth:
        code = frame.f_code
        name = code.co_filename.rsplit("/", 2)
        out.append(f"{'/'.join(name[-2:])}:{code.co_name}:{frame.f_lineno}")
        frame = frame.f_back
    return tuple(out)


class StackSampler:
    """Samples the stack of the thread that made it (the GUI thread) on a thread of its own."""

    def __init__(self) -> None:
        self._target = threading.get_ident()
        self._samples: collections.deque[tuple[float, tuple[str, ...], tuple[str, ...]]] = collections.deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lipsync-bench-sampler", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def _run(self) -> None:
        me = threading.get_ident()
        while not self._stop.wait(SAMPLE_MS / 1000.0):
            frames = sys._current_frames()
            now = time.perf_counter()
            others = [
                _frames(f, 2)
                for ident, f in frames.items()
                if ident not in (me, self._target) and "wait" not in f.f_code.co_name
            ]
            self._samples.append((now, _frames(frames.get(self._target)), others[0] if others else ()))
            while self._samples and self._samples[0][0] < now - KEEP_SECONDS:
                self._samples.popleft()

    def during(self, start: float, end: float) -> dict[str, object]:
        """The samples between ``start`` and ``end`` (``time.perf_counter``): how many, and
        the GUI thread's stacks and another thread's running frames, most frequent first."""
        taken = [s for s in list(self._samples) if start <= s[0] <= end]
        gui = collections.Counter(" < ".join(s[1]) for s in taken)
        other = collections.Counter(" < ".join(s[2]) for s in taken if s[2])
        return {
            "samples": len(taken),
            "gui_thread": gui.most_common(4),
            "other_threads": other.most_common(3),
        }
