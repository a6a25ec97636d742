"""The Play and Record buttons are set from code without re-triggering what they start."""

from __future__ import annotations

import pytest
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QPushButton
from pytestqt.qtbot import QtBot

from lipsync_studio.ui.toggles import show_toggle

pytestmark = pytest.mark.usefixtures("desktop")


def test_show_toggle_sets_state_and_label_without_emitting(qtbot: QtBot) -> None:
    button = QPushButton("Play")
    button.setCheckable(True)
    qtbot.addWidget(button)
    seen: list[bool] = []
    button.toggled.connect(seen.append)

    show_toggle(button, on=True, on_text="Pause", off_text="Play")
    assert button.isChecked() and button.text() == "Pause"
    show_toggle(button, on=False, on_text="Pause", off_text="Play")
    assert not button.isChecked() and button.text() == "Play"
    assert seen == []
    assert not button.signalsBlocked()

    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)  # a click still reaches the controller
    assert seen == [True]
