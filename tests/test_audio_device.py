"""Playback and recording through a private PulseAudio null sink: what is played is heard."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from desktop_env import pulseaudio_null_sink

from lipsync_studio.errors import AudioDeviceError, ParameterError
from lipsync_studio.io.audio_device import Player, Recorder, find_device, list_devices, recording_path

RATE = 16000


@pytest.fixture(scope="module", autouse=True)
def pulse(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with pulseaudio_null_sink(tmp_path_factory.mktemp("pulse")) as server:
        old = os.environ.get("PULSE_SERVER")
        os.environ["PULSE_SERVER"] = server
        yield server
        if old is None:
            os.environ.pop("PULSE_SERVER", None)
        else:
            os.environ["PULSE_SERVER"] = old


def sine(freq: float, seconds: float, amplitude: float = 0.5) -> np.ndarray:
    t = np.arange(int(seconds * RATE)) / RATE
    return (amplitude * np.sin(2 * np.pi * freq * t)).astype(np.float32)


def dominant_frequency(x: np.ndarray, rate: int) -> float:
    spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    return float(np.fft.rfftfreq(len(x), 1.0 / rate)[np.argmax(spectrum)])


def test_devices_are_listed() -> None:
    outputs, inputs = list_devices("output"), list_devices("input")
    assert any(d.name == "pulse" for d in outputs)
    assert any(d.name == "pulse" for d in inputs)
    assert all(d.outputs > 0 for d in outputs) and all(d.inputs > 0 for d in inputs)


def test_unknown_device_says_which_exist() -> None:
    with pytest.raises(AudioDeviceError, match="pulse"):
        find_device("no such sound card", "output")
    with pytest.raises(ParameterError):
        list_devices("sideways")


def test_empty_clip_is_refused() -> None:
    with pytest.raises(ParameterError, match="empty"):
        Player(np.zeros(0, np.float32), device="pulse")


def wait_until(predicate, seconds: float = 8.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_player_clock_follows_the_frames_played() -> None:
    player = Player(sine(300, 3.0), device="pulse")
    player.start()
    try:
        # PulseAudio may take a second to start pulling on a loaded machine; the clock waits too.
        assert wait_until(lambda: player.position_seconds() > 0.1), "playback never started"
        readings = []
        for _ in range(40):
            time.sleep(0.02)
            readings.append((player.position_seconds(), player.frames_played / RATE))
        # The clock never runs ahead of what was handed to the device, and it moves.
        assert all(pos <= handed + 1e-6 for pos, handed in readings)
        assert readings[-1][0] > readings[0][0] + 0.3
        deadline = time.monotonic() + 5
        deadline += 3.0
        while not player.finished and time.monotonic() < deadline:
            time.sleep(0.05)
        assert player.finished
        assert player.position_seconds() == pytest.approx(3.0, abs=1e-3)
    finally:
        player.stop()


def test_player_clock_never_runs_backwards_when_a_late_block_arrives() -> None:
    """The clock is the last block's start plus the time since its first sample's DAC time,
    capped at the block's end. When callbacks run late, the clock reaches that cap; the next
    block's anchor then has its first sample still in the device buffer (negative elapsed
    time), which used to put the clock back by up to a block, and the Stream panel sent a frame
    it had already sent. Driven here with known stream times and 10 ms blocks."""
    from types import SimpleNamespace

    player = Player(sine(300, 3.0), device="pulse")
    rate = player.sample_rate
    block = rate // 100
    stream = SimpleNamespace(time=0.0)
    player._stream = stream  # the clock's inputs only; nothing plays
    try:
        player._anchor = (0, 1.000, block)  # block 0 reaches the DAC at t = 1.000 s
        stream.time = 1.020  # 20 ms later: capped at the block's end
        assert player.position_seconds() == pytest.approx(block / rate)
        player._anchor = (block, 1.015, block)  # a late callback: block 1 was due at 1.015 s
        stream.time = 1.021  # 6 ms into block 1
        held = (block + 0.006 * rate) / rate
        assert player.position_seconds() == pytest.approx(held)
        player._anchor = (2 * block, 1.030, block)
        stream.time = 1.0215  # block 2 is 8.5 ms away: the clock used to read 1.5 ms into block 1
        assert player.position_seconds() == pytest.approx(held)
        stream.time = 1.031  # once block 2 plays, the clock moves on from it
        assert player.position_seconds() == pytest.approx((2 * block + 0.001 * rate) / rate)
        player.loop = True
        player._anchor = (0, 1.040, block)  # a loop's wrap to the start is not held back
        stream.time = 1.041
        assert player.position_seconds() == pytest.approx(0.001)
    finally:
        player._stream = None


def test_seek_moves_the_clock() -> None:
    player = Player(sine(300, 3.0), device="pulse")
    player.seek(2.0)
    assert player.position_seconds() == pytest.approx(2.0)
    player.start()
    try:
        time.sleep(0.3)
        assert 2.0 <= player.position_seconds() < 2.6
    finally:
        player.stop()


def test_recording_hears_the_played_tone_and_the_file_is_complete_while_recording(tmp_path: Path) -> None:
    path = recording_path(tmp_path)
    recorder = Recorder(path, device="pulse")
    recorder.start()
    received: list[np.ndarray] = []
    consumer = threading.Thread(
        target=lambda: received.extend(b for b in recorder.live_blocks() if b is not None), daemon=True
    )
    consumer.start()
    player = Player(sine(440, 2.5), device="pulse")
    try:
        player.start()
        assert wait_until(lambda: recorder.level > 0.1), "the played tone never reached the recorder"
        assert wait_until(lambda: recorder.frames_written > 0.4 * RATE), "the recorder stopped writing"
        # Mid-recording the WAV header already describes what is on disk: a crash would lose nothing.
        written = recorder.frames_written
        mid = sf.info(str(path))
        assert mid.frames >= written
        assert mid.frames * 2 + 44 <= path.stat().st_size
        time.sleep(0.8)
    finally:
        player.stop()
        stats = recorder.stop()
        consumer.join(5)
    assert not consumer.is_alive(), "live_blocks() did not end after stop()"
    data, rate = sf.read(str(path), dtype="float32")
    assert rate == RATE
    assert len(data) == stats.frames == sum(len(b) for b in received)
    assert stats.seconds > 1.0
    loud = data[np.abs(data) > 0.1]
    assert len(loud) > 0.2 * RATE, "the played tone was not recorded"
    start = int(np.argmax(np.abs(data) > 0.1))
    assert dominant_frequency(data[start : start + RATE // 2], RATE) == pytest.approx(440, abs=5)
    assert 0.4 < np.max(np.abs(data)) < 0.6


def test_recorder_reports_an_unwritable_file(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(AudioDeviceError, match="recording file"):
        Recorder(blocker / "sub" / "rec.wav", device="pulse").start()


@pytest.mark.parametrize(
    ("blocksize", "win_length", "blocks", "compute_seconds", "expected_compute_ms"),
    [
        (320, 320, 0, 0.0, 0.0),  # before the first block: no division by zero
        (320, 400, 4, 0.010, 2.5),
        (160, 512, 10, 0.031, 3.1),
    ],
)
def test_live_latency_adds_block_device_window_and_compute(
    tmp_path: Path,
    blocksize: int,
    win_length: int,
    blocks: int,
    compute_seconds: float,
    expected_compute_ms: float,
) -> None:
    from lipsync_studio.io.latency import LiveLatency

    recorder = Recorder(tmp_path / "take.wav", device="pulse", blocksize=blocksize)
    recorder.start()
    try:
        assert wait_until(lambda: recorder.frames_written > 0)
        latency = LiveLatency.of(
            recorder, win_length=win_length, feature_rate=RATE, blocks=blocks, compute_seconds=compute_seconds
        )
        device_ms = 1000.0 * recorder.latency_seconds
    finally:
        recorder.stop()
    assert latency.block_ms == pytest.approx(1000.0 * blocksize / RATE)
    assert latency.algorithmic_ms == pytest.approx(1000.0 * win_length / RATE)
    assert latency.compute_ms == pytest.approx(expected_compute_ms)
    assert latency.device_ms == pytest.approx(device_ms) and device_ms > 0.0
    assert latency.total_ms == pytest.approx(
        latency.block_ms + device_ms + latency.algorithmic_ms + expected_compute_ms
    )
    assert latency.xruns == recorder.xruns
    assert 0.0 < latency.recorded_seconds <= recorder.frames_written / RATE
