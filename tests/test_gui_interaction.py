"""The main window under the mouse and across sessions: seeking by clicking a plot, the camera
under the mouse, looped playback on the audio clock, and settings kept between runs."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from desktop_env import open_and_wait
from PySide6.QtCore import QEvent, QPoint, QPointF, Qt
from PySide6.QtGui import QMouseEvent
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication
from pytestqt.qtbot import QtBot

from lipsync_studio.ui.main_window import MainWindow

pytestmark = pytest.mark.usefixtures("desktop", "clip")

WAIT_MS = 60000


@pytest.fixture(scope="session")
def utterance(grid_utts: Path, grid_names: list[str]) -> Path:
    """A corpus utterance (about 3 s) the small model did not train on."""
    return grid_utts / f"{grid_names[210]}.wav"


@pytest.fixture
def clip(window: MainWindow, qtbot: QtBot, utterance: Path) -> Path:
    """The utterance, opened and converted in the window (every test here starts from it)."""
    open_and_wait(qtbot, window, utterance)
    return utterance


def test_clicking_a_plot_seeks_there(qtbot: QtBot, window: MainWindow) -> None:
    panel = window.plots
    for plot, t in ((panel.wave, 1.0), (panel.weights, 2.0)):
        box = plot.getViewBox()
        y = float(np.mean(box.viewRange()[1]))
        scene = box.mapViewToScene(QPointF(t, y))
        at = panel.mapFromScene(scene)
        QTest.mouseClick(panel.viewport(), Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, at)
        qtbot.waitUntil(lambda t=t: abs(window.state.position - t) < 0.05, timeout=5000)
        assert abs(panel.playhead_seconds() - window.state.position) < 1e-6
    # The head follows the playhead.
    np.testing.assert_array_equal(
        window.head_view.weights[0],
        window.state.results.weights[window.state.method][window.state.frame_index()],
    )


def _mouse(surface, kind: QEvent.Type, at: QPoint, button: Qt.MouseButton) -> None:  # type: ignore[no-untyped-def]
    buttons = Qt.MouseButton.NoButton if kind == QEvent.Type.MouseButtonRelease else button
    event = QMouseEvent(kind, QPointF(at), QPointF(at), button, buttons, Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(surface, event)


def test_the_camera_follows_the_mouse_and_a_double_click_resets_it(qtbot: QtBot, window: MainWindow) -> None:
    surface = window.head_view.surface
    camera = window.head_view.camera
    assert camera is not None
    home = (camera.yaw, camera.pitch, camera.zoom)
    before = window.head_view.grab_frame()
    left = Qt.MouseButton.LeftButton
    _mouse(surface, QEvent.Type.MouseButtonPress, QPoint(300, 200), left)
    _mouse(surface, QEvent.Type.MouseMove, QPoint(380, 230), left)
    _mouse(surface, QEvent.Type.MouseButtonRelease, QPoint(380, 230), left)
    assert camera.yaw != home[0] and camera.pitch != home[1]
    after = window.head_view.grab_frame()
    assert after != before, "turning the head changes the picture"
    _mouse(surface, QEvent.Type.MouseButtonDblClick, QPoint(380, 230), left)
    assert (camera.yaw, camera.pitch, camera.zoom) == home


def test_looped_playback_starts_again_at_the_beginning(qtbot: QtBot, window: MainWindow) -> None:
    assert window.state.audio is not None
    duration = window.state.audio.seconds
    window.controls.playback.loop.setChecked(True)
    window.playback.seek(duration - 0.4)
    assert window.playback.play()
    # Near the end first, then back near the start, on the audio clock, still playing.
    qtbot.waitUntil(
        lambda: window.state.position < 0.5 and window.playback.player.frames_played > 0.4 * 16000,
        timeout=10000,
    )
    assert window.playback.player.playing and window.controls.playback.play_button.isChecked()
    window.playback.stop()


def test_settings_are_kept_between_runs(
    window: MainWindow,
    make_window: Callable[..., MainWindow],
    model_file: Path,
    utterance: Path,
    tmp_path: Path,
) -> None:
    c = window.controls
    c.conversion.beta.box.setValue(42.0)
    c.conversion.shapes.setCurrentText("mouth")
    c.conversion.solver.setCurrentText("qp")
    window.state.set_method("conventional")
    c.conversion.compare.setChecked(True)
    c.playback.loop.setChecked(True)
    window.resize(1200, 800)
    window.close()
    again = make_window(model_file, tmp_path)
    s = again.state
    assert s.solver.beta == pytest.approx(42.0) and s.solver.shapes == "mouth" and s.solver.solver == "qp"
    assert s.method == "conventional" and s.compare and s.loop
    assert again.controls.conversion.beta.box.value() == pytest.approx(42.0)
    assert again.controls.conversion.shapes.currentText() == "mouth"
    assert again.controls.conversion.compare.isChecked() and again.controls.playback.loop.isChecked()
    assert str(utterance) in again.settings.recent_files()
    assert (again.width(), again.height()) == (1200, 800)


@pytest.mark.qt_no_exception_capture
def test_a_bug_in_a_slot_reaches_the_status_bar_and_the_log_file(qtbot: QtBot, window: MainWindow) -> None:
    """What the app installs at start-up: an unexpected exception is shown, not left on stderr."""
    import sys
    import threading

    from PySide6.QtCore import QTimer

    from lipsync_studio.ui.logging_setup import install_error_hooks, log_file_path, setup_logging

    hooks = sys.excepthook, threading.excepthook
    setup_logging()
    install_error_hooks()
    try:

        def broken_slot() -> None:
            raise ZeroDivisionError("a bug in a slot")

        QTimer.singleShot(0, broken_slot)
        qtbot.waitUntil(lambda: "internal error" in window.statusBar().currentMessage(), timeout=5000)
        assert "ZeroDivisionError: a bug in a slot" in window.statusBar().currentMessage()
        worker = threading.Thread(target=lambda: 1 / 0, name="a-worker")
        worker.start()
        worker.join()
        qtbot.waitUntil(lambda: "division by zero" in window.statusBar().currentMessage(), timeout=5000)
    finally:
        sys.excepthook, threading.excepthook = hooks
    text = log_file_path().read_text()
    assert "Traceback" in text and "a bug in a slot" in text and "broken_slot" in text
