"""Live out: the one place that turns audio into streamed frames, from the microphone or a file.

- :class:`MicrophoneStream`: the recorder (``io.audio_device``) feeds the streaming session's
  causal conversion block by block, and every frame goes to the senders as soon as it is made.
- :class:`FileStream`: a file is played to the output device and its frames are sent on the
  audio clock, each once the sound at its time is leaving the speaker, so an avatar lip-syncs
  to the playback; with no output device the clock is the wall clock. Causal methods are
  converted a little ahead of the clock by the same streaming session as the microphone (so
  a file streams the frames the microphone would give, and memory stays flat on long files);
  the trajectory method needs the whole clip and is converted before playback starts.

Both report a :class:`LiveStatus` (level, latency, xruns, frames and packets) for a status line
once a second. No Qt here: the GUI runs ``run`` on a thread of its own, or drives the senders
itself from its player's clock.
"""

from __future__ import annotations

import logging
import math
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from lipsync_studio.config import SAMPLE_RATE, ConvertConfig
from lipsync_studio.core.timing import frame_times, mfcc_frame_times
from lipsync_studio.errors import AudioDeviceError, ParameterError
from lipsync_studio.io.audio import load_audio
from lipsync_studio.io.audio_device import BLOCK_FRAMES, Player, Recorder
from lipsync_studio.io.latency import LiveLatency
from lipsync_studio.io.live_out import LiveSender, StreamTarget, open_sender
from lipsync_studio.pipeline.pipeline import Pipeline

logger = logging.getLogger(__name__)

LOOKAHEAD_SECONDS = 0.25
"""How far ahead of the playback clock a file's causal conversion runs."""
POLL_SECONDS = 0.004
"""The file loop's sleep between clock reads: well under one 10 ms frame."""
STATUS_SECONDS = 1.0
"""How often ``run`` hands its status line to ``on_status``."""

BLOCK_MS_CHOICES = (10, 20, 40)
"""The input block sizes the app offers, in ms: shorter blocks cut latency, longer ones ride out
a busy machine (the default, ``BLOCK_FRAMES``, is 20 ms)."""
BLOCK_MS_RANGE = (5, 100)
"""The block sizes ``block_frames`` accepts, in ms."""

StatusCallback = Callable[["LiveStatus"], None]


def default_block_ms(*, sample_rate: int = SAMPLE_RATE) -> int:
    """The default input block (``BLOCK_FRAMES``) in whole ms."""
    return round(1000 * BLOCK_FRAMES / sample_rate)


def block_frames(block_ms: float, *, sample_rate: int = SAMPLE_RATE) -> int:
    """Samples in an input block of ``block_ms`` ms at ``sample_rate`` Hz.

    Raises
    ------
    ParameterError
        outside ``BLOCK_MS_RANGE``: shorter blocks wake the machine too often to keep up, longer
        ones add more latency than the live path is for.
    """
    low, high = BLOCK_MS_RANGE
    if not low <= block_ms <= high:
        raise ParameterError(f"the input block must be {low} to {high} ms, got {block_ms:g} ms")
    return round(block_ms * sample_rate / 1000)


