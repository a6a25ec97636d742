"""The rig of ``lipsync bench --live`` and ``--soak``: a signal of speech onsets, a player that
logs when each sample reaches the (null) sink, a VMC receiver on loopback, a sender wrapper that
logs when compute handed each frame over, and the live path (``pipeline.live.MicrophoneStream``)
started on a thread. ``bench.live`` uses them; the null sink itself is ``rigs.null_sink``."""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.errors import LipsyncError

ONSETS = 16
"""Onsets timed by ``live_bench``: enough for a p95 that is not the single worst."""
SILENCE_SECONDS = 0.9
PHASE_SPREAD_SECONDS = 0.04
"""The silences before the onsets grow in steps that spread the onsets evenly over this much
(the longest block the app offers): a trial of exactly 1.5 s is 75 blocks of 20 ms, so every
onset would otherwise start at one place in its block, and the result of a run would hang on
that one place (a block's wait for the rest of its samples is 0 to 20 ms)."""
SPEECH_SECONDS = 0.6
RISE = 0.05
"""jawOpen "rises" when it exceeds the median of the 200 ms before the onset by this much."""
BASELINE_SECONDS = 0.2
RECEIVE_BUFFER_BYTES = 4 << 20
"""The loopback receiver's socket buffer: it shares this process with the live path, and the
default (about 200 kB, some 60 VMC frames of 1.9 kB) overflows if its thread is held up for
half a second on a loaded machine; frames lost there would be the bench's, not the sender's."""


# -- the signal --------------------------------------------------------------------------------
@dataclass(frozen=True)
class OnsetSignal:
    """Silence then speech, repeated: ``samples`` [shape=(n,), float32] at ``rate`` Hz, and the
    index of each onset's first sample (digital silence before it, so the onset is exact)."""

    samples: np.ndarray
    rate: int
    onsets: np.ndarray


def speech_onsets(samples: np.ndarray, rate: int, *, quiet_seconds: float = 0.1) -> np.ndarray:
    """Indices where sound starts after at least ``quiet_seconds`` of (near) digital silence."""
    loud = np.abs(samples) > 1e-3 * float(np.max(np.abs(samples)))
    idx = np.flatnonzero(loud)
    if idx.size == 0:
        return idx
    gaps = np.diff(idx) > quiet_seconds * rate
    starts = np.concatenate([idx[:1], idx[1:][gaps]])
    return starts[starts >= quiet_seconds * rate]


