"""Small files of plain arrays with a JSON header (GMM caches, voice calibrations), no pickle."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.errors import ModelFileError
from lipsync_studio.io.atomic import atomic_write


def write_npz(path: str | Path, header: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> Path:
    """Write ``arrays`` and the JSON-serialisable ``header`` to ``path`` atomically, making its
    folder if needed; ``ModelFileError`` when it cannot be written."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ModelFileError(f"cannot write {path}: {exc.strerror or exc}") from exc
    content: dict[str, Any] = {"header": np.array(json.dumps(dict(header))), **arrays}
    return atomic_write(path, lambda fh: np.savez(fh, **content), error=ModelFileError)


def read_npz(path: str | Path, *, what: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(header, arrays) of a file written by ``write_npz``.

    Raises
    ------
    ModelFileError
        naming ``what`` the file should be, when it is missing, unreadable, cut short or has no
        JSON header.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        header = json.loads(str(arrays.pop("header")))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"{path}: not a readable {what} ({exc})") from exc
    if not isinstance(header, dict):
        raise ModelFileError(f"{path}: not a {what} (its header is not a JSON object)")
    return header, arrays
