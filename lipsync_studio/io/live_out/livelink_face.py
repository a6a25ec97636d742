"""Live Link Face (ARKit mode) packets: what Unreal's Live Link Face source reads over UDP.

One datagram a frame, every number big-endian (Unreal's network-byte-order serialiser):

=======  ============================================================================
bytes    field
=======  ============================================================================
1        packet version, uint8 = 6 (6 added the qualified frame time)
4 + n    device id: int32 length n, then n bytes of UTF-8 (a 36-character UUID)
4 + m    subject name: int32 length m, then m bytes of UTF-8
16       frame time: int32 frame number, float32 sub-frame in [0, 1), then the frame
         rate as int32 numerator and int32 denominator (an ``FQualifiedFrameTime``)
1        value count, uint8 = 61
244      61 float32: the 52 ARKit blendshapes in Apple's ``ARFaceAnchor`` order
         (``names.ARFACEANCHOR_ORDER``), then head yaw, pitch, roll, left eye yaw, pitch,
         roll, right eye yaw, pitch, roll (radians; always 0 here: no head pose is known)
=======  ============================================================================

A receiver drops a packet whose version or count differs, so both are fixed. The frame time is
the frame's time in seconds times the frame rate: its whole part is the frame number, the rest
the sub-frame. The device id is a UUID derived from the subject name, so a restarted stream
shows up in Unreal as the same device.
"""

from __future__ import annotations

import math
import struct
import uuid
from collections.abc import Sequence
from fractions import Fraction

import numpy as np

from lipsync_studio.io.live_out.names import ARFACEANCHOR_ORDER, ArkitMix

PACKET_VERSION = 6
VALUE_COUNT = 61
POSE_VALUES = VALUE_COUNT - len(ARFACEANCHOR_ORDER)

_FRAME_TIME = struct.Struct(">ifii")
_LAST_SUB_FRAME = float(np.nextafter(np.float32(1.0), np.float32(0.0)))
"""The largest float32 below 1: the sub-frame stays in [0, 1) once written as float32."""
_VALUES = struct.Struct(f">B{VALUE_COUNT}f")


def frame_rate_fraction(fps: float) -> tuple[int, int]:
    """``fps`` as the (numerator, denominator) Unreal expects: 60 -> (60, 1), 29.97 -> (30000, 1001)."""
    rate = Fraction(fps).limit_denominator(1001)
    return rate.numerator, rate.denominator


def _string(text: str) -> bytes:
    data = text.encode("utf-8")
    return struct.pack(">i", len(data)) + data


class LiveLinkFaceEncoder:
    """Head weights and a frame time -> one Live Link Face packet.

    Parameters
    ----------
    channel_names : the head's channels, [len C]
    subject : subject name
    fps : frame rate of the frame times
    """

    def __init__(self, channel_names: Sequence[str], *, subject: str, fps: float) -> None:
        self._matrix = ArkitMix(channel_names).in_order(ARFACEANCHOR_ORDER)
        self.subject = subject
        self.device_id = str(uuid.uuid5(uuid.NAMESPACE_URL, f"lipsync-studio/live-link-face/{subject}"))
        self.rate = frame_rate_fraction(fps)
        self._fps = self.rate[0] / self.rate[1]
        self._header = struct.pack(">B", PACKET_VERSION) + _string(self.device_id) + _string(subject)
        self._pose = (0.0,) * POSE_VALUES

    def values(self, weights: np.ndarray) -> np.ndarray:
        """The 52 ARKit values [shape=(52,)] in ``ARFACEANCHOR_ORDER``, in [0, 1]."""
        return np.clip(self._matrix @ weights, 0.0, 1.0)

    def packet(self, weights: np.ndarray, *, frame_time: float) -> bytes:
        """The packet for head weights [shape=(C,)] at ``frame_time`` seconds (>= 0)."""
        # Rounded to a millionth of a frame first: 0.29 s * 100 is 28.999999999999996, frame 29.
        frames = round(max(frame_time, 0.0) * self._fps, 6)
        frame = math.floor(frames)
        sub = min(frames - frame, _LAST_SUB_FRAME)
        return (
            self._header
            + _FRAME_TIME.pack(frame, sub, *self.rate)
            + _VALUES.pack(VALUE_COUNT, *self.values(weights).tolist(), *self._pose)
        )
