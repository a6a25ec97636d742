"""The sound devices PortAudio offers: listing, lookup by name or index, rescanning, and the
mono float32 stream that the player and the recorder open on one."""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any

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


def start_stream(stream_class: Any, owner: Any) -> Any:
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


def stream_died(stream: Any) -> bool:
    """A stream that was started has stopped by itself (its device went away or failed)."""
    if stream is None:
        return False
    try:
        return not bool(stream.active)
    except Exception:  # noqa: BLE001 - a stream that cannot even say is gone
        return True
