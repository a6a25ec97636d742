"""The sound devices PortAudio offers: listing, lookup by name or index, rescanning, and
``DeviceStream``, the mono float32 stream the player and the recorder each open on one."""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from lipsync_studio.errors import AudioDeviceError, ParameterError

BLOCK_FRAMES = 320
"""20 ms blocks: small enough for a live head, large enough to be safe on a busy machine."""


def portaudio() -> ModuleType:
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
    sd = portaudio()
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
    sd = portaudio()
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


def rescan_devices() -> None:
    """Make PortAudio look for devices again (it lists them once, when it starts).

    Only call it with no stream open: PortAudio closes every stream when it restarts.
    """
    sd = portaudio()
    try:
        sd._terminate()
        sd._initialize()
    except sd.PortAudioError as exc:
        raise AudioDeviceError(f"could not look for sound devices again: {exc}") from exc


class DeviceStream:
    """What the player and the recorder share: a device of one ``kind``, the stream's rate and
    block size, and the one mono float32 PortAudio stream whose callback (``_callback``, which
    only copies) each serves.

    Parameters
    ----------
    device : name, index or None (the default device of ``kind``)
    sample_rate, blocksize : stream settings, in Hz and frames
    """

    kind = ""
    """``"output"`` or ``"input"``."""

    def __init__(self, device: str | int | None, *, sample_rate: int, blocksize: int) -> None:
        self.device = find_device(device, self.kind)
        self.sample_rate = int(sample_rate)
        self.blocksize = int(blocksize)
        self.xruns = 0
        self._stream: Any = None

    def _callback(self, data: np.ndarray, frames: int, time_info: Any, status: Any) -> None:
        raise NotImplementedError

    def _start_stream(self, doing: str) -> None:
        """Open and start the stream; an ``AudioDeviceError`` saying what could not be done
        (``doing``, e.g. "play on") on which device, when PortAudio refuses."""
        sd = portaudio()
        stream_class = sd.OutputStream if self.kind == "output" else sd.InputStream
        try:
            stream = stream_class(
                samplerate=self.sample_rate,
                blocksize=self.blocksize,
                device=self.device.index,
                channels=1,
                dtype="float32",
                callback=self._callback,
            )
            stream.start()
        except sd.PortAudioError as exc:
            raise AudioDeviceError(f"could not {doing} {self.device.label}: {exc}") from exc
        self._stream = stream

    @property
    def device_lost(self) -> bool:
        """The stream was started and has stopped by itself: its device went away or failed."""
        if self._stream is None:
            return False
        try:
            return not bool(self._stream.active)
        except Exception:  # noqa: BLE001 - a stream that cannot even say is gone
            return True
