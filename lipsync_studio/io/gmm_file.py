"""Files of one joint GMM: its parameters (``JointGMM.to_arrays``) and a JSON header, no pickle.

Used for what is saved one GMM at a time: principal GMMs trained for a new L (the user's
cache), and every fit of a cross-validation sweep (so a cut-off sweep resumes). The header
says what the GMM belongs to; ``load_gmm`` refuses a file whose header differs from the one
expected, so a GMM is never used for a model or a setting it was not trained for.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.errors import ModelFileError
from lipsync_studio.io.npz_file import read_npz, write_npz


def save_gmm(path: str | Path, gmm: JointGMM, *, header: Mapping[str, Any]) -> Path:
    """Write ``gmm`` with ``header`` (JSON-serialisable) to ``path`` atomically.

    The folder is made if needed. Raises ``ModelFileError`` when the file cannot be written.
    """
    return write_npz(path, header, gmm.to_arrays())


def load_gmm(path: str | Path, *, expect: Mapping[str, Any]) -> JointGMM:
    """Read a file written by ``save_gmm`` whose header holds every item of ``expect``.

    Raises
    ------
    ModelFileError
        when the file is missing, unreadable, cut short, or written for something else.
    """
    try:
        header, arrays = read_npz(path, what="GMM file")
    except ModelFileError as exc:
        raise ModelFileError(f"{exc}; delete it") from exc
    if any(header.get(k) != v for k, v in expect.items()):
        raise ModelFileError(f"{path}: this GMM belongs to another model or setting; delete it")
    return JointGMM.from_arrays(arrays)
