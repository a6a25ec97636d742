"""Files of one joint GMM: its parameters (``JointGMM.to_arrays``) and a JSON header, no pickle.

Used for what is saved one GMM at a time: principal GMMs trained for a new L (the user's
cache), and every fit of a cross-validation sweep (so a cut-off sweep resumes). The header
says what the GMM belongs to; ``load_gmm`` refuses a file whose header differs from the one
expected, so a GMM is never used for a model or a setting it was not trained for.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.errors import ModelFileError
from lipsync_studio.io.atomic import atomic_write


def save_gmm(path: str | Path, gmm: JointGMM, *, header: Mapping[str, Any]) -> Path:
    """Write ``gmm`` with ``header`` (JSON-serialisable) to ``path`` atomically.

    The folder is made if needed. Raises ``ModelFileError`` when the file cannot be written.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ModelFileError(f"cannot write {path}: {exc.strerror or exc}") from exc
    arrays: dict[str, Any] = {"header": np.array(json.dumps(dict(header))), **gmm.to_arrays()}
    return atomic_write(path, lambda fh: np.savez(fh, **arrays), error=ModelFileError)


def load_gmm(path: str | Path, *, expect: Mapping[str, Any]) -> JointGMM:
    """Read a file written by ``save_gmm`` whose header holds every item of ``expect``.

    Raises
    ------
    ModelFileError
        when the file is missing, unreadable, cut short, or written for something else.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        header = json.loads(str(arrays.pop("header")))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"{path}: unreadable GMM file ({exc}); delete it") from exc
    if not isinstance(header, dict) or any(header.get(k) != v for k, v in expect.items()):
        raise ModelFileError(f"{path}: this GMM belongs to another model or setting; delete it")
    return JointGMM.from_arrays(arrays)