@dataclass(frozen=True)
class LiveStatus:
    """What a live stream has done so far, for a once-a-second status line.

    Attributes
    ----------
    source : "microphone" or the file's name
    clock : "microphone", "audio" (the output device's clock) or "wall" (no output device)
    seconds : stream time reached
    level : peak sample magnitude over the last interval, in [0, 1]
    latency_ms : microphone: block + device + analysis window + compute per block
        (``io.latency.LiveLatency``); file: mean lateness of the frames sent in the last
        interval behind the clock
    xruns : input overflows (microphone) or output underflows (file)
    frames_made, frames_sent, frames_dropped : frames converted; frames sent and dropped from
        the senders' queues, summed over the targets
    packets_sent : datagrams sent, summed over the targets
    packets_per_second : over the last interval
    targets : the receivers, as ``StreamTarget.text``
    """

    source: str
    clock: str
    seconds: float
    level: float
    latency_ms: float
    xruns: int
    frames_made: int
    frames_sent: int
    frames_dropped: int
    packets_sent: int
    packets_per_second: float
    targets: tuple[str, ...]

    def line(self) -> str:
        """One line: ``12.0 s  level -18 dBFS  latency 45 ms  xruns 0  packets 2400 (200/s) ...``."""
        db = 20.0 * math.log10(self.level) if self.level > 1e-5 else -100.0
        dropped = f", {self.frames_dropped} dropped" if self.frames_dropped else ""
        return (
            f"{self.seconds:7.1f} s  level {db:4.0f} dBFS  latency {self.latency_ms:5.1f} ms  "
            f"xruns {self.xruns}  frames {self.frames_sent}/{self.frames_made}{dropped}  "
            f"packets {self.packets_sent} ({self.packets_per_second:.0f}/s) -> {', '.join(self.targets)}"
        )


def open_senders(targets: Sequence[StreamTarget], *, channel_names: Sequence[str]) -> list[LiveSender]:
    """A sender for each target; if one cannot open, those already open are closed first."""
    if not targets:
        raise ParameterError("no receiver to stream to; give --vmc HOST:PORT or --livelink HOST:PORT")
    senders: list[LiveSender] = []
    try:
        for target in targets:
            senders.append(open_sender(target, channel_names=channel_names))
    except BaseException:
        for sender in senders:
            sender.close()
        raise
    return senders


def live_config(config: ConvertConfig) -> ConvertConfig:
    """``config`` with the causal proposed method in place of the trajectory one (the microphone
    cannot wait for the whole utterance)."""
    return replace(config, method="proposed" if config.method == "trajectory" else config.method)


class _Stream:
    """What both sources share: the senders, the counters, the status line, and ``run``."""

    source = ""
    clock = ""

    def __init__(self, pipeline: Pipeline, senders: Sequence[LiveSender], *, config: ConvertConfig) -> None:
        if pipeline.model.kind != "features" and pipeline.solver is None:
            raise ParameterError("live streaming needs a head to turn the model's shapes into weights")
        self.pipeline = pipeline
        self.senders = list(senders)
        self.config = config
        self.frames_made = 0
        self._seconds = 0.0
        self._level = 0.0
        self._last_status = (time.monotonic(), 0)

    def _send(self, weights: np.ndarray, frame_time: float) -> None:
        for sender in self.senders:
            sender.send(weights, frame_time=frame_time)
        self.frames_made += 1
        self._seconds = frame_time

    def _latency_ms(self) -> float:
        return 0.0

    def _xruns(self) -> int:
        return 0

    def run(
        self,
        *,
        stop: threading.Event | None = None,
        on_status: StatusCallback | None = None,
        status_interval: float = STATUS_SECONDS,
        seconds: float | None = None,
    ) -> LiveStatus:
        """Convert and stream until ``stop`` is set, the source ends (Ctrl-C for a microphone), or
        ``seconds`` of audio have been streamed, calling ``on_status`` with the status every
        ``status_interval`` seconds; returns the final status.

        Raises
        ------
        AudioDeviceError
            when a device that is needed is missing, or goes away while streaming.
        """
        self._last_status = (time.monotonic(), 0)
        next_status = time.monotonic() + status_interval

        def report() -> None:
            nonlocal next_status
            if on_status is not None and time.monotonic() >= next_status:
                next_status += status_interval
                on_status(self.status())

        self._stream(stop or threading.Event(), report, seconds)
        return self.status()

    def _stream(self, stop: threading.Event, report: Callable[[], None], seconds: float | None) -> None:
        """The source's own loop; it calls ``report`` as it goes (it reports only when one is due)."""
        raise NotImplementedError

    def status(self) -> LiveStatus:
        """A snapshot of the counters; the level and packet rate cover the time since the last call."""
        now = time.monotonic()
        packets = sum(s.packets_sent for s in self.senders)
        then, packets_then = self._last_status
        self._last_status = (now, packets)
        level, self._level = self._level, 0.0
        return LiveStatus(
            source=self.source,
            clock=self.clock,
            seconds=self._seconds,
            level=level,
            latency_ms=self._latency_ms(),
            xruns=self._xruns(),
            frames_made=self.frames_made,
            frames_sent=sum(s.frames_sent for s in self.senders),
            frames_dropped=sum(s.frames_dropped for s in self.senders),
            packets_sent=packets,
            packets_per_second=(packets - packets_then) / max(now - then, 1e-6),
            targets=tuple(s.target_text for s in self.senders),
        )


