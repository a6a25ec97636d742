"""Files dragged onto the window or onto the head area (a native GL window that takes the drops
over its area itself) are caught by one event filter, ``FileDrops``.

A filter rather than an ``event`` override: an override runs every event of the window, paint
and buffer swap included, inside a Python call that holds the interpreter lock, and the live
worker then waits for the lock (its blocks come late; docs/gui-performance.md).
"""

from __future__ import annotations

from PySide6.QtCore import QEvent, QObject, Signal
from PySide6.QtGui import QDropEvent


class FileDrops(QObject):
    """Accepts local files dragged onto the object it filters and says which were dropped.

    Signals
    -------
    dropped(list) : the local paths of the files dropped
    """

    dropped = Signal(list)

    def eventFilter(self, _watched: QObject, event: QEvent) -> bool:
        kind = event.type()
        if kind in (QEvent.Type.DragEnter, QEvent.Type.DragMove) and isinstance(event, QDropEvent):
            if event.mimeData().hasUrls():
                event.acceptProposedAction()
                return True
        if kind == QEvent.Type.Drop and isinstance(event, QDropEvent):
            paths = [u.toLocalFile() for u in event.mimeData().urls() if u.isLocalFile()]
            if paths:
                event.acceptProposedAction()
                self.dropped.emit(paths)
                return True
        return False


def catch_drops(target: QObject) -> FileDrops:
    """Install a ``FileDrops`` on ``target`` (which owns it) and return it."""
    drops = FileDrops(target)
    target.installEventFilter(drops)
    return drops