def onset_signal(*, count: int = ONSETS, rate: int = 16000) -> OnsetSignal:
    """``count`` trials of silence (``SILENCE_SECONDS``, and up to ``PHASE_SPREAD_SECONDS`` more,
    so that onset k is k steps of ``PHASE_SPREAD_SECONDS / count`` into a cycle of that length)
    and ``SPEECH_SECONDS`` of the bundled demo's speech, cut at its onsets in turn."""
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.resources import demo_audio_path

    demo = load_audio(demo_audio_path(), rate)
    starts = speech_onsets(demo.samples, rate)
    speech = int(SPEECH_SECONDS * rate)
    starts = starts[starts + speech <= len(demo.samples)]
    if starts.size == 0:
        raise LipsyncError(f"{demo_audio_path()}: no speech onset found for the live benchmark")
    fade = np.linspace(1.0, 0.0, int(0.02 * rate), dtype=np.float32)
    spread = int(PHASE_SPREAD_SECONDS * rate)
    quiet = int(SILENCE_SECONDS * rate)
    parts, onsets, at = [], [], 0
    for k in range(count):
        cut = demo.samples[starts[k % len(starts)] :][:speech].astype(np.float32).copy()
        cut[-len(fade) :] *= fade
        silence = np.zeros(quiet + (k * spread // count - at - quiet) % spread, np.float32)
        parts += [silence, cut]
        onsets.append(at + len(silence))
        at += len(silence) + len(cut)
    parts.append(np.zeros(quiet, np.float32))
    return OnsetSignal(np.concatenate(parts), rate, np.asarray(onsets))


# -- playing with timestamps -------------------------------------------------------------------
class TimedPlayback:
    """Plays ``signal`` once (or ``loop``) on ``device`` and logs, per callback, the first sample
    index it wrote and when PortAudio says that sample reaches the DAC, on ``time.monotonic``."""

    def __init__(self, signal: np.ndarray, rate: int, *, device: str = "pulse", loop: bool = False) -> None:
        self.signal, self.rate, self.loop = signal, rate, loop
        self.device = device
        self.position = 0
        self.underflows = 0
        self.log: list[tuple[int, float, float, float]] = []
        """Per callback: first sample written, its DAC time and the callback's time, both on
        PortAudio's clock, and ``time.monotonic`` in the callback."""
        self.done = threading.Event()
        self._stream: Any = None

    def _callback(self, outdata: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
        if status.output_underflow:
            self.underflows += 1
        start, n = self.position, len(self.signal)
        now, current = time.monotonic(), float(time_info.currentTime)
        self.log.append((start, float(time_info.outputBufferDacTime), current, now))
        out = outdata[:, 0]
        if self.loop:
            out[:] = self.signal[(start + np.arange(frames)) % n]
        else:
            taken = max(min(frames, n - start), 0)
            out[:taken] = self.signal[start : start + taken]
            out[taken:] = 0.0
        self.position = start + frames
        if not self.loop and self.position >= n:
            self.done.set()

    def start(self) -> None:
        from lipsync_studio.io.audio_device import find_device
        from lipsync_studio.io.audio_device.devices import portaudio

        sd = portaudio()
        # A generous output buffer: the timing uses the DAC time of each sample, not how soon
        # it is played, and underflows would put gaps in the signal.
        self._stream = sd.OutputStream(
            samplerate=self.rate,
            blocksize=1600,
            device=find_device(self.device, "output").index,
            channels=1,
            dtype="float32",
            callback=self._callback,
            latency="high",
        )
        self._stream.start()

    def stop(self) -> None:
        if self._stream is not None:
            self._stream.stop()
            self._stream.close()
            self._stream = None

    def sample_time(self, index: int) -> float:
        """``time.monotonic`` at which sample ``index`` reached the (null) sink.

        From the DAC time PortAudio gives the callback that wrote it, moved to
        ``time.monotonic`` by the smallest gap seen between the two clocks (a callback's own
        reading of the clock is late by however long it waited for the GIL; the smallest is
        the least late).
        """
        log = np.asarray(self.log)
        k = int(np.searchsorted(log[:, 0], index, side="right")) - 1
        if k < 0:
            raise LipsyncError("the benchmark signal's onset was never played")
        offset = float(np.min(log[:, 3] - log[:, 2]))
        return float(log[k, 1]) + offset + (index - float(log[k, 0])) / self.rate


# -- the receiver ------------------------------------------------------------------------------
class VmcReceiver:
    """A python-osc server on 127.0.0.1 (a free port) logging each frame's jawOpen as it comes.

    Attributes
    ----------
    times, values : arrival (``time.monotonic``) and value of every ``channel`` message (only
        with ``log``: a soak counts, so that its RSS is the live path's own)
    applies : ``/VMC/Ext/Blend/Apply`` messages received
    """

    def __init__(self, channel: str = "jawOpen", *, log: bool = True) -> None:
        from pythonosc.dispatcher import Dispatcher
        from pythonosc.osc_server import BlockingOSCUDPServer

        self.channel, self.log = channel, log
        self.times: list[float] = []
        self.values: list[float] = []
        self.applies = 0
        d = Dispatcher()
        d.map("/VMC/Ext/Blend/Val", self._value)
        d.map("/VMC/Ext/Blend/Apply", self._apply)
        # One thread for every datagram (the threading server) would cost more than the live path.
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        # The kernel caps it at net.core.rmem_max; what it gives is in ``receive_buffer``.
        self.server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self.receive_buffer = int(self.server.socket.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))
        self.port = int(self.server.server_address[1])
        self._thread = threading.Thread(target=self.server.serve_forever, name="lipsync-osc-rx", daemon=True)
        self._thread.start()

    def _value(self, _address: str, name: str, value: float) -> None:
        if self.log and name == self.channel:
            self.times.append(time.monotonic())
            self.values.append(float(value))

    def _apply(self, _address: str, *_args: Any) -> None:
        self.applies += 1

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


# -- the live path ---------------------------------------------------------------------------
class TimedSender:
    """Passes frames on to a ``LiveSender``, logging when each was handed over (``time.monotonic``),
    its frame time and its jawOpen weight: the moment compute ended for it."""

    def __init__(self, inner: Any, *, jaw: int) -> None:
        self.inner, self.jaw = inner, jaw
        self.times: list[float] = []
        self.frame_times: list[float] = []
        self.values: list[float] = []

    def send(self, weights: np.ndarray, *, frame_time: float) -> None:
        self.times.append(time.monotonic())
        self.frame_times.append(frame_time)
        self.values.append(float(weights[self.jaw]))
        self.inner.send(weights, frame_time=frame_time)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def warm_up(pipeline: Any) -> None:
    """Convert half a second of silence once: the first conversion in a process compiles
    librosa's numba code, which would otherwise stall the live path's first blocks."""
    from lipsync_studio.config import ConvertConfig

    pipeline.stream(ConvertConfig()).push(np.zeros(8000, np.float32))


def start_microphone(
    pipeline: Any, senders: list[Any], *, blocksize: int, wav: Path | None
) -> tuple[Any, threading.Event, threading.Thread]:
    """``pipeline.live.MicrophoneStream`` (what ``lipsync live`` runs) on the null sink's monitor,
    on a thread; returns the stream, its stop event and the thread."""
    from lipsync_studio.config import ConvertConfig
    from lipsync_studio.pipeline.live import MicrophoneStream

    stream = MicrophoneStream(
        pipeline, senders, config=ConvertConfig(), device="pulse", blocksize=blocksize, wav_path=wav
    )
    stop = threading.Event()
    thread = threading.Thread(
        target=stream.run, kwargs={"stop": stop}, name="lipsync-bench-live", daemon=True
    )
    thread.start()
    deadline = time.monotonic() + 10
    while stream.recorder is None and thread.is_alive() and time.monotonic() < deadline:
        time.sleep(0.01)
    if stream.recorder is None:
        stop.set()
        thread.join(5)
        raise LipsyncError("the live path could not record from the null sink's monitor")
    return stream, stop, thread


def lag_of(played: np.ndarray, recorded: np.ndarray) -> int:
    """Recorded index minus played index of the same sound (FFT cross-correlation)."""
    n = 1 << int(np.ceil(np.log2(len(played) + len(recorded))))
    xc = np.fft.irfft(np.fft.rfft(recorded, n) * np.conj(np.fft.rfft(played, n)), n)
    k = int(np.argmax(xc))
    return k if k < n // 2 else k - n


def local_onset(signal: OnsetSignal, recorded: np.ndarray, onset: int, lag: int) -> int:
    """Where ``onset`` is in the recording: the global ``lag`` refined on the 300 ms around it
    (an underflow of the player shifts everything after it)."""
    rate = signal.rate
    piece = signal.samples[max(onset - rate // 10, 0) : onset + rate // 5]
    lo = max(onset + lag - rate // 5, 0)
    window = recorded[lo : lo + len(piece) + 2 * (rate // 5)]
    if len(window) < len(piece):
        return onset + lag
    xc = np.correlate(window, piece, mode="valid")
    return lo + int(np.argmax(xc)) + (onset - max(onset - rate // 10, 0))


def first_rise(times: np.ndarray, values: np.ndarray, onset_time: float, *, until: float) -> float | None:
    """Time of the first value after ``onset_time`` (and before ``until``) that exceeds the median
    of the ``BASELINE_SECONDS`` before the onset by ``RISE``; None when none does."""
    before = values[(times >= onset_time - BASELINE_SECONDS) & (times < onset_time)]
    base = float(np.median(before)) if before.size else 0.0
    after = np.flatnonzero((times >= onset_time) & (times < until) & (values > base + RISE))
    return float(times[after[0]]) if after.size else None