class MicrophoneStream(_Stream):
    """Record from an input device and stream its live causal conversion.

    Parameters
    ----------
    pipeline : the model and head
    senders : where the frames go (``open_senders``)
    config : conversion settings (the trajectory method becomes the proposed one)
    device : input device name or index, None for the default
    blocksize : samples a block (20 ms by default)
    wav_path : keep the recording there; None records to a temporary file deleted at the end
    """

    source = "microphone"
    clock = "microphone"

    def __init__(
        self,
        pipeline: Pipeline,
        senders: Sequence[LiveSender],
        *,
        config: ConvertConfig,
        device: str | int | None = None,
        blocksize: int = BLOCK_FRAMES,
        wav_path: str | Path | None = None,
    ) -> None:
        super().__init__(pipeline, senders, config=live_config(config))
        self.device = device
        self.blocksize = blocksize
        self.wav_path = Path(wav_path) if wav_path is not None else None
        self.recorder: Recorder | None = None
        self.blocks = 0
        self.compute_seconds = 0.0

    def _latency_ms(self) -> float:
        if self.recorder is None:
            return 0.0
        fc = self.pipeline.model.feature_config
        return LiveLatency.of(
            self.recorder,
            win_length=fc.win_length,
            feature_rate=fc.sample_rate,
            blocks=self.blocks,
            compute_seconds=self.compute_seconds,
        ).total_ms

    def _xruns(self) -> int:
        return self.recorder.xruns if self.recorder is not None else 0

    def _stream(self, stop: threading.Event, report: Callable[[], None], seconds: float | None) -> None:
        """Record and stream; ``AudioDeviceError`` when there is no input device, or it goes away."""
        with tempfile.TemporaryDirectory(prefix="lipsync-live-") as folder:
            path = self.wav_path or Path(folder) / "live.wav"
            fc = self.pipeline.model.feature_config
            # A first conversion compiles and allocates what the solver needs; done before the
            # recorder starts, it cannot leave a backlog of blocks that the queues then drop.
            self.pipeline.stream(self.config).push(np.zeros(4 * fc.win_length, np.float32))
            session = self.pipeline.stream(self.config)
            recorder = Recorder(path, device=self.device, blocksize=self.blocksize)
            recorder.start()
            self.recorder = recorder
            try:
                for block in recorder.live_blocks(timeout=0.05):
                    if stop.is_set():
                        break
                    if block is not None:
                        first = session.frames_emitted
                        start = time.perf_counter()
                        _, weights = session.push(block)
                        times = mfcc_frame_times(first + len(weights), fc)[first:]
                        for frame, t in zip(weights, times, strict=True):
                            self._send(frame, float(t))
                        self.compute_seconds += time.perf_counter() - start
                        self.blocks += 1
                        self._level = max(self._level, recorder.level)
                    elif recorder.device_lost:
                        raise AudioDeviceError(
                            f"the input device {recorder.device.name!r} went away; streaming stopped"
                        )
                    report()
                    if seconds is not None and self._seconds >= seconds:
                        break
            finally:
                try:
                    recorder.stop()
                except AudioDeviceError as exc:
                    logger.warning("%s", exc)


