"""What the app tells the user: errors and passing news, for the status bar and the log.

Every controller is given the one ``Feedback`` of the window; the window shows what it emits in
its status bar. An error is never only on stderr.
"""

from __future__ import annotations

import logging

from PySide6.QtCore import QObject, Signal

logger = logging.getLogger(__name__)

ERROR_MS = 15000
"""How long an error stays in the status bar."""


class Feedback(QObject):
    """Errors and status messages, as signals.

    Attributes
    ----------
    errors : every error told so far, oldest first

    Signals
    -------
    shown(str, int) : a message for the status bar and how long it stays, in ms (0: until the
        next one)
    """

    shown = Signal(str, int)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.errors: list[str] = []

    def error(self, text: str) -> None:
        """Something went wrong or was refused: ``text`` says what and what to do."""
        self.errors.append(text)
        logger.warning("%s", text)
        self.shown.emit(text, ERROR_MS)

    def status(self, text: str, ms: int = 0) -> None:
        """Passing news (a job started or ended), shown for ``ms`` (0: until the next message)."""
        self.shown.emit(text, ms)
