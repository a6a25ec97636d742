"""FBX bytes without external readers: time units, header, footer and record chain, the creation
time, and the head channels FBX and glTF need."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from export_helpers import smooth_track
from readers.heads import SMALL_NAMES, small_head

from lipsync_studio.errors import ExportError
from lipsync_studio.io.export import prepare_exports, write_exports
from lipsync_studio.io.export.fbx import KTIME_PER_SECOND, encode_fbx, ktimes, time_mode
from lipsync_studio.io.export.gltf import build_gltf


def test_fbx_time_units() -> None:
    assert KTIME_PER_SECOND == 46186158000
    assert ktimes(4, 30.0).tolist() == [0, 1539538600, 3079077200, 4618615800]
    assert ktimes(2, 24.0)[1] * 24 == KTIME_PER_SECOND
    assert time_mode(30.0) == 6 and time_mode(24.0) == 11 and time_mode(25.0) == 10
    assert time_mode(100.0) == 2 and time_mode(60.0) == 3 and time_mode(50.0) == 4


def test_fbx_header_footer_and_record_chain(rng: np.random.Generator) -> None:
    head = small_head()
    data = encode_fbx(smooth_track(SMALL_NAMES, 12, 30.0, rng), head)
    assert data[:23] == b"Kaydara FBX Binary  \x00\x1a\x00"
    assert struct.unpack("<I", data[23:27])[0] == 7400
    assert data[-16:] == bytes.fromhex("f85a8c6adef5d97eece90ce3758f290b")
    assert struct.unpack("<I", data[-140:-136])[0] == 7400
    # Walk the top-level records by their end offsets to the 13-byte null record.
    pos, names = 27, []
    while True:
        end, n_props, props_len, name_len = struct.unpack("<IIIB", data[pos : pos + 13])
        if end == 0:
            break
        names.append(data[pos + 13 : pos + 13 + name_len].decode())
        assert end > pos
        pos = end
    assert names[:2] == ["FBXHeaderExtension", "FileId"]
    assert {"GlobalSettings", "Definitions", "Objects", "Connections", "Takes"} <= set(names)
    after_id = pos + 13 + 16 + 4
    pad = (16 - after_id % 16) or 16
    assert len(data) == after_id + pad + 4 + 120 + 16


def _fbx_records(data: bytes, pos: int = 27, end: int | None = None, path: str = ""):
    """(path, props start, props end) of every record below ``pos``, walked by end offsets."""
    end = len(data) if end is None else end
    while pos < end:
        rec_end, _, props_len, name_len = struct.unpack("<IIIB", data[pos : pos + 13])
        if rec_end == 0:
            return
        name = f"{path}/{data[pos + 13 : pos + 13 + name_len].decode()}"
        props = pos + 13 + name_len
        yield name, props, props + props_len
        yield from _fbx_records(data, props + props_len, rec_end, name)
        pos = rec_end


def test_fbx_bytes_depend_on_the_creation_time_only_in_its_fields(rng: np.random.Generator) -> None:
    from datetime import datetime

    head, track = small_head(), smooth_track(SMALL_NAMES, 12, 30.0, rng)
    when = datetime(2024, 5, 6, 7, 8, 9, 123000)
    first = encode_fbx(track, head, creation_time=when)
    assert encode_fbx(track, head, creation_time=when) == first
    later = encode_fbx(track, head, creation_time=datetime(2025, 12, 31, 23, 59, 58, 7000))
    assert len(later) == len(first)
    stamp = {
        name.rsplit("/", 1)[1]: (start, stop)
        for name, start, stop in _fbx_records(later)
        if name.startswith("/FBXHeaderExtension/CreationTimeStamp/")
    }
    fields = ("Year", "Month", "Day", "Hour", "Minute", "Second", "Millisecond")
    # Each field is one int32 property: type code I, then the value.
    assert [struct.unpack("<ci", later[slice(*stamp[f])]) for f in fields] == [
        (b"I", v) for v in (2025, 12, 31, 23, 59, 58, 7)
    ]
    changed = np.flatnonzero(np.frombuffer(first, np.uint8) != np.frombuffer(later, np.uint8))
    in_fields = np.zeros(len(first), dtype=bool)
    for f in fields:
        in_fields[slice(*stamp[f])] = True
    assert changed.size > 0 and in_fields[changed].all()


def test_fbx_and_gltf_need_the_head_channels(rng: np.random.Generator, tmp_path: Path) -> None:
    track = smooth_track(("jawOpen", "other"), 5, 30.0, rng)
    with pytest.raises(ExportError, match="give a head"):
        write_exports(track, None, fbx=tmp_path / "t.fbx")
    with pytest.raises(ExportError, match="retarget"):
        encode_fbx(track, small_head())
    with pytest.raises(ExportError, match="glTF export: .* retarget"):
        build_gltf(track, small_head())
    out, head = prepare_exports(track, small_head())
    assert out.names == SMALL_NAMES
    np.testing.assert_allclose(out.weights[:, 0], track.weights[:, 0])
    assert np.all(out.weights[:, 1:] == 0)
    assert out.head["name"] == "small"