class FileStream(_Stream):
    """Play a file and stream its frames on the audio clock (or the wall clock).

    Parameters
    ----------
    pipeline : the model and head
    senders : where the frames go
    path : the audio file
    config : conversion settings
    output_device : output device name or index (an error if it cannot play), None for the
        default (the wall clock if there is none), False for none (the wall clock)
    """

    def __init__(
        self,
        pipeline: Pipeline,
        senders: Sequence[LiveSender],
        path: str | Path,
        *,
        config: ConvertConfig,
        output_device: str | int | None | bool = None,
    ) -> None:
        super().__init__(pipeline, senders, config=config)
        self.path = Path(path)
        self.source = self.path.name
        self.output_device = output_device
        self.audio = load_audio(self.path, pipeline.model.feature_config.sample_rate)
        self.player: Player | None = None
        self._lateness: list[float] = []
        self._pending: list[tuple[float, np.ndarray]] = []

    def _latency_ms(self) -> float:
        late, self._lateness = self._lateness, []
        return 1000.0 * float(np.mean(late)) if late else 0.0

    def _xruns(self) -> int:
        return self.player.xruns if self.player is not None else 0

    def _frames(self) -> tuple[Callable[[float], None], Callable[[], bool]]:
        """(convert frames up to a time into ``_pending``, all converted?) for this file and method."""
        fc = self.pipeline.model.feature_config
        samples = self.audio.samples
        pending = self._pending
        if self.config.method == "trajectory":
            conversion = self.pipeline.convert_audio(self.audio, replace(self.config, fps=fc.frame_rate))
            times = frame_times(self.audio.seconds, fc.frame_rate)
            pending.extend(zip(times.tolist(), conversion.weights, strict=True))
            return (lambda until: None), (lambda: True)
        session = self.pipeline.stream(self.config)
        cursor = [0]

        def produce(until: float) -> None:
            while cursor[0] < len(samples) and (not pending or pending[-1][0] < until):
                first = session.frames_emitted
                _, weights = session.push(samples[cursor[0] : cursor[0] + BLOCK_FRAMES])
                cursor[0] += BLOCK_FRAMES
                times = mfcc_frame_times(first + len(weights), fc)[first:]
                pending.extend(zip(times.tolist(), weights, strict=True))

        return produce, lambda: cursor[0] >= len(samples)

    def _start_clock(self) -> Callable[[], float]:
        device = self.output_device
        if device is not False:
            try:
                player = Player(self.audio.samples, device=None if device is True else device)
                player.start()
                self.player = player
                self.clock = "audio"
                return player.position_seconds
            except AudioDeviceError as exc:
                if device not in (None, True):
                    raise  # a device asked for by name must not fall back silently
                logger.info("no output device (%s): streaming on the wall clock", exc)
        self.clock = "wall"
        start = time.monotonic()
        return lambda: time.monotonic() - start

    def _stream(self, stop: threading.Event, report: Callable[[], None], seconds: float | None) -> None:
        """Play and stream to the end of the file (or its first ``seconds``); an output device
        asked for by name that cannot play is an ``AudioDeviceError``."""
        produce, produced_all = self._frames()
        produce(LOOKAHEAD_SECONDS)
        samples, rate = self.audio.samples, self.audio.sample_rate
        duration = self.audio.seconds if seconds is None else min(seconds, self.audio.seconds)
        clock = self._start_clock()
        heard = 0
        try:
            while not stop.is_set():
                now = clock()
                produce(now + LOOKAHEAD_SECONDS)
                pending = self._pending
                due = 0
                while due < len(pending) and pending[due][0] <= min(now, duration):
                    t, weights = pending[due]
                    self._send(weights, t)
                    self._lateness.append(max(now - t, 0.0))
                    due += 1
                del pending[:due]
                upto = min(int(now * rate), len(samples))
                if upto > heard:
                    self._level = max(self._level, float(np.max(np.abs(samples[heard:upto]))))
                    heard = upto
                report()
                if now >= duration and (seconds is not None or (produced_all() and not pending)):
                    break
                time.sleep(POLL_SECONDS)
        finally:
            if self.player is not None:
                self.player.close()
