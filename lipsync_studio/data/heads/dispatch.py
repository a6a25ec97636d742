"""Which loader a head source goes to: a name (``"default"``, ``"ict"``), a file or a folder."""

from __future__ import annotations

import os
from pathlib import Path

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads.gltf import load_gltf_head
from lipsync_studio.data.heads.ict import ICT_NEUTRAL_OBJ, ICT_NPZ_NAME, load_ict_folder, load_ict_npz
from lipsync_studio.data.heads.npz import load_npz_head
from lipsync_studio.data.heads.obj import OBJ_NEUTRAL, load_obj_folder
from lipsync_studio.errors import HeadError
from lipsync_studio.resources import default_head_path, shared_data_dir


def load_head(source: str | os.PathLike[str] | None = None) -> Head:
    """Load a head from a name, an ``.npz``, a folder of OBJ files or a glTF file.

    Parameters
    ----------
    source : str or path or None
        ``None``/``"default"`` (the bundled head), ``"ict"`` (ICT-FaceKit from the shared data),
        or a path; see :mod:`lipsync_studio.data.heads` for the formats.

    Returns
    -------
    Head

    Raises
    ------
    HeadError
        The source is missing, of an unknown format, or inconsistent.
    """
    if source is None or str(source) == "default":
        path = default_head_path()
        if not path.is_file():
            raise HeadError(
                f"the bundled default head {path} is missing; regenerate it with "
                "`python -m lipsync_studio.headgen -o assets/heads/default_head.npz`"
            )
        return load_npz_head(path)
    if str(source) == "ict":
        path = shared_data_dir() / "ict_facekit" / ICT_NPZ_NAME
        if not path.is_file():
            raise HeadError(
                f"ICT-FaceKit npz not found at {path}; set LIPSYNC_DATA to the shared data folder "
                "or pass the path of the kit's FaceXModel folder"
            )
        return load_ict_npz(path)
    path = Path(source).expanduser()
    if not path.exists():
        raise HeadError(f"head source {path} does not exist; give a .npz, .glb/.gltf or an OBJ folder")
    if path.is_dir():
        if (path / ICT_NEUTRAL_OBJ).is_file():
            return load_ict_folder(path)
        if (path / OBJ_NEUTRAL).is_file():
            return load_obj_folder(path)
        raise HeadError(
            f"{path}: a head folder needs {ICT_NEUTRAL_OBJ} (ICT-FaceKit layout) or {OBJ_NEUTRAL} "
            "plus one OBJ per blendshape"
        )
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return load_npz_head(path)
    if suffix in (".glb", ".gltf"):
        return load_gltf_head(path)
    raise HeadError(f"{path}: unknown head format {suffix!r}; use .npz, .glb, .gltf or an OBJ folder")
