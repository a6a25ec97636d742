"""Recording to a WAV file as the blocks arrive, with a bounded queue of them for live conversion.

The callback only copies each block into a bounded queue; a writer thread drains it into the
file and into the live queue.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.config import SAMPLE_RATE
from lipsync_studio.errors import AudioDeviceError
from lipsync_studio.io.audio_device.devices import BLOCK_FRAMES, DeviceStream

logger = logging.getLogger(__name__)

_QUEUE_BLOCKS = 500
"""Ten seconds of 20 ms blocks: the bound on what can wait for the writer or the converter."""

# libsndfile commands (sndfile.h) that pysoundfile does not wrap: rewrite the WAV header after
# every write, so the file on disk is always complete up to the last block written.
_SFC_SET_UPDATE_HEADER_AUTO = 0x1061
_SF_TRUE = 1


@dataclass(frozen=True)
class RecordingStats:
    """What a recording did: frames written, xruns and blocks dropped."""

    path: Path
    frames: int
    seconds: float
    xruns: int
    dropped_blocks: int


class Recorder(DeviceStream):
    """Record mono audio to a WAV file as it arrives, and hand the blocks to live conversion.

    Parameters
    ----------
    path : the WAV file to write (PCM 16-bit, ``sample_rate``)
    device : name, index or None (the default input)
    sample_rate, blocksize : stream settings; blocks of ``blocksize`` frames

    ``live_blocks()`` yields the recorded blocks in order for a consumer thread; when the
    consumer falls more than ~10 s behind, the oldest blocks are dropped from its queue (never
    from the file) and ``dropped_blocks`` counts them. When ``device_lost`` turns True (device
    unplugged, sound server gone), ``stop()`` closes the file, which holds everything recorded
    until then.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        device: str | int | None = None,
        sample_rate: int = SAMPLE_RATE,
        blocksize: int = BLOCK_FRAMES,
    ) -> None:
        super().__init__(device, sample_rate=sample_rate, blocksize=blocksize)
        self.path = Path(path)
        self.dropped_blocks = 0
        self.frames_written = 0
        self.level = 0.0
        """Peak of the last written block, in [0, 1], for a level meter."""
        self._incoming: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=_QUEUE_BLOCKS)
        self._live: queue.Queue[np.ndarray | None] = queue.Queue(maxsize=_QUEUE_BLOCKS)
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

    kind = "input"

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
            self._start_stream("record from")
        except AudioDeviceError:
            self._incoming.put(None)
            self._writer.join()
            raise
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


def recording_path(folder: Path) -> Path:
    """A new time-stamped WAV path in ``folder``."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = folder / f"recording-{stamp}.wav"
    k = 1
    while path.exists():
        path = folder / f"recording-{stamp}-{k}.wav"
        k += 1
    return path
