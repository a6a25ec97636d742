"""Atomic file writes: a temporary file in the destination folder, then ``os.replace``.

A reader never sees a half-written export, and a failed export (read-only folder, full disk,
a bug in an encoder) leaves whatever was at the destination before, plus no temporary file.
Inside :func:`all_or_nothing` a set of exports is one unit: every file is written to its
temporary first, and only when all of them are complete are they renamed into place.
"""

from __future__ import annotations

import errno
import logging
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import BinaryIO

from lipsync_studio.errors import ExportError, LipsyncError

logger = logging.getLogger(__name__)

_DEFAULT_MODE = 0o644

_staged: ContextVar[list[tuple[Path, Path]] | None] = ContextVar("_staged", default=None)
"""(temporary, destination) pairs waiting for the rename, while an all_or_nothing is open."""


def _write_all(fh: BinaryIO, data: bytes | bytearray | memoryview) -> None:
    """Write every byte of ``data`` to ``fh`` (one place, so tests can make it fail)."""
    fh.write(data)


def _reason(err: OSError) -> str:
    if err.errno == errno.ENOSPC:
        return "the disk is full; free some space or write elsewhere"
    if err.errno == errno.EDQUOT:
        return "the disk quota is exceeded; free some space or write elsewhere"
    if err.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        return "the folder is not writable (read-only or no permission); choose another output path"
    return f"{err.strerror or err}"


def atomic_write(
    path: str | Path, produce: Callable[[BinaryIO], None], *, error: type[LipsyncError] = ExportError
) -> Path:
    """Write a file atomically: every file the project writes goes through here.

    Parameters
    ----------
    path : destination; its folder must exist
    produce : called with a binary file object open on the temporary file; writes the content
    error : the ``LipsyncError`` subclass raised on failure (``ModelFileError`` for model files)

    Returns
    -------
    Path, the destination

    Raises
    ------
    ExportError (or ``error``)
        saying which file and why, when the folder is missing or unwritable, the disk is full,
        or ``produce`` failed; the destination is then untouched and no temporary file remains.
    """
    dest = Path(path).expanduser()
    folder = dest.parent if str(dest.parent) else Path(".")
    if not folder.is_dir():
        raise error(
            f"cannot write {dest}: the folder {folder} does not exist; create it first"
        )
    if dest.is_dir():
        raise error(f"cannot write {dest}: it is a folder; give a file name")
    try:
        fd, tmp_name = tempfile.mkstemp(dir=folder, prefix=f".{dest.name}.", suffix=".part")
    except OSError as e:
        raise error(f"cannot write {dest}: {_reason(e)}") from e
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            produce(fh)
            fh.flush()
            os.fsync(fh.fileno())
        mode = dest.stat().st_mode & 0o777 if dest.exists() else _DEFAULT_MODE
        os.chmod(tmp, mode)
        staged = _staged.get()
        if staged is not None:
            staged.append((tmp, dest))
            return dest
        os.replace(tmp, dest)
    except BaseException as e:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass
        if isinstance(e, error):
            raise
        if isinstance(e, OSError):
            raise error(f"cannot write {dest}: {_reason(e)}") from e
        if isinstance(e, Exception):
            raise error(f"cannot write {dest}: {type(e).__name__}: {e}") from e
        raise
    logger.info("wrote %s (%d bytes)", dest, dest.stat().st_size)
    return dest


@contextmanager
def all_or_nothing() -> Iterator[None]:
    """Make every :func:`atomic_write` inside the block land together, or none of them.

    The files are complete on disk (as temporaries beside their destinations) before the first
    rename; if any write fails, every temporary is removed and every destination keeps what it
    held before. A block inside another joins the outer one.
    """
    if _staged.get() is not None:
        yield
        return
    staged: list[tuple[Path, Path]] = []
    token = _staged.set(staged)
    try:
        yield
    except BaseException:
        for tmp, _ in staged:
            tmp.unlink(missing_ok=True)
        raise
    finally:
        _staged.reset(token)
    for i, (tmp, dest) in enumerate(staged):
        try:
            os.replace(tmp, dest)
        except OSError as e:
            for later, _ in staged[i:]:
                later.unlink(missing_ok=True)
            raise ExportError(f"cannot write {dest}: {_reason(e)}") from e
        logger.info("wrote %s (%d bytes)", dest, dest.stat().st_size)


def atomic_write_bytes(path: str | Path, data: bytes | bytearray | memoryview) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_write`)."""
    return atomic_write(path, lambda fh: _write_all(fh, data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically, with ``\\n`` line ends."""
    return atomic_write_bytes(path, text.encode("utf-8"))
