"""Loopback receivers for the live-out tests: a python-osc server that keeps every VMC message in
order, and a plain UDP socket for Live Link Face packets; and the GRID utterance they stream."""

from __future__ import annotations

import socket
import threading
import time
from typing import Any

from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

UTTERANCE = "bbaf2n"
RATE = 16000


def enlarge_receive_buffer(sock: socket.socket) -> None:
    """4 MB for the kernel to hold datagrams while a receiver in Python is starved of the CPU
    (the default ~200 kB holds about 50 VMC frames)."""
    force = getattr(socket, "SO_RCVBUFFORCE", None)
    try:
        sock.setsockopt(socket.SOL_SOCKET, force or socket.SO_RCVBUF, 4 << 20)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)


class OscReceiver:
    """A python-osc server on a loopback port, handling datagrams one at a time, in order."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, tuple[Any, ...]]] = []
        self.arrivals: list[float] = []
        dispatcher = Dispatcher()
        dispatcher.set_default_handler(self._handle)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), dispatcher)
        enlarge_receive_buffer(self.server.socket)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    def _handle(self, address: str, *args: Any) -> None:
        self.messages.append((address, args))
        self.arrivals.append(time.monotonic())

    def frames(self) -> list[list[tuple[str, float]]]:
        """The (name, value) lists between Apply messages; a trailing partial frame fails."""
        frames: list[list[tuple[str, float]]] = []
        current: list[tuple[str, float]] = []
        for address, args in self.messages:
            if address == "/VMC/Ext/Blend/Val":
                assert len(args) == 2 and isinstance(args[0], str) and isinstance(args[1], float)
                current.append((args[0], args[1]))
            else:
                assert address == "/VMC/Ext/Blend/Apply" and args == ()
                frames.append(current)
                current = []
        assert current == [], "values after the last Apply"
        return frames

    def wait_for(self, count: int, seconds: float = 5.0) -> None:
        """Until ``count`` frames have arrived, or nothing more arrives for 0.3 s."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            seen = len(self.messages)
            if sum(a.endswith("Apply") for a, _ in self.messages) >= count:
                return
            time.sleep(0.3)
            if len(self.messages) == seen:
                return

    def apply_times(self) -> list[float]:
        return [t for (a, _), t in zip(self.messages, self.arrivals, strict=True) if a.endswith("Apply")]

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def udp_receiver() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    enlarge_receive_buffer(sock)
    sock.settimeout(0.5)
    return sock


def drain(sock: socket.socket) -> list[bytes]:
    packets = []
    while True:
        try:
            packets.append(sock.recv(4096))
        except TimeoutError:
            return packets
