"""The Blender add-on's OSC decoder against python-osc (every argument type, nested bundles, our
own VMC frames, malformed packets) and its VMC receiver on plain sockets, imported here from the
zip `lipsync blender-addon` writes."""

from __future__ import annotations

import math
import socket
from typing import Any

import numpy as np
import pytest
from blender_helpers import vmc_frame

# --- the OSC decoder, against python-osc ------------------------------------------------------


def _plain(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def test_osc_decoder_reads_every_argument_type_python_osc_writes(addon) -> None:
    from pythonosc.osc_message import OscMessage
    from pythonosc.osc_message_builder import OscMessageBuilder as B

    b = B(address="/VMC/Ext/Blend/Val")
    arguments: list[tuple[Any, str]] = [
        ("mouthSmileLeft", B.ARG_TYPE_STRING),
        ("", B.ARG_TYPE_STRING),
        ("ÄÖü☺", B.ARG_TYPE_STRING),
        (0.123456789, B.ARG_TYPE_FLOAT),
        (-1.5e-30, B.ARG_TYPE_FLOAT),
        (2.0**-1074, B.ARG_TYPE_DOUBLE),
        (-(2**31), B.ARG_TYPE_INT),
        (2**62 + 3, B.ARG_TYPE_INT64),
        (b"\x00\x01\x02", B.ARG_TYPE_BLOB),
        (0xFF8000C0, B.ARG_TYPE_RGBA),
        ((1, 0x90, 60, 127), B.ARG_TYPE_MIDI),
        (True, B.ARG_TYPE_TRUE),
        (False, B.ARG_TYPE_FALSE),
        (None, B.ARG_TYPE_NIL),
    ]
    for value, kind in arguments:
        b.add_arg(value, kind)
    b.add_arg([1, [2.5, "x"], True], None)
    dgram = b.build().dgram
    address, args = addon.osc.message(dgram)
    reference = OscMessage(dgram)
    assert address == reference.address
    assert _plain(args) == _plain(reference.params)
    assert addon.osc.messages(dgram) == [(address, args)]
    assert addon.osc.messages(B(address="/VMC/Ext/Blend/Apply").build().dgram) == [
        ("/VMC/Ext/Blend/Apply", ())
    ]


def test_osc_decoder_opens_nested_bundles_in_order(addon) -> None:
    from pythonosc.osc_bundle import OscBundle
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    def msg(address: str, *args: Any) -> Any:
        b = OscMessageBuilder(address=address)
        for a in args:
            b.add_arg(a)
        return b.build()

    inner = OscBundleBuilder(IMMEDIATELY)
    inner.add_content(msg("/b", 2))
    inner.add_content(msg("/c", "three"))
    outer = OscBundleBuilder(1234567)
    outer.add_content(msg("/a", 1.0))
    outer.add_content(inner.build())
    outer.add_content(msg("/d"))
    dgram = outer.build().dgram

    def flatten(bundle: OscBundle) -> list[tuple[str, list[Any]]]:
        out: list[tuple[str, list[Any]]] = []
        for item in bundle:
            out += flatten(item) if isinstance(item, OscBundle) else [(item.address, item.params)]
        return out

    got = [(a, list(p)) for a, p in addon.osc.messages(dgram)]
    assert got == flatten(OscBundle(dgram)) == [("/a", [1.0]), ("/b", [2]), ("/c", ["three"]), ("/d", [])]


def test_osc_decoder_reads_our_own_vmc_frames(addon, rng) -> None:
    from lipsync_studio.io.live_out.vmc import BLEND_APPLY, BLEND_VAL, VmcEncoder

    heads = ["jawOpen", "mouthSmile_L", "mouthSmile_R", "browInnerUp_L", "browInnerUp_R", "eyeBlink_L"]
    for casing in ("arkit", "pascal", "lower"):
        for bundled in (True, False):
            encoder = VmcEncoder(heads, casing=casing, vrm_presets=False, bundled=bundled)
            weights = rng.uniform(0, 1, len(heads))
            frames = addon.vmc.VmcFrames(BLEND_VAL, BLEND_APPLY)
            completed = sum(frames.feed(d) for d in encoder.datagrams(weights))
            assert completed == 1
            sent = np.asarray(encoder.values(weights), dtype=np.float32)
            assert list(frames.latest) == list(encoder.names)
            np.testing.assert_array_equal(np.asarray(list(frames.latest.values()), dtype=np.float32), sent)


def test_osc_decoder_refuses_malformed_packets_with_a_reason(addon, rng) -> None:
    from pythonosc.osc_message_builder import OscMessageBuilder

    OscError = addon.osc.OscError
    b = OscMessageBuilder(address="/VMC/Ext/Blend/Val")
    b.add_arg("jawOpen")
    b.add_arg(0.5)
    good = b.build().dgram
    cases = {
        b"": "empty",
        b"hello": "neither",
        b"/VMC/Ext": "terminating zero",
        b"/a\x00\x00,f\x00\x00\x00\x00": "needs 4 bytes",
        b"/a\x00\x00,q\x00\x00": "unknown type tag",
        b"/a\x00\x00sf\x00\x00": "do not start with ','",
        b"/a\x00\x00,]\x00\x00": "never opened",
        b"/a\x00\x00,[\x00\x00": "leave an array open",
        b"/a\x00\x00,b\x00\x00\x00\x00\x00\x10ab\x00\x00": "runs past",
        b"#bundle\x00" + b"\x00" * 8 + b"\x00\x00\x01\x00/VMC": "bundle element",
        b"#bundle\x00" + b"\x00" * 8 + b"\xff\xff\xff\xfc": "bundle element",
        b"#bundle\x00\x00": "shorter than its header",
        b"/a\x00\x00,s\x00\x00\xff\xfe\x00\x00": "not UTF-8",
    }
    for packet, reason in cases.items():
        with pytest.raises(OscError, match=reason):
            addon.osc.messages(packet)
    deep = good
    for _ in range(addon.osc.MAX_BUNDLE_DEPTH + 1):
        deep = b"#bundle\x00" + b"\x00" * 8 + len(deep).to_bytes(4, "big") + deep
    with pytest.raises(OscError, match="nest deeper"):
        addon.osc.messages(deep)
    # Cut short or with bytes flipped, a packet decodes or raises OscError: never anything else.
    for _ in range(2000):
        cut = int(rng.integers(0, len(good) + 1))
        damaged = bytearray(good[:cut])
        for at in rng.integers(0, max(cut, 1), size=int(rng.integers(0, 3))):
            if damaged:
                damaged[int(at) % len(damaged)] ^= int(rng.integers(1, 256))
        try:
            addon.osc.messages(bytes(damaged))
        except OscError:
            pass


# --- the VMC receiver (plain sockets) ---------------------------------------------------------


def _receiver(addon, port: int = 0) -> Any:
    p = addon.product.PRODUCT
    return addon.vmc.VmcReceiver(
        port,
        address="127.0.0.1",
        blend_val=p.blend_val,
        blend_apply=p.blend_apply,
        max_datagrams=p.live_max_datagrams,
        receive_buffer=p.live_receive_buffer,
    )


def test_the_receiver_keeps_the_newest_frame_and_reports_bad_packets(addon) -> None:
    import time

    receiver = _receiver(addon)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert receiver.drain().frames == 0
        to = ("127.0.0.1", receiver.port)
        for d in vmc_frame({"jawOpen": 0.25, "mouthClose": 0.5}) + vmc_frame(
            {"jawOpen": 0.75}, bundled=False
        ):
            out.sendto(d, to)
        out.sendto(b"garbage", to)
        out.sendto(vmc_frame({"jawOpen": math.nan})[0], to)
        out.sendto(vmc_frame({"jawOpen": 7.0})[0], to)  # clamped to [0, 1]
        time.sleep(0.1)
        got = receiver.drain()
        assert (got.datagrams, got.frames, got.bad) == (6, 3, 2)
        # Values persist between frames, as VMC receivers keep them.
        assert got.frame == {"jawOpen": 1.0, "mouthClose": 0.5}
        assert "bad packet from 127.0.0.1" in got.message and "finite number" in got.message
        with pytest.raises(addon.vmc.ReceiverError, match=f"UDP port {receiver.port} is in use"):
            _receiver(addon, receiver.port)
    finally:
        receiver.close()
        out.close()
    _receiver(addon, receiver.port).close()  # closing freed the port
    assert not receiver.is_open and receiver.drain().datagrams == 0
