"""A Live Link Face packet reader the tests own, written from the format Unreal's receiver reads
(``FAppleARKitLiveLinkRemoteListener``: version, device id, subject name, qualified frame time,
count, then the values, all in network byte order), not from our encoder.

The value names follow Apple's ``ARFaceAnchor.BlendShapeLocation`` documentation, region by
region (left eye, right eye, mouth and jaw, eyebrows, cheeks, nose, tongue), then the nine head
and eye rotations Unreal appends.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

_EYE = ("Blink", "LookDown", "LookIn", "LookOut", "LookUp", "Squint", "Wide")
_MOUTH_SIDED = ("Smile", "Frown", "Dimple", "Stretch")
_MOUTH_PAIRS = ("RollLower", "RollUpper", "ShrugLower", "ShrugUpper")
_MOUTH_SIDED_2 = ("Press", "LowerDown", "UpperUp")

APPLE_ORDER: tuple[str, ...] = (
    *(f"eye{part}Left" for part in _EYE),
    *(f"eye{part}Right" for part in _EYE),
    "jawForward", "jawLeft", "jawRight", "jawOpen",
    "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    *(f"mouth{part}{side}" for part in _MOUTH_SIDED for side in ("Left", "Right")),
    *(f"mouth{part}" for part in _MOUTH_PAIRS),
    *(f"mouth{part}{side}" for part in _MOUTH_SIDED_2 for side in ("Left", "Right")),
    "browDownLeft", "browDownRight", "browInnerUp", "browOuterUpLeft", "browOuterUpRight",
    "cheekPuff", "cheekSquintLeft", "cheekSquintRight",
    "noseSneerLeft", "noseSneerRight",
    "tongueOut",
)  # fmt: skip
POSE_ORDER: tuple[str, ...] = tuple(
    f"{what}{axis}" for what in ("Head", "LeftEye", "RightEye") for axis in ("Yaw", "Pitch", "Roll")
)


@dataclass(frozen=True)
class Packet:
    version: int
    device_id: str
    subject: str
    frame_number: int
    sub_frame: float
    rate: tuple[int, int]
    blendshapes: dict[str, float]
    pose: dict[str, float]

    @property
    def seconds(self) -> float:
        """The frame time in seconds: (frame number + sub-frame) / frame rate."""
        return (self.frame_number + self.sub_frame) * self.rate[1] / self.rate[0]


class _Reader:
    def __init__(self, data: bytes) -> None:
        self.data, self.at = data, 0

    def take(self, fmt: str) -> tuple:
        size = struct.calcsize(">" + fmt)
        if self.at + size > len(self.data):
            raise ValueError(f"packet ends at byte {len(self.data)}, needed {self.at + size}")
        out = struct.unpack_from(">" + fmt, self.data, self.at)
        self.at += size
        return out

    def string(self) -> str:
        (n,) = self.take("i")
        if not 0 <= n <= 1024:
            raise ValueError(f"string length {n} is not plausible")
        (raw,) = self.take(f"{n}s")
        return raw.decode("utf-8")


def decode(data: bytes) -> Packet:
    """One datagram -> a Packet; ValueError for anything that is not a whole v6 packet."""
    r = _Reader(data)
    (version,) = r.take("B")
    device_id = r.string()
    subject = r.string()
    frame_number, sub_frame, numerator, denominator = r.take("ifii")
    (count,) = r.take("B")
    values = r.take(f"{count}f")
    if r.at != len(data):
        raise ValueError(f"{len(data) - r.at} bytes left over after the values")
    if count != len(APPLE_ORDER) + len(POSE_ORDER):
        raise ValueError(f"{count} values, Unreal expects 61")
    return Packet(
        version=version,
        device_id=device_id,
        subject=subject,
        frame_number=frame_number,
        sub_frame=sub_frame,
        rate=(numerator, denominator),
        blendshapes=dict(zip(APPLE_ORDER, values[: len(APPLE_ORDER)], strict=True)),
        pose=dict(zip(POSE_ORDER, values[len(APPLE_ORDER) :], strict=True)),
    )
