"""What the GUI thread was doing during its worst stall: a sampler of its Python stack.

``lipsync bench --gui --trace`` starts a ``StackSampler`` beside the stall probe: a thread that
records the GUI thread's innermost frames every ``SAMPLE_MS`` (and the frames of the other
threads that were running Python). When the probe finds a new worst stall, it keeps the samples
taken during it. A stall spent in one slot shows that slot's frames; one spent inside Qt
(painting, say) shows the Python call that entered Qt; one spent waiting for the interpreter
lock shows few samples, since the sampler needs the lock too. The sampler also records every
pass of the cyclic garbage collector (``gc.callbacks``), which holds the lock on whichever
thread allocated: a stall with no samples and a long generation-2 pass in it was the collector.
On Linux it also reads the machine's CPU time (``/proc/stat``) every ``CPU_EVERY`` samples: a
stall with no samples and steal time in it was the virtual machine waiting for its host, which
nothing in the process can prevent; one with the cores busy and no steal was a wait for a core.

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
CPU_EVERY = 5
"""Every how many samples the machine's CPU time is read."""
KEEP_SECONDS = 2.0
"""How long the samples are kept (the stalls looked for are far shorter)."""

_THREAD = re.compile(r"^(?:Current thread|Thread) 0x([0-9a-f]+)")
_FRAME = re.compile(r'^\s+File "(.*)", line (\d+) in (.*)$')
IDLE = ("wait", "_worker", "select", "poll", "get", "sleep", "run_forever")
"""Innermost functions of a thread that is waiting, not running Python."""


def cpu_ticks() -> tuple[int, int, int] | None:
    """The machine's CPU time so far, all cores summed, in clock ticks: (steal, idle, total);
    None where ``/proc/stat`` does not exist."""
    try:
        with open("/proc/stat", "rb") as stat:
            fields = [int(v) for v in stat.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    steal = fields[7] if len(fields) > 7 else 0
    return steal, idle, sum(fields[:8])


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
        self._cpu: collections.deque[tuple[float, tuple[int, int, int]]] = collections.deque()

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
            taken = 0
            while not self._stop.wait(SAMPLE_MS / 1000.0):
                now = time.perf_counter()  # when the stacks were read
                ticks = cpu_ticks() if taken % CPU_EVERY == 0 else None
                taken += 1
                if ticks is not None:
                    self._cpu.append((now, ticks))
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
                while len(self._cpu) > 1 and self._cpu[1][0] < now - KEEP_SECONDS:
                    self._cpu.popleft()

    def during(self, start: float, end: float) -> dict[str, object]:
        """The samples between ``start`` and ``end`` (``time.perf_counter``): how many, and
        the GUI thread's stacks and another thread's running frames, most frequent first; and the
        garbage collector's passes that overlapped it, longest first, as (generation, ms); and the
        machine's CPU time from the last reading before ``start`` to the first after ``end``
        (``cpu``: the span read, the steal time and the busy share of all cores)."""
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
            "cpu": self._cpu_between(start, end),
        }

    def _cpu_between(self, start: float, end: float) -> dict[str, float]:
        """From the last reading before ``start`` to now (or the first reading after ``end``)."""
        readings = list(self._cpu)
        before = [r for r in readings if r[0] <= start]
        after = [r for r in readings if r[0] >= end]
        if not after:
            now = cpu_ticks()
            after = [(time.perf_counter(), now)] if now is not None else []
        if not before or not after:
            return {}
        t0, (steal0, idle0, total0) = before[-1]
        t1, (steal1, idle1, total1) = after[0]
        tick_ms = 1000.0 / os.sysconf("SC_CLK_TCK")
        total = max(total1 - total0, 1)
        return {
            "span_ms": round(1000.0 * (t1 - t0), 1),
            "steal_ms": round(tick_ms * (steal1 - steal0), 1),
            "busy_share": round(1.0 - (idle1 - idle0) / total, 2),
        }
