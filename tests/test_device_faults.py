"""Sound-device faults: no device at all, and the device going away while recording.

The recorder is checked in this process against a private PulseAudio that the test kills; the
whole app is checked in a child process (``tests/app_fault_probe.py``), since PortAudio lists
devices once per process.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import soundfile as sf
from desktop_env import pulseaudio_server, xvfb

from lipsync_studio.io.audio_device import Player, Recorder

REPO = Path(__file__).resolve().parent.parent
PROBE = Path(__file__).resolve().parent / "app_fault_probe.py"
RATE = 16000


@pytest.fixture(scope="module")
def display(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with xvfb(tmp_path_factory.mktemp("x")) as value:
        yield value


@pytest.fixture
def pulse(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """A PulseAudio of this test's own, which the test may kill."""
    with pulseaudio_server(tmp_path / "pulse") as (address, process):
        monkeypatch.setenv("PULSE_SERVER", address)
        yield address, process


def run_probe(args: list[str], env: dict[str, str], timeout: float = 300) -> dict[str, Any]:
    done = subprocess.run(
        [sys.executable, str(PROBE), *args], env=env, capture_output=True, text=True, timeout=timeout
    )
    assert done.returncode == 0, done.stderr[-3000:]
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def child_env(display: str, tmp_path: Path, **extra: str) -> dict[str, str]:
    env = dict(
        os.environ,
        DISPLAY=display,
        QT_QPA_PLATFORM="xcb",
        XDG_DATA_HOME=str(tmp_path / "data"),
        XDG_CONFIG_HOME=str(tmp_path / "config"),
        **extra,
    )
    env.pop("WAYLAND_DISPLAY", None)
    return env


def wait_for(predicate: Any, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return bool(predicate())


def test_recording_is_kept_when_the_sound_server_dies(pulse, tmp_path: Path) -> None:
    _, process = pulse
    tone = (0.5 * np.sin(2 * np.pi * 440.0 * np.arange(10 * RATE) / RATE)).astype(np.float32)
    player = Player(tone, RATE, device="pulse")
    recorder = Recorder(tmp_path / "take.wav", device="pulse")
    player.start()
    recorder.start()
    assert wait_for(lambda: recorder.frames_written > RATE, 20), "nothing was recorded"
    assert not recorder.device_lost and not player.device_lost
    os.kill(process.pid, signal.SIGKILL)
    process.wait(5)
    assert wait_for(lambda: recorder.device_lost and player.device_lost, 10)
    before_stop = sf.info(str(tmp_path / "take.wav")).frames  # readable before it is closed
    stats = recorder.stop()
    player.stop()
    samples, rate = sf.read(str(tmp_path / "take.wav"), dtype="float32")
    assert rate == RATE
    assert len(samples) == stats.frames >= before_stop >= RATE
    # What was recorded is the tone played into the sink, not noise or zeros.
    tail = samples[-RATE // 2 :]
    spectrum = np.abs(np.fft.rfft(tail * np.hanning(len(tail))))
    assert np.fft.rfftfreq(len(tail), 1 / RATE)[np.argmax(spectrum)] == pytest.approx(440.0, abs=5)


def test_app_keeps_the_recording_and_says_so_when_the_device_goes_away(
    pulse, display: str, tmp_path: Path
) -> None:
    from lipsync_studio.resources import demo_audio_path

    address, process = pulse
    report = run_probe(
        ["device-lost", str(demo_audio_path()), str(tmp_path), str(process.pid)],
        child_env(display, tmp_path, PULSE_SERVER=address),
    )
    assert report["converted"] and report["record_started"]
    assert report["frames_before_kill"] > RATE
    assert report["stopped_by_itself"], report
    assert report["seconds_to_notice"] < 5
    path = Path(report["recording_path"])
    samples, rate = sf.read(str(path), dtype="float32")
    assert rate == RATE and len(samples) == report["recording_frames"] >= report["frames_before_kill"]
    message = report["errors"][-1]
    assert "went away" in message and str(path) in message and "\n" not in message
    # The take is opened and converted offline, as after a normal stop.
    assert report["opened"] == str(path) and report["reconverted"]


def test_app_without_any_sound_device_opens_converts_and_says_why_recording_is_off(
    display: str, tmp_path: Path
) -> None:
    from lipsync_studio.resources import demo_audio_path

    # No sound server to reach: on a machine without a sound card (CI's) that leaves no device.
    env = child_env(display, tmp_path, PULSE_SERVER="unix:" + str(tmp_path / "no-such-socket"))
    report = run_probe(["no-device", str(demo_audio_path()), str(tmp_path)], env)
    assert not report["devices"], (
        f"this machine has sound devices besides PulseAudio ({report['devices']}); the test stages "
        "'no device at all' by taking the sound server away, which needs a machine without a sound card"
    )
    assert report["converted"]
    assert not report["play_enabled"] and not report["record_enabled"]
    assert "recording is off" in report["record_tooltip"] and "recording is off" in report["record_note"]
    assert not report["play_started"] and not report["record_started"]
    assert not (tmp_path / "never.wav").exists()
    # Files still convert and export.
    track = json.loads((tmp_path / "clip.json").read_text())
    assert track["fps"] == 30.0 and len(track["weights"]) > 30
    assert not report["record_enabled_after_rescan"]
    assert any("recording is off" in e or "no input" in e for e in report["errors"]), report["errors"]


def test_a_crash_while_recording_loses_nothing_written(pulse, display: str, tmp_path: Path) -> None:
    """The app is killed (SIGKILL, no clean-up) mid-recording: the WAV is complete up to then."""
    from lipsync_studio.resources import demo_audio_path

    address, _ = pulse
    done = subprocess.run(
        [sys.executable, str(PROBE), "crash", str(demo_audio_path()), str(tmp_path)],
        env=child_env(display, tmp_path, PULSE_SERVER=address), capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == -signal.SIGKILL, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    samples, rate = sf.read(report["path"], dtype="float32")
    assert rate == RATE and len(samples) >= report["frames_before_crash"] > RATE
