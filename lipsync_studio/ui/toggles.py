"""Checkable buttons that start and stop something (Play, Record), set from code."""

from __future__ import annotations

from PySide6.QtCore import QSignalBlocker
from PySide6.QtWidgets import QAbstractButton


def show_toggle(button: QAbstractButton, *, on: bool, on_text: str, off_text: str) -> None:
    """Check or uncheck ``button`` and label it with what a click does next, without emitting
    ``toggled``: the code calling this has already started or stopped the thing itself."""
    with QSignalBlocker(button):
        button.setChecked(on)
        button.setText(on_text if on else off_text)
