"""Logging for the GUI: a rotating log file in the user data folder, warnings to the status bar."""

from __future__ import annotations

import logging
import logging.handlers
import sys
import threading
from pathlib import Path
from types import TracebackType

from PySide6.QtCore import QObject, Signal

LOG_BYTES = 2_000_000
LOG_BACKUPS = 3
_FORMAT = "%(asctime)s %(levelname)-7s %(threadName)s %(name)s: %(message)s"


def log_file_path() -> Path:
    from lipsync_studio.resources import user_data_dir

    folder = user_data_dir() / "logs"
    folder.mkdir(parents=True, exist_ok=True)
    return folder / "lipsync-studio.log"


def setup_logging(level: int = logging.INFO, path: Path | None = None) -> Path:
    """Send the package's log records to a rotating file (once per process); returns its path."""
    path = path or log_file_path()
    root = logging.getLogger("lipsync_studio")
    root.setLevel(level)
    for handler in root.handlers:
        if isinstance(handler, logging.handlers.RotatingFileHandler) and Path(handler.baseFilename) == path:
            return path
    handler = logging.handlers.RotatingFileHandler(
        path, maxBytes=LOG_BYTES, backupCount=LOG_BACKUPS, encoding="utf-8"
    )
    handler.setFormatter(logging.Formatter(_FORMAT))
    root.addHandler(handler)
    return path


def install_error_hooks() -> None:
    """Unexpected exceptions (in a Qt slot or any thread) go to the log file with their
    traceback, and, through ``StatusLogBridge``, to the status bar as one line; stderr still
    gets them too. Without this a bug in a slot is a traceback on stderr the user never sees."""
    logger = logging.getLogger("lipsync_studio")
    previous = sys.excepthook

    def report(kind: type[BaseException], value: BaseException, tb: TracebackType | None) -> None:
        logger.error(
            "internal error: %s: %s (the log file has the details: %s)",
            kind.__name__,
            value,
            log_file_path(),
            exc_info=(kind, value, tb),
        )

    def hook(kind: type[BaseException], value: BaseException, tb: TracebackType | None) -> None:
        if not issubclass(kind, KeyboardInterrupt):
            report(kind, value, tb)
        previous(kind, value, tb)

    def thread_hook(args: threading.ExceptHookArgs) -> None:
        if args.exc_value is not None and not issubclass(args.exc_type, SystemExit):
            report(args.exc_type, args.exc_value, args.exc_traceback)

    sys.excepthook = hook
    threading.excepthook = thread_hook


class StatusLogBridge(QObject):
    """Forwards warnings and errors logged anywhere in the package to a Qt signal.

    Signals
    -------
    record(str) : one formatted message; emitted from any thread, delivered on the receiver's
    """

    record = Signal(str)

    def __init__(self, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.handler = _SignalHandler(self)
        self.handler.setLevel(logging.WARNING)
        logging.getLogger("lipsync_studio").addHandler(self.handler)

    def detach(self) -> None:
        logging.getLogger("lipsync_studio").removeHandler(self.handler)


class _SignalHandler(logging.Handler):
    def __init__(self, bridge: StatusLogBridge) -> None:
        super().__init__()
        self.bridge = bridge

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.bridge.record.emit(f"{record.levelname.lower()}: {record.getMessage()}")
        except RuntimeError:
            pass
