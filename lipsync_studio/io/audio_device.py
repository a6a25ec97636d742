"""Sound devices: listing, playback with an audio clock, and recording streamed to a WAV file.

The PortAudio callbacks do no work: playback copies the next slice of a preloaded clip, and
recording copies each block into a bounded queue. A writer thread drains that queue into the
WAV file (its header rewritten on every write, so a crash loses nothing) and into a second
bounded queue that live conversion reads. Xruns and dropped blocks are counted, never printed.

No Qt here: the GUI polls ``Player.position_seconds()`` and ``Recorder.level`` from a timer.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from lipsync_studio.config import SAMPLE_RATE
from lipsync_studio.errors import AudioDeviceError, ParameterError

logger = logging.getLogger(__name__)

# Devices run at the pipeline's rate (SAMPLE_RATE); PulseAudio or the driver resamples if it must.

BLOCK_FRAMES = 320
"""20 ms blocks: small enough for a live head, large enough to be safe on a busy machine."""

_QUEUE_BLOCKS = 500
"""Ten seconds of 20 ms blocks: the bound on what can wait for the writer or the converter."""

# libsndfile commands (sndfile.h) that pysoundfile does not wrap: rewrite the WAV header after
# every write, so the file on disk is always complete up to the last block written.
_SFC_SET_UPDATE_HEADER_AUTO = 0x1061
_SF_TRUE = 1


def _sounddevice() -> ModuleType:
    """The sounddevice module, or an AudioDeviceError saying how to get PortAudio."""
    try:
        import sounddevice
    except OSError as exc:
        raise AudioDeviceError(
            f"PortAudio is not available ({exc}); install it (Debian: apt-get install libportaudio2) "
            "to play and record sound"
        ) from exc
    return sounddevice


@dataclass(frozen=True)
class DeviceInfo:
    """One PortAudio device.

    Attributes
    ----------
    index : int, PortAudio device index
    name : str
    hostapi : str, e.g. "ALSA"
    inputs, outputs : int, channel counts
    default_samplerate : float
    """

    index: int
    name: str
    hostapi: str
    inputs: int
    outputs: int
    default_samplerate: float

    @property
    def label(self) -> str:
        return f"{self.name} ({self.hostapi})"


def list_devices(kind: str | None = None) -> list[DeviceInfo]:
    """Every device, or only those with inputs (``kind="input"``) or outputs (``"output"``).

    Raises
    ------
    AudioDeviceError
        when PortAudio is missing or cannot enumerate devices.
    ParameterError
        for a ``kind`` other than None, "input" or "output".
    """
    if kind not in (None, "input", "output"):
        raise ParameterError(f"kind must be None, 'input' or 'output', got {kind!r}")
    sd = _sounddevice()
    try:
        raw: Any = sd.query_devices()
        hostapis: Any = sd.query_hostapis()
    except sd.PortAudioError as exc:
        raise AudioDeviceError(f"could not list sound devices: {exc}") from exc
    devices = [
        DeviceInfo(
            index=int(d["index"]),
            name=str(d["name"]),
            hostapi=str(hostapis[d["hostapi"]]["name"]),
            inputs=int(d["max_input_channels"]),
            outputs=int(d["max_output_channels"]),
            default_samplerate=float(d["default_samplerate"]),
        )
        for d in raw
    ]
    if kind == "input":
        return [d for d in devices if d.inputs > 0]
    if kind == "output":
        return [d for d in devices if d.outputs > 0]
    return devices


def default_device(kind: str) -> DeviceInfo:
    """The system's default input or output device.

    Raises
    ------
    AudioDeviceError
        when there is no such device (e.g. a machine with no sound card).
    """
    sd = _sounddevice()
    pair = sd.default.device
    index = int(pair[0] if kind == "input" else pair[1])
    candidates = list_devices(kind)
    for d in candidates:
        if d.index == index:
            return d
    if candidates:
        return candidates[0]
    raise AudioDeviceError(f"no {kind} sound device found; connect one or start PulseAudio")


def find_device(name_or_index: str | int | None, kind: str) -> DeviceInfo:
    """A device by index, exact name, or name substring; the default one for None."""
    if name_or_index is None or name_or_index == "":
        return default_device(kind)
    candidates = list_devices(kind)
    if isinstance(name_or_index, int):
        for d in candidates:
            if d.index == name_or_index:
                return d
    else:
        for d in candidates:
            if d.name == name_or_index:
                return d
        for d in candidates:
            if str(name_or_index).lower() in d.name.lower():
                return d
    names = ", ".join(d.name for d in candidates) or "none"
    raise AudioDeviceError(f"no {kind} device {name_or_index!r}; the {kind} devices are: {names}")


class Player:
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
        self.samples = samples
        self.sample_rate = int(sample_rate)
        self.loop = loop
        self.device = find_device(device, "output")
        self.blocksize = blocksize
        self.xruns = 0
        self.frames_played = 0
        self._next = 0
        self._seek_to: int | None = None
        self._anchor: tuple[int, float, int] | None = None
        self._finished = threading.Event()
        self._stream: Any = None

    # -- the callback: copies only -------------------------------------------------------------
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
        sd = _sounddevice()
        if self._stream is not None:
            return
        if self._next >= len(self.samples):
            self._next = 0
        self._finished.clear()
        self._anchor = None
        try:
            self._stream = _start_stream(sd.OutputStream, self)
        except sd.PortAudioError as exc:
            self._stream = None
            raise AudioDeviceError(f"could not play on {self.device.label}: {exc}") from exc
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
        self._anchor = None

    @property
    def playing(self) -> bool:
        return self._stream is not None and self._stream.active and not self._finished.is_set()

    @property
    def device_lost(self) -> bool:
        """The stream was started and has stopped by itself: the device went away or failed."""
        return _stream_died(self._stream)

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
            self._anchor = None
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
        if self.loop:
            frame %= n
        return float(np.clip(frame, 0, n)) / self.sample_rate

    def close(self) -> None:
        self.stop()


@dataclass(frozen=True)
class RecordingStats:
    """What a recording did: frames written, xruns and blocks dropped."""

    path: Path
    frames: int
    seconds: float
    xruns: int
    dropped_blocks: int


class Recorder:
    """Record mono audio to a WAV file as it arrives, and hand the blocks to live conversion.

    Parameters
    ----------
    path : the WAV file to write (PCM 16-bit, ``sample_rate``)
    device : name, index or None (the default input)
    sample_rate, blocksize : stream settings; blocks of ``blocksize`` frames

    ``live_blocks()`` yields the recorded blocks in order for a consumer thread; when the
    consumer falls more than ~10 s behind, the oldest blocks are dropped from its queue (never
    from the file) and ``dropped_blocks`` counts them.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        device: str | int | None = None,
        sample_rate: int = SAMPLE_RATE,
        blocksize: int = BLOCK_FRAMES,
    ) -> None:
        self.path = Path(path)
        self.device = find_device(device, "input")
        self.sample_rate = int(sample_rate)
        self.blocksize = int(blocksize)
        self.xruns = 0
        self.dropped_blocks = 0
        self.frames_written = 0
        self.level = 0.0
        """Peak of the last written block, in [0, 1], for a level meter."""
        self._incoming: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=_QUEUE_BLOCKS)
        self._live: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=_QUEUE_BLOCKS)
        self._stream: Any = None
        self._writer: threading.Thread | None = None
        self._error: BaseException | None = None
        self._stopped = threading.Event()

    @property
    def latency_seconds(self) -> float:
        """The input stream's latency as PortAudio reports it (0 before start)."""
        return float(self._stream.latency) if self._stream is not None else 0.0

    @property
    def recording(self) -> bool:
        return self._stream is not None

    @property
    def device_lost(self) -> bool:
        """The stream has stopped by itself (device unplugged, sound server gone); call ``stop()``
        to close the file, which holds everything recorded until then."""
        return _stream_died(self._stream)

    def _callback(self, indata: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
        if status.input_overflow:
            self.xruns += 1
        try:
            self._incoming.put_nowait(indata[:, 0].copy())
        except queue.Full:
            self.dropped_blocks += 1

    def _write_loop(self, sound_file: Any) -> None:
        try:
            while True:
                block = self._incoming.get()
                if block is None:
                    break
                sound_file.write(block)
                sound_file.flush()
                self.frames_written += len(block)
                self.level = float(np.max(np.abs(block))) if len(block) else 0.0
                try:
                    self._live.put_nowait(block)
                except queue.Full:
                    self.dropped_blocks += 1
                    try:
                        self._live.get_nowait()
                        self._live.put_nowait(block)
                    except (queue.Empty, queue.Full):
                        pass
        except Exception as exc:  # noqa: BLE001 - reported to the caller by stop()
            self._error = exc
            logger.exception("writing %s failed", self.path)
        finally:
            sound_file.close()
            self._live.put(None)

    def start(self) -> None:
        """Open the WAV file and the input stream; blocks start arriving at once."""
        import soundfile as sf

        sd = _sounddevice()
        if self._stream is not None:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            sound_file = sf.SoundFile(
                str(self.path), "w", samplerate=self.sample_rate, channels=1, subtype="PCM_16", format="WAV"
            )
        except (OSError, RuntimeError, sf.LibsndfileError) as exc:
            raise AudioDeviceError(
                f"{self.path}: cannot create the recording file ({exc}); pick a writable folder"
            ) from exc
        _update_header_on_every_write(sound_file)
        self._writer = threading.Thread(
            target=self._write_loop, args=(sound_file,), name="lipsync-wav-writer", daemon=True
        )
        self._writer.start()
        try:
            self._stream = _start_stream(sd.InputStream, self)
        except sd.PortAudioError as exc:
            self._stream = None
            self._incoming.put(None)
            self._writer.join()
            raise AudioDeviceError(f"could not record from {self.device.label}: {exc}") from exc
        logger.info("recording from %s to %s", self.device.label, self.path)

    def live_blocks(self, timeout: float = 0.1) -> Iterator[np.ndarray | None]:
        """Recorded blocks [shape=(n,), float32] in order; yields None on each idle ``timeout``.

        Ends after ``stop()`` once every block written has been handed out.
        """
        while True:
            try:
                block = self._live.get(timeout=timeout)
            except queue.Empty:
                yield None
                continue
            if block is None:
                return
            yield block

    def stop(self) -> RecordingStats:
        """Stop the stream, write what is queued, close the file; raises if writing failed."""
        if self._stream is not None:
            stream, self._stream = self._stream, None
            try:
                stream.stop()
                stream.close()
            except Exception as exc:  # noqa: BLE001 - the file is what matters now
                logger.warning("closing the input stream failed: %s", exc)
            self._incoming.put(None)
        if self._writer is not None:
            self._writer.join()
            self._writer = None
        if self._error is not None:
            raise AudioDeviceError(f"{self.path}: the recording could not be written: {self._error}")
        stats = RecordingStats(
            self.path,
            self.frames_written,
            self.frames_written / self.sample_rate,
            self.xruns,
            self.dropped_blocks,
        )
        logger.info("recorded %.2f s to %s (%d xruns)", stats.seconds, self.path, stats.xruns)
        return stats


def _update_header_on_every_write(sound_file: Any) -> None:
    """Ask libsndfile to keep the WAV header current, so an interrupted recording stays readable."""
    try:
        import soundfile as sf

        sf._snd.sf_command(sound_file._file, _SFC_SET_UPDATE_HEADER_AUTO, sf._ffi.NULL, _SF_TRUE)
    except Exception as exc:  # noqa: BLE001 - only crash safety is lost; the file is still written
        logger.warning("libsndfile cannot update the WAV header on each write: %s", exc)


def _stream_died(stream: Any) -> bool:
    if stream is None:
        return False
    try:
        return not bool(stream.active)
    except Exception:  # noqa: BLE001 - a stream that cannot even say is gone
        return True


def rescan_devices() -> None:
    """Make PortAudio look for devices again (it lists them once, when it starts).

    Only call it with no stream open: PortAudio closes every stream when it restarts.
    """
    sd = _sounddevice()
    try:
        sd._terminate()
        sd._initialize()
    except sd.PortAudioError as exc:
        raise AudioDeviceError(f"could not look for sound devices again: {exc}") from exc


def recording_path(folder: Path) -> Path:
    """A new time-stamped WAV path in ``folder``."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = folder / f"recording-{stamp}.wav"
    k = 1
    while path.exists():
        path = folder / f"recording-{stamp}-{k}.wav"
        k += 1
    return path


def _start_stream(stream_class: Any, owner: Any) -> Any:
    """Open and start a mono float32 stream for a Player or Recorder (its rate, block, device)."""
    stream = stream_class(
        samplerate=owner.sample_rate,
        blocksize=owner.blocksize,
        device=owner.device.index,
        channels=1,
        dtype="float32",
        callback=owner._callback,
    )
    stream.start()
    return stream
