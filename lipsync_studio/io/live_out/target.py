"""Where a live stream goes: the protocol, the receiver's address and the protocol's options."""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass

from lipsync_studio.errors import ParameterError

PROTOCOLS: tuple[str, ...] = ("vmc", "livelink")
DEFAULT_PORTS: dict[str, int] = {"vmc": 39539, "livelink": 11111}
"""The receivers' own defaults: VSeeFace, VNyan and Warudo listen for VMC on 39539, Unreal's
Live Link Face source on 11111."""

CASINGS: tuple[str, ...] = ("arkit", "pascal", "lower")
"""How VMC blendshape names are spelt: ``jawOpen``, ``JawOpen`` or ``jawopen`` (receivers differ)."""

_PROTOCOL_NAMES = {"vmc": "VMC", "livelink": "Live Link Face"}
_MAX_NAME_BYTES = 255


@dataclass(frozen=True)
class StreamTarget:
    """One receiver of live weights.

    Attributes
    ----------
    protocol : "vmc" (VMC protocol, OSC over UDP) or "livelink" (Live Link Face, ARKit mode)
    host : name or address of the receiving machine
    port : UDP port, or None for the protocol's default (39539 VMC, 11111 Live Link Face)
    casing : VMC name spelling, one of ``CASINGS``
    vrm_presets : VMC: send the VRM presets A, I, U, E, O and Blink derived from the weights
        instead of the ARKit names, for avatars without perfect sync
    bundled : VMC: one OSC bundle per frame, or separate messages (some receivers reject bundles)
    subject : Live Link Face subject name, as Unreal lists it
    fps : the frame rate Live Link frame times are written at
    """

    protocol: str
    host: str = "127.0.0.1"
    port: int | None = None
    casing: str = "arkit"
    vrm_presets: bool = False
    bundled: bool = True
    subject: str = "LipsyncStudio"
    fps: float = 60.0

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ParameterError(
                f"unknown live protocol {self.protocol!r}; choose from {', '.join(PROTOCOLS)}"
            )
        if not isinstance(self.host, str) or not self.host.strip():
            raise ParameterError("the receiver's host is empty; give a name or an address such as 127.0.0.1")
        if self.port is not None and (
            isinstance(self.port, bool) or not isinstance(self.port, int) or not 1 <= self.port <= 65535
        ):
            raise ParameterError(f"port must be a whole number from 1 to 65535, got {self.port!r}")
        if self.casing not in CASINGS:
            raise ParameterError(f"unknown casing {self.casing!r}; choose from {', '.join(CASINGS)}")
        if not self.subject or len(self.subject.encode("utf-8")) > _MAX_NAME_BYTES:
            raise ParameterError(
                f"the Live Link subject name must be 1 to {_MAX_NAME_BYTES} bytes, got {self.subject!r}"
            )
        if not (math.isfinite(self.fps) and 1.0 <= self.fps <= 1000.0):
            raise ParameterError(f"the Live Link frame rate must be from 1 to 1000 fps, got {self.fps}")

    @property
    def resolved_port(self) -> int:
        """``port``, or the protocol's default."""
        return self.port if self.port is not None else DEFAULT_PORTS[self.protocol]

    @property
    def text(self) -> str:
        """``VMC 127.0.0.1:39539``: the protocol and address, for a status line."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{_PROTOCOL_NAMES[self.protocol]} {host}:{self.resolved_port}"


def parse_address(text: str, *, protocol: str) -> tuple[str, int | None]:
    """``HOST:PORT``, ``HOST``, ``:PORT`` or ``[IPv6]:PORT`` -> (host, port or None).

    Raises
    ------
    ParameterError
        for a port that is not a number from 1 to 65535.
    """
    text = text.strip()
    host, port_text = text, ""
    if text.startswith("["):
        end = text.find("]")
        if end < 0:
            raise ParameterError(f"{text!r}: an IPv6 address needs its closing ']', as in [::1]:39539")
        host, rest = text[1:end], text[end + 1 :]
        if rest and not rest.startswith(":"):
            raise ParameterError(f"{text!r}: expected [ADDRESS]:PORT")
        port_text = rest[1:]
    elif text.count(":") == 1:
        host, port_text = text.split(":")
    host = host.strip() or "127.0.0.1"
    if not port_text:
        return host, None
    try:
        port = int(port_text)
    except ValueError:
        raise ParameterError(
            f"{text!r}: the port {port_text!r} is not a number; write HOST:PORT, "
            f"e.g. 127.0.0.1:{DEFAULT_PORTS.get(protocol, 39539)}"
        ) from None
    if not 1 <= port <= 65535:
        raise ParameterError(f"{text!r}: the port must be from 1 to 65535, got {port}")
    return host, port


def resolve(target: StreamTarget) -> tuple[socket.AddressFamily, str]:
    """The address family and numeric address of ``target.host``, looked up once.

    Raises
    ------
    ParameterError
        for a host that does not resolve, with the name given.
    """
    try:
        infos = socket.getaddrinfo(target.host, target.resolved_port, type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        reason = exc.strerror if isinstance(exc, socket.gaierror) and exc.strerror else str(exc)
        raise ParameterError(
            f"{target.text}: the host {target.host!r} does not resolve ({reason}); "
            "check the name or give an IP address"
        ) from None
    # Prefer IPv4: the receivers named in the README listen on IPv4 sockets.
    infos.sort(key=lambda info: info[0] != socket.AF_INET)
    family, _, _, _, sockaddr = infos[0]
    return family, str(sockaddr[0])
