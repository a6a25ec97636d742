"""Our own head npz format, loaded without pickle; an ICT-FaceKit npz is told apart by its keys.

=====================  ======================  ==================================================
key                    dtype, shape            meaning
=====================  ======================  ==================================================
format, version        str, int                ``"lipsync-studio.head"``, ``1``
name                   str                     display name
neutral                float32 (N, 3)          neutral vertices, cm, +y up, face looking down +z
triangles              int32 (F, 3)            vertex indices
face_material          int16 (F,)              index into the material arrays
material_names         str (M,)                material names
material_kinds         str (M,)                kind the renderer shades by ("skin", "lips", ...)
material_colors        float32 (M, 3)          linear RGB
blendshape_names       str (J,)                e.g. "jawOpen", "mouthSmile_L"
delta_offsets          int64 (J + 1,)          blendshape j owns entries offsets[j]:offsets[j+1]
delta_vertices         int32 (nnz,)            vertex index of each stored delta
delta_values           float32 (nnz, 3)        the delta of that vertex, cm
landmark_vertices      int64 (68,)             iBUG 68-point order
uv (optional)          float32 (N, 2)          per-vertex texture coordinates
=====================  ======================  ==================================================

Instead of the three ``delta_*`` keys a file may carry a dense ``deltas`` float32 (J, N, 3).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.head import Head, Material
from lipsync_studio.data.heads.common import make_head, open_npz, require_keys
from lipsync_studio.data.heads.ict import ict_from_arrays
from lipsync_studio.data.heads.materials import MATERIAL_KINDS
from lipsync_studio.errors import HeadError

HEAD_FORMAT = "lipsync-studio.head"
HEAD_FORMAT_VERSION = 1


def load_npz_head(path: str | os.PathLike[str]) -> Head:
    """Load our own head npz or the ICT-FaceKit npz, told apart by their keys."""
    p = Path(path)
    z = open_npz(p)
    if "expression_deltas" in z and "landmarks_multipie68" in z:
        return ict_from_arrays(z, p)
    if "format" in z:
        fmt = str(z["format"])
        if fmt != HEAD_FORMAT:
            raise HeadError(f"{p}: format {fmt!r} is not {HEAD_FORMAT!r}")
        version = int(z["version"]) if "version" in z else -1
        if version != HEAD_FORMAT_VERSION:
            raise HeadError(
                f"{p}: head format version {version}, this program reads version {HEAD_FORMAT_VERSION}; "
                "regenerate the file with this version's builder"
            )
        return _own_from_arrays(z, p)
    raise HeadError(
        f"{p}: neither a lipsync-studio head (key 'format') nor an ICT-FaceKit npz "
        "(keys 'expression_deltas', 'landmarks_multipie68')"
    )


def expand_sparse_deltas(
    offsets: np.ndarray, vertices: np.ndarray, values: np.ndarray, n_vertices: int, *, where: str = "head"
) -> np.ndarray:
    """Dense deltas (J, N, 3) float32 from the CSR-like sparse storage of our npz format."""
    offsets = np.asarray(offsets, dtype=np.int64)
    vertices = np.asarray(vertices, dtype=np.int64)
    values = np.asarray(values, dtype=np.float32)
    if offsets.ndim != 1 or offsets.size < 1 or offsets[0] != 0 or np.any(np.diff(offsets) < 0):
        raise HeadError(f"{where}: delta_offsets must start at 0 and never decrease")
    if offsets[-1] != vertices.size or values.shape != (vertices.size, 3):
        raise HeadError(
            f"{where}: delta_offsets end at {offsets[-1]} but there are {vertices.size} delta vertices "
            f"and delta_values of shape {values.shape}"
        )
    if vertices.size and (vertices.min() < 0 or vertices.max() >= n_vertices):
        raise HeadError(f"{where}: delta vertex indices must lie in [0, {n_vertices})")
    j = offsets.size - 1
    deltas = np.zeros((j, n_vertices, 3), dtype=np.float32)
    rows = np.repeat(np.arange(j), np.diff(offsets))
    deltas[rows, vertices] = values
    return deltas


def sparse_deltas(
    deltas: np.ndarray, *, tolerance: float = 1e-5
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Keep only the vertices each blendshape moves by more than ``tolerance`` (cm).

    Returns ``(offsets (J+1,) int64, vertices (nnz,) int32, values (nnz, 3) float32)``.
    """
    d = np.asarray(deltas, dtype=np.float32)
    moved = np.abs(d).max(axis=2) > tolerance
    rows, verts = np.nonzero(moved)
    offsets = np.zeros(d.shape[0] + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(moved.sum(axis=1))
    return offsets, verts.astype(np.int32), d[rows, verts]


def _own_from_arrays(z: Mapping[str, np.ndarray], path: Path) -> Head:
    require_keys(
        z,
        [
            "neutral",
            "triangles",
            "face_material",
            "material_names",
            "material_kinds",
            "material_colors",
            "blendshape_names",
            "landmark_vertices",
        ],
        path,
    )
    neutral = np.asarray(z["neutral"], dtype=np.float32)
    if neutral.ndim != 2 or neutral.shape[1] != 3:
        raise HeadError(f"{path}: neutral must be (N, 3), got {neutral.shape}")
    if "deltas" in z:
        deltas = np.asarray(z["deltas"], dtype=np.float32)
    else:
        require_keys(z, ["delta_offsets", "delta_vertices", "delta_values"], path)
        deltas = expand_sparse_deltas(
            z["delta_offsets"], z["delta_vertices"], z["delta_values"], neutral.shape[0], where=str(path)
        )
    names = [str(n) for n in z["material_names"]]
    kinds = [str(k) for k in z["material_kinds"]]
    colors = np.asarray(z["material_colors"], dtype=np.float64).reshape(-1, 3)
    if not (len(names) == len(kinds) == colors.shape[0]):
        raise HeadError(f"{path}: material_names, material_kinds and material_colors differ in length")
    unknown = sorted(set(kinds) - set(MATERIAL_KINDS))
    if unknown:
        raise HeadError(f"{path}: unknown material kinds {unknown}; use one of {', '.join(MATERIAL_KINDS)}")
    materials = tuple(
        Material(n, k, (float(c[0]), float(c[1]), float(c[2])))
        for n, k, c in zip(names, kinds, colors, strict=True)
    )
    uv = np.asarray(z["uv"], dtype=np.float32) if "uv" in z else None
    return make_head(
        name=str(z["name"]) if "name" in z else path.stem,
        neutral=neutral,
        triangles=z["triangles"],
        blendshape_names=tuple(str(n) for n in z["blendshape_names"]),
        deltas=deltas,
        landmark_vertices=z["landmark_vertices"],
        face_material=z["face_material"],
        materials=materials,
        uv=uv,
        source=str(path),
    )


def save_npz_head(head: Head, path: str | os.PathLike[str], *, tolerance: float = 1e-5) -> Path:
    """Write ``head`` in our npz format with sparse deltas (see the module docstring)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    offsets, verts, values = sparse_deltas(head.deltas, tolerance=tolerance)
    arrays: dict[str, Any] = {
        "format": np.array(HEAD_FORMAT),
        "version": np.array(HEAD_FORMAT_VERSION, dtype=np.int64),
        "name": np.array(head.name),
        "neutral": head.neutral.astype(np.float32),
        "triangles": head.triangles.astype(np.int32),
        "face_material": head.face_material.astype(np.int16),
        "material_names": np.array([m.name for m in head.materials]),
        "material_kinds": np.array([m.kind for m in head.materials]),
        "material_colors": np.array([m.color for m in head.materials], dtype=np.float32),
        "blendshape_names": np.array(head.blendshape_names),
        "delta_offsets": offsets,
        "delta_vertices": verts,
        "delta_values": values,
        "landmark_vertices": head.landmark_vertices.astype(np.int64),
    }
    if head.uv is not None:
        arrays["uv"] = head.uv.astype(np.float32)
    np.savez_compressed(p, **arrays)
    return p
