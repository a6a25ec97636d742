"""Model files: one ``.npz`` of plain arrays and a JSON header, read without pickle.

A corrupt, truncated, wrong-version or pickle-bearing file raises ``ModelFileError`` with a
one-line message; nothing in a model file is ever executed.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.errors import ModelFileError
from lipsync_studio.io.atomic import atomic_write

_ZIP_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")
"""A local file header, or the end record of an empty archive: how every npz begins."""


def save_model(model: AudioVisualModel, path: str | Path) -> Path:
    """Write ``model`` to ``path`` atomically (see ``io.atomic``), making its folder if needed.

    Raises
    ------
    ModelFileError
        naming the file and the reason, when it cannot be written; nothing is left behind.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ModelFileError(f"cannot write {path}: {exc.strerror or exc}") from exc
    arrays: dict[str, Any] = dict(model.to_arrays())
    return atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays), error=ModelFileError)


def load_model(path: str | Path) -> AudioVisualModel:
    """Read a model file written by ``save_model``.

    Raises
    ------
    ModelFileError
        For a missing file, anything but an npz archive (checked by its first bytes, so a
        text file or a bare ``.npy`` is never handed to numpy's pickle fallback), a corrupt or
        truncated archive, pickled objects, or arrays that do not make a model.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    try:
        with path.open("rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read the model file ({exc.strerror or exc})") from exc
    if not magic:
        raise ModelFileError(f"{path}: the model file is empty (0 bytes); re-copy or retrain it")
    if magic not in _ZIP_MAGICS:
        raise ModelFileError(
            f"{path}: not a model file (not an npz archive); use a model written by `lipsync train`"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise ModelFileError(
                f"{path}: the file carries pickled Python objects, which are never loaded; "
                "use a model written by `lipsync train`"
            ) from exc
        raise ModelFileError(
            f"{path}: the file is corrupt or truncated ({exc}); re-copy or retrain it"
        ) from exc
    except (zipfile.BadZipFile, OSError, EOFError, KeyError, NotImplementedError) as exc:
        raise ModelFileError(
            f"{path}: the file is corrupt or truncated ({exc}); re-copy or retrain it"
        ) from exc
    return AudioVisualModel.from_arrays(arrays, source=str(path))
