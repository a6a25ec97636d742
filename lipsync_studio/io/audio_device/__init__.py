"""Sound devices: listing, playback with an audio clock, and recording streamed to a WAV file.

The PortAudio callbacks do no work: playback copies the next slice of a preloaded clip, and
recording copies each block into a bounded queue. A writer thread drains that queue into the
WAV file (its header rewritten on every write, so a crash loses nothing) and into a second
bounded queue that live conversion reads. Xruns and dropped blocks are counted, never printed.

No Qt here: the GUI polls ``Player.position_seconds()`` and ``Recorder.level`` from a timer.

Devices run at the pipeline's rate, ``SAMPLE_RATE``; PulseAudio or the driver resamples if it
must. One module a job: :mod:`.devices` (listing, lookup, rescan, and the stream both others
open), :mod:`.player` and :mod:`.recorder` (with its WAV writer). The public names are
importable from this package.
"""

from __future__ import annotations

from lipsync_studio.config import SAMPLE_RATE
from lipsync_studio.io.audio_device.devices import (
    BLOCK_FRAMES,
    DeviceInfo,
    default_device,
    find_device,
    list_devices,
    rescan_devices,
)
from lipsync_studio.io.audio_device.player import Player
from lipsync_studio.io.audio_device.recorder import Recorder, RecordingStats, recording_path

__all__ = [
    "BLOCK_FRAMES",
    "SAMPLE_RATE",
    "DeviceInfo",
    "Player",
    "Recorder",
    "RecordingStats",
    "default_device",
    "find_device",
    "list_devices",
    "recording_path",
    "rescan_devices",
]
