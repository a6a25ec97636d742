"""The Blender add-on's live mode in Blender 5.0.1: it receives ``lipsync live --file`` while the
test drains a copy of the stream, applies the frames sent in order, says when its port is in use
or a packet is bad, and records a frame as keys."""

from __future__ import annotations

import base64
import json
import socket
import threading
from pathlib import Path
from typing import Any

import pytest
from blender_helpers import LIPSYNC, run_blender, vmc_frame

from lipsync_studio.io.export.name_map import arkit_name


class Capture(threading.Thread):
    """Every datagram sent to a local UDP port, until stopped."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.datagrams: list[bytes] = []
        self.stopping = threading.Event()

    def run(self) -> None:
        while not self.stopping.is_set():
            try:
                self.datagrams.append(self.sock.recv(65536))
            except TimeoutError:
                continue
        self.sock.close()

    def frames(self) -> list[dict[str, float]]:
        """The VMC frames, decoded by python-osc."""
        from pythonosc.osc_bundle import OscBundle
        from pythonosc.osc_message import OscMessage

        values: dict[str, float] = {}
        out = []

        def take(item: Any) -> None:
            if isinstance(item, OscBundle):
                for inner in item:
                    take(inner)
            elif item.address == "/VMC/Ext/Blend/Val":
                values[item.params[0]] = item.params[1]
            elif item.address == "/VMC/Ext/Blend/Apply":
                out.append(dict(values))

        for d in self.datagrams:
            take(OscBundle(d) if OscBundle.dgram_is_bundle(d) else OscMessage(d))
        return out


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = int(s.getsockname()[1])
    s.close()
    return port


def test_live_mode_drives_the_shape_keys_from_lipsync_live(
    addon_zip: Path, first_reference, tmp_path: Path
) -> None:
    _, glb, utt = first_reference
    capture = Capture()
    capture.start()
    port = free_port()
    plan = {
        "scene": "live",
        "zip": str(addon_zip),
        "head": str(glb),
        "port": port,
        "timeout": 120,
        "live_command": [
            str(LIPSYNC),
            "live",
            "--file",
            str(utt),
            "--vmc",
            f"127.0.0.1:{port}",
            "--vmc",
            f"127.0.0.1:{capture.port}",
            "--output",
            "none",
            "--casing",
            "lower",
        ],
        "one_frame": base64.b64encode(vmc_frame({"jawopen": 0.75, "mouthclose": 0.25})[0]).decode(),
    }
    try:
        out = run_blender(plan, tmp_path)
    finally:
        capture.stopping.set()
        capture.join(timeout=5)
    assert out["child"]["code"] == 0, out["child"]
    assert "is in use by another program" in out["in_use"] and not out["running_after_in_use"]
    assert out["bad"]["bad"] == 2 and "ignored a bad packet" in out["bad"]["message"]
    assert "2 bad packets" in " ".join(out["bad"]["status"])

    sent = capture.frames()
    assert len(sent) > 200, f"lipsync live sent {len(sent)} frames of a 3 s file"
    applied = out["applied"]
    assert len(applied) >= len(sent) / 2, (
        f"{len(applied)} of {len(sent)} frames applied ({out['drains']} drains)"
    )
    # The frames applied are frames python-osc decoded from the stream, in the order sent.
    stream = [json.dumps(f, sort_keys=True) for f in sent]
    at = 0
    for k, a in enumerate(applied):
        shown = json.dumps(a["frame"], sort_keys=True)
        while at < len(stream) and stream[at] != shown:
            at += 1
        assert at < len(stream), f"frame {k} applied is not one sent (after the one before it)"
        at += 1
    moved = 0.0
    for a in applied:
        for key, value in a["keys"].items():
            assert 0.0 <= value <= 1.0
            name = arkit_name(key)
            want = a["frame"].get(name.lower()) if name else None
            assert want is not None, f"{key} got no VMC name"
            assert value == pytest.approx(want, abs=1e-6), key
        moved = max(moved, a["keys"]["jawOpen"])
    assert moved > 0.1, "the jaw never opened"

    rec = out["recorded"]
    assert rec["frame"] == 7
    assert rec["applied"]["jawOpen"] == 0.75 and rec["applied"]["mouthClose"] == 0.25
    assert rec["keys"]["values"]["jawOpen"] == [0.75]
    assert all(count == 1 for count, _ in rec["keys"]["keyframes"].values())
    assert not out["running_after_stop"] and out["port_free_after_stop"]
