"""Live out: stream blendshape weights to other apps as they are made (VMC, Live Link Face).

``open_sender(StreamTarget(...), channel_names=pipeline.names)`` resolves the receiver, opens a
UDP socket and starts a sender thread; ``LiveSender.send(weights, frame_time=t)`` queues one
frame and returns at once. Two protocols:

- :mod:`.vmc`, the VMC protocol (OSC over UDP) that VSeeFace, VNyan, Warudo and VMagicMirror
  receive: ARKit "perfect sync" names in a choice of casing, or VRM presets; bundled or not;
- :mod:`.livelink_face`, the packet of Epic's Live Link Face app, which Unreal's Live Link Face
  source receives.

The head's channels are mapped to ARKit names by ``io.export.name_map`` (:mod:`.names`).
"""

from __future__ import annotations

import socket
from collections.abc import Sequence
from typing import Any, cast

from lipsync_studio.errors import ParameterError
from lipsync_studio.io.live_out.livelink_face import LiveLinkFaceEncoder
from lipsync_studio.io.live_out.names import ARFACEANCHOR_ORDER, VRM_PRESETS, ArkitMix
from lipsync_studio.io.live_out.sender import QUEUE_FRAMES, QUEUE_SECONDS, LiveSender
from lipsync_studio.io.live_out.target import (
    CASINGS,
    DEFAULT_PORTS,
    PROTOCOLS,
    StreamTarget,
    parse_address,
    resolve,
)
from lipsync_studio.io.live_out.vmc import VmcEncoder

__all__ = [
    "ARFACEANCHOR_ORDER",
    "CASINGS",
    "DEFAULT_PORTS",
    "PROTOCOLS",
    "QUEUE_FRAMES",
    "QUEUE_SECONDS",
    "VRM_PRESETS",
    "ArkitMix",
    "LiveLinkFaceEncoder",
    "LiveSender",
    "StreamTarget",
    "VmcEncoder",
    "open_sender",
    "parse_address",
]


def open_sender(
    target: StreamTarget,
    *,
    channel_names: Sequence[str],
    queue_frames: int = QUEUE_FRAMES,
    queue_seconds: float = QUEUE_SECONDS,
) -> LiveSender:
    """Resolve the receiver's host, open a UDP socket to it and start its sender thread.

    Parameters
    ----------
    target : the receiver and the protocol's options
    channel_names : the head's channels (``Pipeline.names``), the order of every frame's weights
    queue_frames : frames that may wait before the oldest is dropped
    queue_seconds : how long a frame may wait before it is dropped

    Raises
    ------
    ParameterError
        for a host that does not resolve, a bad port, or channels none of which has an ARKit
        name. A receiver that is absent is not an error: UDP sends regardless.
    """
    family, address = resolve(target)
    port = target.resolved_port
    names = tuple(channel_names)
    transmit: Any
    if target.protocol == "vmc":
        from pythonosc.udp_client import UDPClient

        vmc = VmcEncoder(names, casing=target.casing, vrm_presets=target.vrm_presets, bundled=target.bundled)
        client = _open(lambda: UDPClient(address, port, family=family), target)

        def encode(weights: Any, frame_time: float) -> list[Any]:
            return vmc.datagrams(weights)

        def transmit(packet: bytes) -> None:
            client.send(cast(Any, _Datagram(packet)))

        close = client.close
    else:
        livelink = LiveLinkFaceEncoder(names, subject=target.subject, fps=target.fps)
        sock = _open(lambda: socket.socket(family, socket.SOCK_DGRAM), target)
        destination = (address, port)

        def encode(weights: Any, frame_time: float) -> list[Any]:
            return [livelink.packet(weights, frame_time=frame_time)]

        def transmit(packet: bytes) -> None:
            sock.sendto(packet, destination)

        close = sock.close
    return LiveSender(
        encode=encode,
        transmit=transmit,
        close_transport=close,
        n_channels=len(names),
        target_text=target.text,
        queue_frames=queue_frames,
        queue_seconds=queue_seconds,
    )


class _Datagram:
    """Bytes as ``UDPClient.send`` takes them: it sends ``content.dgram``."""

    __slots__ = ("dgram",)

    def __init__(self, dgram: bytes) -> None:
        self.dgram = dgram


def _open(make: Any, target: StreamTarget) -> Any:
    try:
        return make()
    except OSError as exc:
        raise ParameterError(f"{target.text}: cannot open a UDP socket ({exc.strerror or exc})") from None
