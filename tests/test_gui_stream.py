"""The Stream panel under Xvfb with the PulseAudio null sink: playback and recording from the
sink's monitor stream VMC to a python-osc server on loopback; a bad host is one line in the
panel; the target is remembered; the live block size chosen reaches the recorder and is
remembered too."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from desktop_env import open_and_wait
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

pytestmark = pytest.mark.usefixtures("desktop")

TIMEOUT_MS = 60000


class Receiver:
    """A VMC receiver on 127.0.0.1: each frame is the dict of Val messages before an Apply."""

    def __init__(self) -> None:
        self.frames: list[dict[str, float]] = []
        self._current: dict[str, float] = {}
        d = Dispatcher()
        d.map("/VMC/Ext/Blend/Val", lambda _a, name, value: self._current.__setitem__(name, value))
        d.map("/VMC/Ext/Blend/Apply", self._apply)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), d)
        self.port = int(self.server.server_address[1])
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def _apply(self, _address: str, *_args: object) -> None:
        self.frames.append(self._current)
        self._current = {}

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def receiver():  # type: ignore[no-untyped-def]
    r = Receiver()
    yield r
    r.close()


@pytest.fixture(scope="module")
def utterance(grid_utts: Path, grid_names: list[str]) -> Path:
    """A clip the small model did not train on."""
    return grid_utts / f"{grid_names[210]}.wav"


@pytest.fixture
def clip(window, qtbot, utterance: Path) -> Path:  # type: ignore[no-untyped-def]
    """The utterance converted in the window, which plays and records on the null sink."""
    open_and_wait(qtbot, window, utterance, timeout_ms=TIMEOUT_MS)
    window.state.set_input_device("pulse")
    window.state.set_output_device("pulse")
    return utterance


def start_stream(qtbot, window, port: int, host: str = "127.0.0.1") -> None:  # type: ignore[no-untyped-def]
    from PySide6.QtCore import Qt

    panel = window.controls.stream
    panel.set_protocol("vmc")
    panel.host.setText(host)
    panel.port.setValue(port)
    qtbot.mouseClick(panel.on_button, Qt.MouseButton.LeftButton)


def packets_per_second(status: str) -> int:
    head = status.split(" packets/s")[0]
    return int(head) if " packets/s" in status and head.isdigit() else 0


@pytest.mark.usefixtures("clip")
def test_playback_streams_the_frames_on_the_audio_clock(qtbot, window, receiver: Receiver) -> None:  # type: ignore[no-untyped-def]
    start_stream(qtbot, window, receiver.port)
    qtbot.waitUntil(lambda: window.stream.streaming, timeout=5000)
    start = 0.8  # GRID clips open with silence: play from where the speech is
    window.playback.seek(start)
    assert window.playback.play()
    # Until the clock has moved through the speech: on a loaded machine the null sink can hold
    # the clock for a second or more before it pulls on, so a count of frames is not enough.
    qtbot.waitUntil(
        lambda: window.state.position >= start + 0.8 and len(receiver.frames) >= 30, timeout=30000
    )
    # The status line counts once a second: packets per second and the receiver.
    panel = window.controls.stream
    qtbot.waitUntil(lambda: packets_per_second(panel.status.text()) > 0, timeout=3000)
    window.playback.stop()
    assert f"packets/s to VMC 127.0.0.1:{receiver.port}" in panel.status.text()
    sender = window.stream.live_sender
    # The sender's thread may still hold frames on a busy machine: let it drain first.
    qtbot.waitUntil(lambda: sender.frames_sent + sender.frames_dropped == sender.frames_queued, timeout=5000)
    qtbot.waitUntil(lambda: len(receiver.frames) == sender.frames_sent, timeout=3000)

    results = window.state.results
    names = window.state.pipeline.names
    weights = np.clip(results.weights[window.state.method], 0.0, 1.0)
    jaw = weights[:, names.index("jawOpen")]
    got = np.array([f["jawOpen"] for f in receiver.frames])
    assert all(set(f) == set(receiver.frames[0]) and len(f) >= 20 for f in receiver.frames)
    # Every frame sent is a frame of the clip (float32 on the wire) and they follow the clock:
    # the frame index never goes back and covers the time played.
    index = np.array([int(np.argmin(np.abs(jaw - v))) for v in got])
    assert np.max(np.abs(jaw[index] - got)) < 1e-6
    moving = index[np.r_[True, np.diff(got) != 0]]
    assert np.all(np.diff(moving) >= 0)
    assert np.ptp(got) > 0.05
    assert index[0] >= round(start * results.fps) - 1
    assert abs(index[-1] - window.state.position * results.fps) <= 0.1 * results.fps + 2


@pytest.mark.usefixtures("clip")
def test_recording_from_the_monitor_streams_the_live_frames(
    qtbot, window, receiver: Receiver, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    from PySide6.QtCore import Qt

    start_stream(qtbot, window, receiver.port)
    qtbot.waitUntil(lambda: window.stream.streaming, timeout=5000)
    window.state.set_loop(True)
    assert window.playback.play()
    assert window.recording.start(tmp_path / "take.wav")
    made: list[np.ndarray] = []
    window.recording.live_worker.frames.connect(
        lambda w, _ms: made.append(w.copy()), Qt.ConnectionType.DirectConnection
    )
    qtbot.waitUntil(lambda: len(receiver.frames) >= 100, timeout=20000)
    sender = window.stream.live_sender
    window.recording.stop()
    window.playback.stop()
    qtbot.waitUntil(lambda: len(receiver.frames) == sender.frames_sent, timeout=3000)
    assert sender.frames_dropped == 0
    jaw = window.state.pipeline.names.index("jawOpen")
    got = np.array([f["jawOpen"] for f in receiver.frames])
    # What the live worker made, in order, is what arrived (the frames made before the test
    # connected its own slot come first).
    sent = np.clip(np.array([w[jaw] for w in made]), 0.0, 1.0)
    np.testing.assert_allclose(got[-len(sent) :], sent[-len(got) :], atol=1e-6)
    assert np.ptp(got) > 0.05  # it heard speech, not silence


@pytest.mark.usefixtures("clip")
def test_the_block_size_reaches_the_recorder_and_is_kept(
    qtbot, window, make_window, model_file: Path, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    from PySide6.QtCore import Qt

    block = window.controls.recording.block_size
    block.setCurrentIndex(block.findData(10))
    window.state.set_loop(True)
    assert window.playback.play()
    assert window.recording.start(tmp_path / "take.wav")
    assert not block.isEnabled()  # a recording keeps the block it started with
    converted: list[int] = []
    worker = window.recording.live_worker
    worker.frames.connect(
        lambda _w, _ms: converted.append(worker.frames_converted), Qt.ConnectionType.DirectConnection
    )
    qtbot.waitUntil(lambda: len(converted) >= 30, timeout=20000)
    assert window.recording.recorder.blocksize == 160
    window.recording.stop()
    window.playback.stop()
    assert block.isEnabled()
    # 10 ms blocks at the features' 10 ms hop: one frame a block (a 20 ms block makes two).
    assert np.median(np.diff(converted)) == 1
    window.close()
    again = make_window(model_file, tmp_path, timeout_ms=TIMEOUT_MS)
    assert again.controls.recording.block_size.currentData() == 10 and again.state.block_ms == 10


@pytest.mark.usefixtures("clip")
def test_a_bad_host_is_one_line_in_the_panel_and_the_stream_stays_off(qtbot, window) -> None:  # type: ignore[no-untyped-def]
    errors = len(window.feedback.errors)
    start_stream(qtbot, window, 39539, host="no-such-host.invalid")
    panel = window.controls.stream
    qtbot.waitUntil(lambda: "streaming is off" in panel.status.text(), timeout=15000)
    assert "no-such-host.invalid" in panel.status.text()
    assert not panel.on_button.isChecked() and not window.stream.streaming
    assert len(window.feedback.errors) == errors  # the panel says it, not a dialog or the status bar
    assert window.playback.play()  # the window carries on
    window.playback.stop()


def test_the_target_is_remembered(qtbot, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from PySide6.QtCore import QSettings

    from lipsync_studio.ui.stream import StreamPanel, load_stream_settings, save_stream_settings

    q = QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat)
    panel = StreamPanel()
    qtbot.addWidget(panel)
    panel.protocol.setCurrentText("Live Link Face")
    assert panel.port.value() == 11111  # the protocol's own default
    panel.host.setText("192.168.1.20")
    panel.subject.setText("Face1")
    save_stream_settings(q, panel)
    q.sync()
    again = StreamPanel()
    qtbot.addWidget(again)
    load_stream_settings(QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat), again)
    target = again.target()
    assert (target.protocol, target.host, target.port, target.subject) == (
        "livelink",
        "192.168.1.20",
        11111,
        "Face1",
    )
    assert again.form.isRowVisible(again.subject) and not again.form.isRowVisible(again.casing)
