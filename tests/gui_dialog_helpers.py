"""What the dialog, picker and drop tests of the main window share: how long they wait, and the
check that an error is one line naming its file."""

from __future__ import annotations

from pathlib import Path

WAIT_MS = 60000
"""Generous: the machine may be busy with other work while a clip converts."""


def one_line_naming(text: str, path: Path) -> None:
    assert "\n" not in text and str(path) in text, text
