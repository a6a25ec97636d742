"""Files dropped on the main window and on the native GL head area (``HeadSurface``), under Xvfb
(xcb) with a private PulseAudio null sink: a GRID utterance opens and converts, of several files
the first opens and the rest are said to be ignored, and a non-audio file says so.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from gui_dialog_helpers import WAIT_MS, one_line_naming
from PySide6.QtCore import QMimeData, QObject, QPoint, QPointF, Qt, QUrl
from PySide6.QtGui import QDragEnterEvent, QDropEvent
from PySide6.QtWidgets import QApplication
from pytestqt.qtbot import QtBot

from lipsync_studio.ui.main_window import MainWindow

pytestmark = pytest.mark.usefixtures("desktop")


def drop(target: QObject, paths: list[Path], at: QPoint) -> tuple[bool, bool]:
    """Drag local files over ``target`` and drop them; returns (enter accepted, drop accepted)."""
    mime = QMimeData()
    mime.setUrls([QUrl.fromLocalFile(str(p)) for p in paths])
    actions = Qt.DropAction.CopyAction
    enter = QDragEnterEvent(
        QPointF(at), actions, mime, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier
    )
    QApplication.sendEvent(target, enter)
    dropped = QDropEvent(
        QPointF(at), actions, mime, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier
    )
    QApplication.sendEvent(target, dropped)
    return enter.isAccepted(), dropped.isAccepted()


def test_a_file_dropped_on_the_window_opens_and_converts(
    qtbot: QtBot, window: MainWindow, utterances: list[Path]
) -> None:
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        accepted = drop(window, [utterances[1]], QPoint(window.width() - 50, window.height() // 2))
    assert accepted == (True, True)
    assert window.state.audio_path == str(utterances[1])
    assert window.state.audio is not None and window.state.audio.path == str(utterances[1])
    assert window.state.results is not None and window.state.results.n_frames > 0
    assert window.feedback.errors == []


def test_a_file_dropped_on_the_head_area_opens_and_converts(
    qtbot: QtBot, window: MainWindow, utterances: list[Path]
) -> None:
    surface = window.head_view.surface
    seen: list[list[str]] = []
    surface.filesDropped.connect(seen.append)
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        accepted = drop(surface, [utterances[1]], QPoint(surface.width() // 2, surface.height() // 2))
    assert accepted == (True, True)
    assert seen == [[str(utterances[1])]]
    assert window.state.audio_path == str(utterances[1])
    assert window.state.results is not None and window.state.results.n_frames > 0
    assert window.feedback.errors == []


@pytest.mark.parametrize("where", ["window", "head area"])
def test_several_dropped_files_open_the_first_and_say_the_rest_were_ignored(
    qtbot: QtBot, window: MainWindow, utterances: list[Path], where: str
) -> None:
    target = window if where == "window" else window.head_view.surface
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        drop(target, utterances, QPoint(10, 10))
        message = window.statusBar().currentMessage()
    assert "2 more dropped file(s) ignored" in message and utterances[0].name in message, message
    assert window.state.audio_path == str(utterances[0])
    assert window.settings.recent_files() == [str(utterances[0])]
    assert window.feedback.errors == []


def test_a_dropped_non_audio_file_says_so_and_the_window_keeps_working(
    qtbot: QtBot, window: MainWindow, utterances: list[Path], tmp_path: Path
) -> None:
    fake = tmp_path / "notes.wav"
    fake.write_text("these are meeting notes, not audio\n" * 20, encoding="utf-8")
    drop(window, [fake], QPoint(10, 10))
    qtbot.waitUntil(lambda: len(window.feedback.errors) > 0, timeout=WAIT_MS)
    assert len(window.feedback.errors) == 1
    one_line_naming(window.feedback.errors[0], fake)
    assert window.state.results is None and window.state.audio is None
    # It is neither the window's clip nor a recent file, and Play has nothing to play.
    assert fake.name not in window.windowTitle() and str(fake) not in window.settings.recent_files()
    assert not window.playback.play()
    # A real clip dropped next opens and converts as usual.
    with qtbot.waitSignal(window.display.resultsDrawn, timeout=WAIT_MS):
        drop(window, [utterances[0]], QPoint(10, 10))
    assert window.state.audio_path == str(utterances[0]) and window.state.results is not None
    assert utterances[0].name in window.windowTitle()
    assert str(utterances[0]) in window.settings.recent_files()
    assert len(window.feedback.errors) == 2 and window.feedback.errors[1] == "open an audio file first"
