"""FBX binary records: property encoding, node records, and the file header and footer.

Knows bytes only, nothing of heads or tracks (``scene`` builds the nodes). The layout
(binary, little-endian, version 7400):

- a 27-byte header: ``Kaydara FBX Binary  \\0``, bytes 0x1A 0x00, the uint32 version;
- node records: uint32 end offset (absolute), uint32 property count, uint32 property-list
  byte length, uint8 name length, the name, the properties, the nested records, and, when the
  node has a nested list (or no properties at all), a 13-byte all-zero null record closing it;
- a 13-byte null record ending the top level, then the footer.

Property type codes: ``Y`` int16, ``C`` bool, ``I`` int32, ``F`` float32, ``D`` float64,
``L`` int64, ``S`` string and ``R`` raw bytes (uint32 length first), and arrays ``i l f d b``
(uint32 count, uint32 encoding 0 = raw or 1 = zlib, uint32 byte length, data).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable

import numpy as np

FBX_VERSION = 7400

MAGIC = b"Kaydara FBX Binary  \x00\x1a\x00"
NULL_RECORD = b"\x00" * 13
_NAME_CLASS_SEP = "\x00\x01"

# Autodesk's SDK checks the FileId against CreationTime and the footer code; these are the
# values of a file created at the FBX epoch that every SDK version accepts.
FILE_ID = bytes.fromhex("28b32aebb624ccc2bfc8b02aa92bfcf1")
EPOCH_CREATION_TIME = "1970-01-01 10:00:00:000"
_FOOTER_ID = bytes.fromhex("fabcab09d0c8d466b176fb831cf7267e")
_FOOTER_MAGIC = bytes.fromhex("f85a8c6adef5d97eece90ce3758f290b")

_ARRAY_COMPRESS_BYTES = 128
_ZLIB_LEVEL = 1


# ---------------------------------------------------------------------------- property encoding


def boolean(v: bool) -> bytes:
    return b"C" + (b"\x01" if v else b"\x00")


def i32(v: int) -> bytes:
    return b"I" + struct.pack("<i", v)


def i64(v: int) -> bytes:
    return b"L" + struct.pack("<q", v)


def f64(v: float) -> bytes:
    return b"D" + struct.pack("<d", v)


def string(v: str) -> bytes:
    data = v.encode("utf-8")
    return b"S" + struct.pack("<I", len(data)) + data


def raw(v: bytes) -> bytes:
    return b"R" + struct.pack("<I", len(v)) + v


_ARRAY_CODES = {
    np.dtype("<i4"): b"i",
    np.dtype("<i8"): b"l",
    np.dtype("<f4"): b"f",
    np.dtype("<f8"): b"d",
}


def array(values: np.ndarray, dtype: str) -> bytes:
    """An array property of ``dtype`` (``<i4 <i8 <f4 <f8``), zlib-compressed when large.

    Parameters
    ----------
    values : np.ndarray [shape=(...)], flattened in C order
    dtype : the element type written
    """
    a = np.ascontiguousarray(np.asarray(values).reshape(-1), dtype=np.dtype(dtype))
    data = a.tobytes()
    encoding = 0
    if len(data) > _ARRAY_COMPRESS_BYTES:
        data = zlib.compress(data, _ZLIB_LEVEL)
        encoding = 1
    return _ARRAY_CODES[a.dtype] + struct.pack("<III", a.size, encoding, len(data)) + data


def object_name(name: str, cls: str) -> bytes:
    """An object's name property: ``name \\0\\1 class``."""
    return string(name + _NAME_CLASS_SEP + cls)


# ---------------------------------------------------------------------------- node records


class Node:
    """One node record: a name, encoded properties, and a nested list (None for none)."""

    __slots__ = ("name", "props", "children", "_size")

    def __init__(self, name: str, props: Iterable[bytes] = (), children: list[Node] | None = None) -> None:
        self.name = name.encode("ascii")
        self.props = list(props)
        self.children = children
        self._size = -1

    def add(self, name: str, *props: bytes) -> Node:
        """Append a child node without nested list and return it."""
        return self._append(Node(name, props))

    def block(self, name: str, *props: bytes) -> Node:
        """Append a child node with a (so far empty) nested list and return it."""
        return self._append(Node(name, props, []))

    def _append(self, node: Node) -> Node:
        if self.children is None:
            self.children = []
        self.children.append(node)
        return node

    def _has_null_record(self) -> bool:
        return self.children is not None or not self.props

    def size(self) -> int:
        """Bytes of this record with everything nested in it."""
        if self._size < 0:
            n = 13 + len(self.name) + sum(len(p) for p in self.props)
            if self.children:
                n += sum(c.size() for c in self.children)
            if self._has_null_record():
                n += len(NULL_RECORD)
            self._size = n
        return self._size

    def emit(self, offset: int, out: list[bytes]) -> int:
        """Append this record's bytes to ``out``; return the offset after it."""
        end = offset + self.size()
        out.append(
            struct.pack("<IIIB", end, len(self.props), sum(len(p) for p in self.props), len(self.name))
        )
        out.append(self.name)
        out.extend(self.props)
        pos = offset + 13 + len(self.name) + sum(len(p) for p in self.props)
        for child in self.children or ():
            pos = child.emit(pos, out)
        if self._has_null_record():
            out.append(NULL_RECORD)
            pos += len(NULL_RECORD)
        if pos != end:
            raise AssertionError(f"FBX record {self.name!r}: wrote to {pos}, expected {end}")
        return pos


def encode_file(nodes: list[Node], *, version: int = FBX_VERSION) -> bytes:
    """The whole file: header, the top-level ``nodes``, the closing null record and the footer."""
    out: list[bytes] = [MAGIC, struct.pack("<I", version)]
    pos = len(MAGIC) + 4
    for node in nodes:
        pos = node.emit(pos, out)
    out.append(NULL_RECORD)
    pos += len(NULL_RECORD)
    out.append(_FOOTER_ID)
    out.append(b"\x00" * 4)
    pos += len(_FOOTER_ID) + 4
    # The footer pads to a 16-byte boundary, a whole 16 bytes when already aligned.
    pad = (16 - pos % 16) or 16
    out.append(b"\x00" * pad)
    out.append(struct.pack("<I", version))
    out.append(b"\x00" * 120)
    out.append(_FOOTER_MAGIC)
    return b"".join(out)


# ---------------------------------------------------------------------------- Properties70


def prop(parent: Node, name: str, ptype: str, label: str, flags: str, *values: bytes) -> None:
    """A ``P`` record of a Properties70 block: name, type, label, flags, then the values."""
    parent.add("P", string(name), string(ptype), string(label), string(flags), *values)


def prop_int(parent: Node, name: str, v: int) -> None:
    prop(parent, name, "int", "Integer", "", i32(v))


def prop_enum(parent: Node, name: str, v: int) -> None:
    prop(parent, name, "enum", "", "", i32(v))


def prop_double(parent: Node, name: str, v: float) -> None:
    prop(parent, name, "double", "Number", "", f64(v))


def prop_time(parent: Node, name: str, ticks: int) -> None:
    prop(parent, name, "KTime", "Time", "", i64(ticks))


def prop_vector(parent: Node, name: str, ptype: str, label: str, flags: str, v: Iterable[float]) -> None:
    prop(parent, name, ptype, label, flags, *(f64(float(x)) for x in v))
