"""A private X server (Xvfb) and sound server (PulseAudio with a null sink) for GUI and audio
tests, and the main window as the tests make it.

Both servers run as children of the test session, in a temporary folder, and are stopped at its
end (they are started by ``lipsync_studio.bench.rigs``, which the benchmarks use too). They work
as root on a fresh Debian with ``xvfb`` and ``pulseaudio`` installed. Nothing here skips: a
missing program or a server that does not come up fails the test with what to do.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from lipsync_studio.bench.rigs import start_pulseaudio, start_xvfb
from lipsync_studio.errors import LipsyncError

NULL_SINK = "lipsync_null"


def _need(program: str, package: str) -> str:
    path = shutil.which(program)
    if path is None:
        pytest.fail(
            f"{program} is not installed; install it (Debian: apt-get install {package})", pytrace=False
        )
    return path


def _wait(predicate, seconds: float, what: str, log: Path) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    text = log.read_text(errors="replace")[-2000:] if log.exists() else ""
    pytest.fail(f"{what} did not start within {seconds:.0f} s; its log:\n{text}", pytrace=False)


@contextmanager
def xvfb(folder: Path, size: str = "1600x1000x24") -> Iterator[str]:
    """Start ``Xvfb`` on a display number it picks itself; yields the DISPLAY value."""
    _need("Xvfb", "xvfb")
    try:
        proc, display = start_xvfb(size, folder / "xvfb.log")
    except LipsyncError as exc:
        pytest.fail(str(exc), pytrace=False)
    try:
        yield display
    finally:
        _terminate(proc)


@contextmanager
def pulseaudio_null_sink(folder: Path) -> Iterator[str]:
    """Start a private PulseAudio whose default sink is a null sink and default source its monitor.

    Yields the PULSE_SERVER value. PortAudio's ALSA ``pulse`` device then plays into the null sink
    and records from its monitor, so a test can hear what it plays.
    """
    with pulseaudio_server(folder) as (address, _process):
        yield address


@contextmanager
def pulseaudio_server(folder: Path) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """``pulseaudio_null_sink``, also yielding the server's process, for a test that kills it."""
    program = _need("pulseaudio", "pulseaudio")
    proc, socket, log = start_pulseaudio(folder, program=program, sink=NULL_SINK)
    try:
        _wait(lambda: socket.exists() or proc.poll() is not None, 15, "PulseAudio", log)
        if proc.poll() is not None:
            pytest.fail(
                f"PulseAudio exited at once: {log.read_text(errors='replace')[-2000:]}", pytrace=False
            )
        yield f"unix:{socket}", proc
    finally:
        _terminate(proc)


def _terminate(proc: subprocess.Popen[bytes]) -> None:
    """Stop a helper process, killing it if it does not exit within 5 s."""
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()


WINDOW_SIZE = (1400, 900)
"""The main window's size in the tests (unless its settings remember another, as in the app)."""


def new_window(qtbot: Any, model: Path, folder: Path, *, timeout_ms: int = 60000) -> Any:
    """A main window on ``model`` with its settings (``folder/settings.ini``) and L cache
    (``folder/cache``), ``WINDOW_SIZE`` unless the settings remember a size, shown, exposed and
    with its model loaded (the window loads it on a thread)."""
    from PySide6.QtCore import QSettings

    from lipsync_studio.ui.main_window import MainWindow

    settings = QSettings(str(folder / "settings.ini"), QSettings.Format.IniFormat)
    w = MainWindow(model=str(model), settings=settings, retrain_options={"cache_dir": folder / "cache"})
    if not w.settings.geometry()[0]:  # as the app does: a remembered size wins
        w.resize(*WINDOW_SIZE)
    with qtbot.waitExposed(w, timeout=timeout_ms):
        w.show()
    qtbot.waitUntil(lambda: w.state.pipeline is not None, timeout=timeout_ms)
    return w


def open_and_wait(qtbot: Any, window: Any, path: Path, *, timeout_ms: int = 60000) -> None:
    """Open the clip at ``path`` in ``window`` and wait until its results are drawn."""
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=timeout_ms):
        assert window.loading.open_audio(path)
