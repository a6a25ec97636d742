"""Plain OBJ folders (``neutral.obj``, one ``<shape>.obj`` per blendshape, ``landmarks.json``),
read with trimesh; the ICT-FaceKit folder loader (:mod:`.ict`) builds on them."""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads.common import landmarks_json, make_head
from lipsync_studio.data.heads.materials import derive_untextured_materials, materials_by_kind
from lipsync_studio.errors import HeadError

OBJ_NEUTRAL = "neutral.obj"
OBJ_LANDMARKS = "landmarks.json"


def _read_obj(
    path: Path,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str], dict[str, tuple[float, float, float]]]:
    """Vertices in file order, triangles, per-triangle material index, material names and colours.

    trimesh splits an OBJ by material; with ``maintain_order=True`` every part keeps the file's
    vertex numbering (each holds the vertices up to the largest index it uses), so the parts
    share one vertex array and the blendshape OBJs line up vertex for vertex.
    """
    import trimesh

    if not path.is_file():
        raise HeadError(f"{path} is missing")
    try:
        with warnings.catch_warnings():
            # trimesh takes a median UV per vertex and warns for vertices no face uses; the UVs
            # are not kept here, so the warning says nothing about the geometry
            warnings.simplefilter("ignore", RuntimeWarning)
            loaded = trimesh.load(path, process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many kinds for a bad file
        raise HeadError(f"{path}: trimesh could not read this OBJ ({exc})") from exc
    if isinstance(loaded, trimesh.Trimesh):
        parts = [("", loaded)]
    elif isinstance(loaded, trimesh.Scene):
        parts = [(name, g) for name, g in loaded.geometry.items() if isinstance(g, trimesh.Trimesh)]
    else:
        parts = []
    if not parts:
        raise HeadError(f"{path}: no triangle mesh in this OBJ")
    n = max(len(g.vertices) for _, g in parts)
    vertices = np.zeros((n, 3), dtype=np.float64)
    tris: list[np.ndarray] = []
    mats: list[np.ndarray] = []
    names: list[str] = []
    colors: dict[str, tuple[float, float, float]] = {}
    for i, (gname, g) in enumerate(parts):
        v = np.asarray(g.vertices, dtype=np.float64)
        vertices[: len(v)] = v
        material = getattr(getattr(g, "visual", None), "material", None)
        mname = str(getattr(material, "name", None) or gname or "skin")
        names.append(mname)
        diffuse = getattr(material, "diffuse", None)
        if diffuse is not None and len(diffuse) >= 3:
            srgb = np.asarray(diffuse[:3], dtype=np.float64) / 255.0
            colors[mname] = tuple(float(c) for c in srgb**2.2)  # type: ignore[assignment]
        tris.append(np.asarray(g.faces, dtype=np.int32))
        mats.append(np.full(len(g.faces), i, dtype=np.int64))
    return vertices, np.concatenate(tris), np.concatenate(mats), names, colors


def _read_obj_vertices(path: Path, n_expected: int) -> np.ndarray:
    vertices = _read_obj(path)[0]
    if vertices.shape[0] != n_expected:
        raise HeadError(
            f"{path}: has {vertices.shape[0]} vertices but the neutral mesh has {n_expected}; "
            "every blendshape OBJ must be the neutral mesh with moved vertices, in the same order"
        )
    return vertices


def obj_folder_head(
    folder: Path,
    neutral_name: str,
    shape_names: Sequence[str],
    landmarks: np.ndarray,
    name: str,
    *,
    derive_materials: bool = False,
) -> Head:
    neutral, tris, face_mat, mat_names, colors = _read_obj(folder / neutral_name)
    if not shape_names:
        raise HeadError(f"{folder}: no blendshape OBJ files beside {neutral_name}")
    deltas = np.empty((len(shape_names), neutral.shape[0], 3), dtype=np.float32)
    for j, shape in enumerate(shape_names):
        deltas[j] = _read_obj_vertices(folder / f"{shape}.obj", neutral.shape[0]) - neutral
    tris, face_mat_out, materials, dropped = materials_by_kind(tris, face_mat, mat_names, colors)
    extras: dict[str, object] = {"dropped_materials": dropped}
    if derive_materials:
        if landmarks.min() < 0 or landmarks.max() >= neutral.shape[0]:
            raise HeadError(
                f"{folder}: landmark vertex indices must lie in [0, {neutral.shape[0]}) of {neutral_name}"
            )
        face_mat_out, materials, derived = derive_untextured_materials(
            neutral, tris, face_mat_out, materials, landmarks
        )
        extras["derived_materials"] = derived
    return make_head(
        name=name,
        neutral=neutral.astype(np.float32),
        triangles=tris,
        blendshape_names=tuple(shape_names),
        deltas=deltas,
        landmark_vertices=landmarks,
        face_material=face_mat_out,
        materials=materials,
        uv=None,
        source=str(folder),
        extras=extras,
    )


def load_obj_folder(folder: str | os.PathLike[str]) -> Head:
    """Load ``neutral.obj`` plus ``<shape>.obj`` per blendshape and ``landmarks.json``."""
    f = Path(folder)
    landmarks = landmarks_json(f / OBJ_LANDMARKS, "landmarks")
    shapes = sorted(p.stem for p in f.glob("*.obj") if p.name != OBJ_NEUTRAL)
    return obj_folder_head(f, OBJ_NEUTRAL, shapes, landmarks, f.name)
