"""What the GUI thread was doing during its worst stall: a sampler of its Python stack.

``lipsync bench --gui --trace`` starts a ``StackSampler`` beside the stall probe: a thread that
records the GUI thread's innermost frames every ``SAMPLE_MS`` (and the frames of the other
threads that were running Python). When the probe finds a new worst stall, it keeps the samples
taken during it. A stall spent in one slot shows that slot's frames; one spent inside Qt
(painting, say) shows the Python call that entered Qt; one spent waiting for the interpreter
lock shows few samples, since the sampler needs the lock too. The sampler also records every
pass of the cyclic garbage collector (``gc.callbacks``), which holds the lock on whichever
thread allocated: a stall with no samples and a long generation-2 pass in it was the collector.

The stacks are read with ``faulthandler.dump_traceback``, which writes them out without taking
a reference to any frame: a frame held by the sampler (as ``sys._current_frames`` gives them)
can outlive its call, and its locals, Qt objects among them, would then be freed on the
sampler's thread, which deadlocked the window when it was deleted.
"""

from __future__ import annotations

import collections
import faulthandler
import gc
import os
import re
import tempfile
import threading
import time

SAMPLE_MS = 2.0
"""How often the GUI thread's stack is sampled."""
FRAMES = 6
"""Innermost frames kept from each sample."""
KEEP_SECONDS = 2.0
"""How long the samples are kept (the stalls looked for are far shorter)."""

_THREAD = re.compile(r"^(?:Current thread|Thread) 0x([0-9a-f]+)")
_FRAME = re.compile(r'^\s+File "(.*)", line (\d+) in (.*)$')
IDLE = ("wait", "_worker", "select", "poll", "get", "sleep", "run_forever")
"""Innermost functions of a thread that is waiting, not running Python."""


def parse_dump(text: str) -> dict[int, tuple[str, ...]]:
    """Each thread's innermost ``FRAMES`` frames from a ``faulthandler`` dump, by thread ident,
    as ``folder/file.py:function:line``, innermost first."""
    stacks: dict[int, list[str]] = {}
    current: list[str] | None = None
    for line in text.splitlines():
        thread = _THREAD.match(line)
        if thread:
            current = stacks.setdefault(int(thread.group(1), 16), [])
            continue
        frame = _FRAME.match(line)
        if frame and current is not None and len(current) < FRAMES:
            path, number, name = frame.groups()
            current.append(f"{'/'.join(path.rsplit('/', 2)[-2:])}:{name}:{number}")
    return {ident: tuple(frames) for ident, frames in stacks.items()}


class StackSampler:
    """Samples the stack of the thread that made it (the GUI thread) on a thread of its own."""

    def __init__(self) -> None:
        self._target = threading.get_ident()
        self._samples: collections.deque[tuple[float, tuple[str, ...], tuple[str, ...]]] = collections.deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lipsync-bench-sampler", daemon=True)
        self._collections: collections.deque[tuple[float, float, int]] = collections.deque(maxlen=4096)
        self._collecting = 0.0

    def start(self) -> None:
        gc.callbacks.append(self._collected)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)
        if self._collected in gc.callbacks:
            gc.callbacks.remove(self._collected)

    def _collected(self, phase: str, info: dict[str, int]) -> None:
        """``gc.callbacks``: each collector pass as (start, end, generation)."""
        now = time.perf_counter()
        if phase == "start":
            self._collecting = now
        else:
            self._collections.append((self._collecting, now, int(info["generation"])))

    def _run(self) -> None:
        me = threading.get_ident()
        with tempfile.TemporaryFile() as dump:
            fd = dump.fileno()
            while not self._stop.wait(SAMPLE_MS / 1000.0):
                now = time.perf_counter()  # when the stacks were read
                os.ftruncate(fd, 0)
                os.lseek(fd, 0, os.SEEK_SET)
                faulthandler.dump_traceback(dump, all_threads=True)
                size = os.lseek(fd, 0, os.SEEK_CUR)
                os.lseek(fd, 0, os.SEEK_SET)
                stacks = parse_dump(os.read(fd, size).decode(errors="replace"))
                others = [
                    frames[:2]
                    for ident, frames in stacks.items()
                    if ident not in (me, self._target) and frames and frames[0].split(":")[1] not in IDLE
                ]
                self._samples.append((now, stacks.get(self._target, ()), others[0] if others else ()))
                while self._samples and self._samples[0][0] < now - KEEP_SECONDS:
                    self._samples.popleft()

    def during(self, start: float, end: float) -> dict[str, object]:
        """The samples between ``start`` and ``end`` (``time.perf_counter``): how many, and
        the GUI thread's stacks and another thread's running frames, most frequent first; and the
        garbage collector's passes that overlapped it, longest first, as (generation, ms)."""
        taken = [s for s in list(self._samples) if start <= s[0] <= end]
        gui = collections.Counter(" < ".join(s[1]) for s in taken)
        other = collections.Counter(" < ".join(s[2]) for s in taken if s[2])
        passes = [
            (g, round(1000.0 * (b - a), 1)) for a, b, g in list(self._collections) if b >= start and a <= end
        ]
        return {
            "samples": len(taken),
            "gui_thread": gui.most_common(4),
            "other_threads": other.most_common(3),
            "gc_passes": sorted(passes, key=lambda p: -p[1])[:3],
        }
