"""The VMC encoder's names, casings and VRM presets; `lipsync live` streams a file on the wall
clock without a sound device; a bad host is one line and exit 2, and so is a block size out of
range; a full queue drops its oldest frame, and the queue is bounded in time, so a sender thread
held up for longer than 32 frames drops nothing."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np
import pytest
from pythonosc.osc_message import OscMessage

from lipsync_studio.cli import main
from lipsync_studio.io.live_out import QUEUE_FRAMES, QUEUE_SECONDS, LiveSender, VmcEncoder
from lipsync_studio.pipeline.live import MicrophoneStream


def test_vmc_names_casing_and_vrm_presets() -> None:
    names = (
        "jawOpen",
        "mouthPucker",
        "mouthFunnel",
        "browInnerUp_L",
        "browInnerUp_R",
        "eyeBlink_L",
        "eyeBlink_R",
    )
    w = np.array([0.8, 0.0, 0.0, 0.2, 0.6, 0.0, 0.0])
    pascal = VmcEncoder(names, casing="pascal", vrm_presets=False, bundled=False)
    assert pascal.names == (
        "EyeBlinkLeft",
        "EyeBlinkRight",
        "JawOpen",
        "MouthFunnel",
        "MouthPucker",
        "BrowInnerUp",
    )
    assert dict(zip(pascal.names, pascal.values(w), strict=True))["BrowInnerUp"] == pytest.approx(0.4)
    packets = pascal.packets(w)
    assert len(packets) == len(pascal.names) + 1 and isinstance(packets[-1], OscMessage)
    assert packets[-1].address == "/VMC/Ext/Blend/Apply"
    lower = VmcEncoder(names, casing="lower", vrm_presets=False, bundled=True)
    assert "jawopen" in lower.names and len(lower.packets(w)) == 1
    vrm = VmcEncoder(names, casing="arkit", vrm_presets=True, bundled=True)
    assert vrm.names == ("A", "I", "U", "E", "O", "Blink")

    def presets(**arkit: float) -> dict[str, float]:
        frame = np.array([arkit.get(n.replace("_L", "").replace("_R", ""), 0.0) for n in names])
        return dict(zip(vrm.names, vrm.values(frame).tolist(), strict=True))

    open_jaw = presets(jawOpen=1.0)
    assert open_jaw["A"] == 1.0 and max(v for k, v in open_jaw.items() if k != "A" and k != "O") == 0.0
    assert presets(mouthPucker=1.0)["U"] == 1.0 and presets(mouthPucker=1.0)["A"] == 0.0
    assert presets(mouthFunnel=1.0)["O"] == 1.0
    assert presets(eyeBlink=1.0)["Blink"] == 1.0 and presets()["Blink"] == 0.0


def test_lipsync_live_file_without_sound_device_streams_on_the_wall_clock(
    short_speech, osc, tmp_path
) -> None:
    env = dict(os.environ, PULSE_SERVER="unix:" + str(tmp_path / "no-such-socket"))
    result = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "live", "--file", str(short_speech),
         "--vmc", f"127.0.0.1:{osc.port}", "--casing", "pascal"],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert lines[-1].startswith("done (wall clock)"), result.stdout
    assert any(
        "packets" in line and "level" in line and "latency" in line and "xruns" in line for line in lines[:-1]
    )
    osc.wait_for(148)
    frames, arrivals = osc.frames(), osc.apply_times()
    assert len(frames) >= 140 and "JawOpen" in dict(frames[0])
    # Paced by the clock: 1.5 s of frames take about 1.5 s to arrive, not a burst.
    span = arrivals[-1] - arrivals[0]
    assert 1.2 < span < 2.5, span


def test_bad_host_or_port_is_one_line_and_exit_2(short_speech, capsys) -> None:
    for flag, address in (("--vmc", "no-such-host.invalid:39539"), ("--livelink", "127.0.0.1:99999")):
        code = main(["live", "--file", str(short_speech), flag, address])
        err = capsys.readouterr().err
        assert code == 2, err
        assert err.count("\n") == 1 and err.startswith("lipsync live: error:"), err
    assert "does not resolve" in main_err(["live", "--vmc", "no-such-host.invalid"], capsys)


def test_block_ms_reaches_the_microphone_and_is_checked(capsys, monkeypatch) -> None:
    from lipsync_studio.io.audio_device import BLOCK_FRAMES
    from lipsync_studio.pipeline.live import block_frames, default_block_ms

    assert block_frames(10) == 160 and block_frames(default_block_ms()) == BLOCK_FRAMES == 320
    blocks: list[int] = []

    def run(self: MicrophoneStream, **_: Any) -> Any:
        blocks.append(self.blocksize)
        return self.status()

    monkeypatch.setattr(MicrophoneStream, "run", run)
    assert main(["live", "--block-ms", "10", "--vmc", "127.0.0.1:39539"]) == 0
    assert main(["live", "--vmc", "127.0.0.1:39539"]) == 0
    assert blocks == [160, BLOCK_FRAMES]
    capsys.readouterr()
    err = main_err(["live", "--block-ms", "2"], capsys)
    assert err.count("\n") == 1 and "5 to 100 ms, got 2 ms" in err, err


def main_err(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    return capsys.readouterr().err


def _held_sender(
    *, queue_frames: int = QUEUE_FRAMES, queue_seconds: float = QUEUE_SECONDS
) -> tuple[LiveSender, list[float], threading.Event, threading.Event]:
    """A sender whose packets are each frame's time, and whose thread holds in its first send
    until ``release`` is set (``entered`` says it got there): the network stalled at will."""
    entered, release = threading.Event(), threading.Event()
    sent: list[float] = []

    def transmit(packet: float) -> None:
        entered.set()
        release.wait(5)
        sent.append(packet)

    sender = LiveSender(
        encode=lambda w, t: [t], transmit=transmit, close_transport=lambda: None,
        n_channels=2, target_text="test", queue_frames=queue_frames, queue_seconds=queue_seconds,
    )  # fmt: skip
    return sender, sent, entered, release


def test_full_queue_drops_the_oldest_frame() -> None:
    sender, sent, entered, release = _held_sender(queue_frames=3)
    sender.send(np.zeros(2), frame_time=0.0)
    assert entered.wait(5)
    started = time.perf_counter()
    for t in range(1, 11):
        sender.send(np.zeros(2), frame_time=float(t))
    assert time.perf_counter() - started < 0.5, "send must not wait for the network"
    assert sender.frames_dropped == 7
    release.set()
    sender.close()
    assert sent == [0.0, 8.0, 9.0, 10.0] and sender.frames_sent == 4 and sender.packets_sent == 4
    assert sender.frames_queued == 11 == sender.frames_sent + sender.frames_dropped
    with pytest.raises(Exception, match="closed"):
        sender.send(np.zeros(2), frame_time=11.0)
    with pytest.raises(Exception, match="2 weights"):
        LiveSender(
            encode=lambda w, t: [], transmit=lambda p: None, close_transport=lambda: None,
            n_channels=2, target_text="t",
        ).send(np.zeros(3), frame_time=0.0)  # fmt: skip


def test_queue_is_bounded_in_time_so_a_stalled_sender_thread_drops_nothing() -> None:
    """The sender thread held up while 60 frames come in a burst (0.6 s of frames, as when the
    converter catches up after the machine starved it), more than the old bound of 32 frames:
    none is dropped and all go out in order. A frame that has waited longer than
    ``queue_seconds`` is dropped when the next one comes."""
    assert QUEUE_SECONDS >= 1.0 and QUEUE_FRAMES >= 100 * QUEUE_SECONDS

    sender, sent, entered, release = _held_sender(queue_seconds=QUEUE_SECONDS)
    sender.send(np.zeros(2), frame_time=0.0)
    assert entered.wait(5)
    for k in range(1, 61):
        sender.send(np.zeros(2), frame_time=k / 100)
    release.set()
    sender.close()
    assert sender.frames_dropped == 0 and sent == [k / 100 for k in range(61)]
    assert sender.most_waiting == 60 and sender.longest_wait_seconds > 0

    sender, sent, entered, release = _held_sender(queue_seconds=0.2)
    sender.send(np.zeros(2), frame_time=0.0)
    assert entered.wait(5)
    for k in range(1, 4):
        sender.send(np.zeros(2), frame_time=float(k))
    time.sleep(0.3)
    sender.send(np.zeros(2), frame_time=4.0)
    release.set()
    sender.close()
    assert sender.frames_dropped == 3 and sent == [0.0, 4.0]
    with pytest.raises(Exception, match="positive"):
        LiveSender(
            encode=lambda w, t: [], transmit=lambda p: None, close_transport=lambda: None,
            n_channels=2, target_text="t", queue_seconds=0.0,
        )  # fmt: skip
