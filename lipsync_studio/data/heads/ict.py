"""ICT-FaceKit: its npz (quads, per-face materials, 68 Multi-PIE landmarks) and its published
``FaceXModel`` folder of OBJs. The iris, pupil and lips it paints from textures are derived
from the geometry (:func:`~lipsync_studio.data.heads.materials.derive_untextured_materials`)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from lipsync_studio.core.head import N_LANDMARKS, Head
from lipsync_studio.data.heads.common import landmarks_json, make_head, open_npz, require_keys
from lipsync_studio.data.heads.materials import derive_untextured_materials, materials_by_kind
from lipsync_studio.data.heads.obj import obj_folder_head
from lipsync_studio.errors import HeadError

ICT_NPZ_NAME = "ict_facekit_expressions.npz"
ICT_NEUTRAL_OBJ = "generic_neutral_mesh.obj"
ICT_VERTEX_INDICES = "vertex_indices.json"


def load_ict_npz(path: str | os.PathLike[str]) -> Head:
    """Load the ICT-FaceKit npz (keys as in its README in the shared data).

    The iris, pupil and lips, which the kit paints from textures, are derived from the geometry
    by :func:`derive_untextured_materials`; ``extras["derived_materials"]`` says what was made.
    """
    p = Path(path)
    return ict_from_arrays(open_npz(p), p)


def triangulate_quads(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split quads (F, 4) into triangles; a -1 in the 4th column marks a triangle.

    Returns ``(triangles (T, 3) int32, source_face (T,) int64)``, the face each triangle came from.
    """
    f = np.asarray(faces, dtype=np.int64)
    if f.ndim != 2 or f.shape[1] not in (3, 4):
        raise HeadError(f"faces must be (F, 3) or (F, 4), got {f.shape}")
    if f.shape[1] == 3:
        return f.astype(np.int32), np.arange(f.shape[0])
    quad = f[:, 3] >= 0
    first = f[:, [0, 1, 2]]
    second = f[quad][:, [0, 2, 3]]
    tris = np.concatenate([first, second])
    origin = np.concatenate([np.arange(f.shape[0]), np.nonzero(quad)[0]])
    order = np.argsort(origin, kind="stable")
    return tris[order].astype(np.int32), origin[order]


def ict_from_arrays(z: Mapping[str, np.ndarray], path: Path) -> Head:
    require_keys(
        z,
        [
            "neutral",
            "faces",
            "face_material",
            "materials",
            "expression_names",
            "expression_deltas",
            "landmarks_multipie68",
        ],
        path,
    )
    tris, origin = triangulate_quads(z["faces"])
    face_mat = np.asarray(z["face_material"], dtype=np.int64)[origin]
    mat_names = [str(m) for m in z["materials"]]
    if face_mat.size and (face_mat.min() < 0 or face_mat.max() >= len(mat_names)):
        raise HeadError(f"{path}: face_material indices must lie in [0, {len(mat_names)})")
    tris, face_mat_out, materials, dropped = materials_by_kind(tris, face_mat, mat_names, {})
    neutral = np.asarray(z["neutral"], dtype=np.float64)
    landmarks = np.asarray(z["landmarks_multipie68"], dtype=np.int64).reshape(-1)
    if landmarks.shape != (N_LANDMARKS,) or landmarks.min() < 0 or landmarks.max() >= neutral.shape[0]:
        raise HeadError(f"{path}: landmarks_multipie68 must hold {N_LANDMARKS} vertex indices of the neutral")
    face_mat_out, materials, derived = derive_untextured_materials(
        neutral, tris, face_mat_out, materials, landmarks
    )
    extras: dict[str, object] = {
        "dropped_materials": dropped,
        "uv_dropped": "ICT-FaceKit UVs are per face corner (faces_uv); a per-vertex Head cannot hold them",
        "derived_materials": derived,
    }
    return make_head(
        name="ICT-FaceKit",
        neutral=z["neutral"],
        triangles=tris,
        blendshape_names=tuple(str(n) for n in z["expression_names"]),
        deltas=z["expression_deltas"],
        landmark_vertices=z["landmarks_multipie68"],
        face_material=face_mat_out,
        materials=materials,
        uv=None,
        source=str(path),
        extras=extras,
    )


def load_ict_folder(folder: str | os.PathLike[str]) -> Head:
    """Load the ICT-FaceKit's published ``FaceXModel`` folder.

    Expressions are those listed under ``expressions`` in ``vertex_indices.json`` (identity
    OBJs and the rest are ignored); landmarks are its ``idx_to_landmark_verts``. Iris, pupil and
    lips are derived from the geometry as for :func:`load_ict_npz`.
    """
    f = Path(folder)
    config_path = f / ICT_VERTEX_INDICES
    landmarks = landmarks_json(config_path, "idx_to_landmark_verts")
    config = json.loads(config_path.read_text(encoding="utf-8"))
    expressions = config.get("expressions")
    if not isinstance(expressions, list) or not all(isinstance(e, str) for e in expressions):
        raise HeadError(f"{config_path}: 'expressions' must be a list of expression names")
    missing = [e for e in expressions if not (f / f"{e}.obj").is_file()]
    if missing:
        raise HeadError(
            f"{f}: expression OBJs listed in {ICT_VERTEX_INDICES} are missing: {', '.join(missing[:5])}"
            f"{' ...' if len(missing) > 5 else ''}; download the complete FaceXModel folder"
        )
    return obj_folder_head(f, ICT_NEUTRAL_OBJ, expressions, landmarks, "ICT-FaceKit", derive_materials=True)
