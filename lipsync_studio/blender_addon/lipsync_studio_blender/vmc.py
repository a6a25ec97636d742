"""Receiving the VMC protocol's blendshape frames over UDP (no ``bpy``: tested in plain Python).

A sender sends one ``/VMC/Ext/Blend/Val`` message (name, value) per blendshape, then one
``/VMC/Ext/Blend/Apply``: the values gathered so far make a frame. Values persist between
frames, as VMC receivers keep them (a sender may resend only what changed). Other VMC messages
(bones, root, status) are ignored. A datagram that is not OSC, or a Val message without a name
and a finite number, is counted and reported and changes nothing.
"""

from __future__ import annotations

import errno
import math
import socket
from dataclasses import dataclass

from .osc import OscError, messages


class ReceiverError(RuntimeError):
    """The receiver cannot listen (port in use, bad address), with what to do."""


@dataclass(frozen=True)
class Drained:
    """What one drain of the socket found.

    Attributes
    ----------
    datagrams : datagrams read
    frames : complete frames among them (Apply messages)
    bad : datagrams ignored as malformed
    frame : the newest complete frame (name -> value in [0, 1]) if any came, else None
    message : what was wrong with the last bad datagram, else None
    """

    datagrams: int = 0
    frames: int = 0
    bad: int = 0
    frame: dict[str, float] | None = None
    message: str | None = None


class VmcFrames:
    """Blendshape frames put together from VMC messages.

    Parameters
    ----------
    blend_val, blend_apply : the two addresses (``product.PRODUCT.blend_val`` and ``blend_apply``)
    """

    def __init__(self, blend_val: str, blend_apply: str) -> None:
        self.blend_val = blend_val
        self.blend_apply = blend_apply
        self.values: dict[str, float] = {}
        self.latest: dict[str, float] | None = None
        self.frames = 0

    def feed(self, packet: bytes) -> int:
        """Take one datagram; return the number of frames it completed.

        Raises
        ------
        OscError
            for a datagram that is not OSC, or a Val message without a name and a finite value;
            the state is then as before.
        """
        decoded = messages(packet)
        updates: list[tuple[str, float] | None] = []
        for address, args in decoded:
            if address == self.blend_val:
                if (
                    len(args) < 2
                    or not isinstance(args[0], str)
                    or isinstance(args[1], bool)
                    or not isinstance(args[1], (int, float))
                    or not math.isfinite(args[1])
                ):
                    raise OscError(f"{address} needs a name and a finite number, got {args[:2]!r}")
                updates.append((args[0], min(1.0, max(0.0, float(args[1])))))
            elif address == self.blend_apply:
                updates.append(None)
        completed = 0
        for update in updates:
            if update is None:
                self.latest = dict(self.values)
                self.frames += 1
                completed += 1
            else:
                self.values[update[0]] = update[1]
        return completed


class VmcReceiver:
    """A non-blocking UDP socket on a port, and the frames that arrive on it.

    Parameters
    ----------
    port : UDP port to listen on (0: any free port, see ``port``)
    address : the interface's address: ``127.0.0.1`` for this machine only, ``0.0.0.0`` for all
    blend_val, blend_apply : the VMC addresses
    max_datagrams : datagrams one :meth:`drain` reads at most
    receive_buffer : the socket's receive buffer in bytes

    Raises
    ------
    ReceiverError
        when the port is in use or the address cannot be listened on.
    """

    def __init__(
        self,
        port: int,
        *,
        address: str,
        blend_val: str,
        blend_apply: str,
        max_datagrams: int,
        receive_buffer: int,
    ) -> None:
        if not 0 <= port <= 65535:
            raise ReceiverError(f"port {port} is not a UDP port; choose one from 1 to 65535")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
            sock.bind((address, port))
        except OSError as e:
            sock.close()
            if e.errno in (errno.EADDRINUSE, getattr(errno, "WSAEADDRINUSE", -1)):
                raise ReceiverError(
                    f"UDP port {port} is in use by another program (another VMC receiver such as "
                    "VSeeFace?); close it, or choose another port here and in the sender"
                ) from e
            raise ReceiverError(f"cannot listen on {address}:{port}: {e.strerror or e}") from e
        sock.setblocking(False)
        self._sock: socket.socket | None = sock
        self.address = address
        self.port: int = sock.getsockname()[1]
        self.max_datagrams = max_datagrams
        self.frames = VmcFrames(blend_val, blend_apply)
        self.datagrams = 0
        self.bad = 0
        self.last_error: str | None = None

    @property
    def is_open(self) -> bool:
        return self._sock is not None

    def drain(self) -> Drained:
        """Read every datagram waiting (up to ``max_datagrams``) without blocking."""
        if self._sock is None:
            return Drained()
        datagrams = frames = bad = 0
        message = None
        for _ in range(self.max_datagrams):
            try:
                packet, sender = self._sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionResetError:  # Windows reports an earlier send's ICMP error here
                continue
            datagrams += 1
            try:
                frames += self.frames.feed(packet)
            except OscError as e:
                bad += 1
                message = f"ignored a bad packet from {sender[0]}:{sender[1]}: {e}"
        self.datagrams += datagrams
        self.bad += bad
        if message is not None:
            self.last_error = message
        return Drained(
            datagrams=datagrams,
            frames=frames,
            bad=bad,
            frame=self.frames.latest if frames else None,
            message=message,
        )

    def close(self) -> None:
        """Close the socket: the port is free again."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
