"""A decoder of OSC 1.0 packets: messages and (nested) bundles, every standard argument type.

Blender's Python has no OSC library, and the VMC protocol needs only the decoding, so this is
ours. A packet is a message (an address starting with ``/``, a type tag string starting with
``,``, then the arguments, each padded to 4 bytes, big-endian) or a bundle (``#bundle``, an
8-byte time tag, then elements, each an int32 size followed by a message or a bundle). Anything
else, or a packet cut short, raises :class:`OscError` saying what was wrong; a decoder never
reads past the packet.
"""

from __future__ import annotations

import math
import struct
from typing import Any

BUNDLE_TAG = b"#bundle\x00"
MAX_BUNDLE_DEPTH = 8
"""Bundles inside bundles deeper than this are refused (a hostile packet could recurse)."""

Message = tuple[str, tuple[Any, ...]]
"""An OSC message: its address and its arguments, in order."""


class OscError(ValueError):
    """A packet that is not OSC 1.0, with the reason."""


def _string(data: bytes, at: int) -> tuple[str, int]:
    end = data.find(b"\x00", at)
    if end < 0:
        raise OscError(f"a string at byte {at} has no terminating zero byte")
    after = at + (end - at) // 4 * 4 + 4
    if after > len(data):
        raise OscError(f"a string at byte {at} is not padded to a multiple of 4 bytes")
    try:
        return data[at:end].decode("utf-8"), after
    except UnicodeDecodeError as e:
        raise OscError(f"a string at byte {at} is not UTF-8 ({e.reason})") from e


def _fixed(data: bytes, at: int, fmt: str) -> tuple[Any, int]:
    size = struct.calcsize(fmt)
    if at + size > len(data):
        raise OscError(f"an argument at byte {at} needs {size} bytes, the packet ends at {len(data)}")
    return struct.unpack_from(fmt, data, at)[0], at + size


def _blob(data: bytes, at: int) -> tuple[bytes, int]:
    size, at = _fixed(data, at, ">i")
    if size < 0:
        raise OscError(f"a blob at byte {at - 4} has a negative size ({size})")
    end = at + size
    after = end + (-size % 4)
    if after > len(data):
        raise OscError(f"a blob at byte {at - 4} of {size} bytes runs past the packet's end")
    return data[at:end], after


_FIXED = {"i": ">i", "f": ">f", "h": ">q", "t": ">Q", "d": ">d", "r": ">I"}
_NO_DATA = {"T": True, "F": False, "N": None, "I": math.inf}


def message(data: bytes) -> Message:
    """Decode one OSC message: (address, arguments)."""
    address, at = _string(data, 0)
    if not address.startswith("/"):
        raise OscError(f"the address {address[:40]!r} does not start with '/'")
    if at == len(data):
        return address, ()
    tags, at = _string(data, at)
    if not tags.startswith(","):
        raise OscError(f"the type tags {tags[:40]!r} of {address} do not start with ','")
    stack: list[list[Any]] = [[]]
    for tag in tags[1:]:
        value: Any
        if tag in _FIXED:
            value, at = _fixed(data, at, _FIXED[tag])
        elif tag in ("s", "S"):
            value, at = _string(data, at)
        elif tag == "b":
            value, at = _blob(data, at)
        elif tag == "c":
            code, at = _fixed(data, at, ">I")
            try:
                value = chr(code)
            except (ValueError, OverflowError) as e:
                raise OscError(f"a char argument of {address} is not a character ({code})") from e
        elif tag == "m":
            if at + 4 > len(data):
                raise OscError(f"a MIDI argument of {address} runs past the packet's end")
            value, at = tuple(data[at : at + 4]), at + 4
        elif tag in _NO_DATA:
            value = _NO_DATA[tag]
        elif tag == "[":
            stack.append([])
            continue
        elif tag == "]":
            if len(stack) == 1:
                raise OscError(f"the type tags {tags!r} of {address} close an array never opened")
            value = stack.pop()
        else:
            raise OscError(f"{address} has an unknown type tag {tag!r}")
        stack[-1].append(value)
    if len(stack) != 1:
        raise OscError(f"the type tags {tags!r} of {address} leave an array open")
    return address, tuple(stack[0])


def messages(packet: bytes, *, _depth: int = 0) -> list[Message]:
    """Every message in an OSC packet, in order, bundles opened (their time tags dropped).

    Parameters
    ----------
    packet : one UDP datagram

    Returns
    -------
    list of (address, arguments)

    Raises
    ------
    OscError
        for anything that is not a well-formed OSC 1.0 message or bundle.
    """
    data = bytes(packet)
    if not data:
        raise OscError("the packet is empty")
    if not data.startswith(BUNDLE_TAG):
        if data[:1] != b"/":
            raise OscError(f"the packet starts with {data[:8]!r}, neither '/' nor '#bundle'")
        return [message(data)]
    if _depth >= MAX_BUNDLE_DEPTH:
        raise OscError(f"bundles nest deeper than {MAX_BUNDLE_DEPTH}")
    if len(data) < 16:
        raise OscError("the bundle is shorter than its header (16 bytes)")
    at = 16
    out: list[Message] = []
    while at < len(data):
        size, at = _fixed(data, at, ">i")
        if size <= 0 or size % 4 or at + size > len(data):
            raise OscError(
                f"a bundle element at byte {at - 4} has size {size}: not a positive multiple of 4 "
                f"within the {len(data)}-byte packet"
            )
        out += messages(data[at : at + size], _depth=_depth + 1)
        at += size
    return out
