"""glTF / GLB heads whose mesh carries morph targets, read with pygltflib (trimesh drops morph
targets), with the 68 landmark vertices in a ``<stem>.landmarks.json`` sidecar."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads.common import landmarks_json, make_head
from lipsync_studio.data.heads.materials import materials_by_kind
from lipsync_studio.errors import HeadError

_COMPONENT_DTYPES: dict[int, type[np.generic]] = {
    5120: np.int8,
    5121: np.uint8,
    5122: np.int16,
    5123: np.uint16,
    5125: np.uint32,
    5126: np.float32,
}
_TYPE_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _accessor(gltf: Any, index: int, path: Path) -> np.ndarray:
    """The data of accessor ``index`` as an (count, size) array, sparse accessors applied."""
    acc = gltf.accessors[index]
    dtype = np.dtype(_COMPONENT_DTYPES[acc.componentType])
    size = _TYPE_SIZES[acc.type]
    if acc.bufferView is None:
        out = np.zeros((acc.count, size), dtype=dtype)
    else:
        out = _buffer_view_array(gltf, acc.bufferView, acc.byteOffset or 0, dtype, size, acc.count, path)
    if acc.sparse is not None:
        sp = acc.sparse
        idx_dtype = np.dtype(_COMPONENT_DTYPES[sp.indices.componentType])
        where = _buffer_view_array(
            gltf, sp.indices.bufferView, sp.indices.byteOffset or 0, idx_dtype, 1, sp.count, path
        )
        vals = _buffer_view_array(
            gltf, sp.values.bufferView, sp.values.byteOffset or 0, dtype, size, sp.count, path
        )
        out = out.copy()
        out[where[:, 0].astype(np.int64)] = vals
    return out


def _buffer_view_array(
    gltf: Any, view_index: int, offset: int, dtype: np.dtype, size: int, count: int, path: Path
) -> np.ndarray:
    view = gltf.bufferViews[view_index]
    data = (
        gltf.get_data_from_buffer_uri(gltf.buffers[view.buffer].uri)
        if gltf.buffers[view.buffer].uri
        else gltf.binary_blob()
    )
    if data is None:
        raise HeadError(f"{path}: buffer {view.buffer} has no data; keep the .bin beside the .gltf")
    start = (view.byteOffset or 0) + offset
    item = dtype.itemsize * size
    stride = view.byteStride or item
    if count and start + stride * (count - 1) + item > len(data):
        raise HeadError(f"{path}: buffer view {view_index} runs past the end of its buffer")
    raw = np.frombuffer(data, dtype=np.uint8, count=stride * (count - 1) + item if count else 0, offset=start)
    if stride == item:
        return raw.view(dtype).reshape(count, size).copy()
    rows = np.lib.stride_tricks.as_strided(raw, shape=(count, item), strides=(stride, 1))
    return rows.copy().view(dtype).reshape(count, size)


def load_gltf_head(path: str | os.PathLike[str]) -> Head:
    """Load a glTF/GLB whose mesh carries morph targets, plus ``<stem>.landmarks.json``.

    All primitives of the first mesh that has morph targets are joined; each primitive's material
    becomes a :class:`Material` (kind from its name, colour from ``baseColorFactor``). Node
    transforms are not applied: the mesh is read in its own coordinates.
    """
    import pygltflib

    p = Path(path)
    sidecar = p.with_name(p.stem + ".landmarks.json")
    landmarks = landmarks_json(sidecar, "landmarks")
    try:
        gltf = pygltflib.GLTF2.load(str(p))
    except Exception as exc:  # pygltflib raises assorted errors for bad files
        raise HeadError(f"{p}: pygltflib could not read this file ({exc})") from exc
    if gltf is None or not gltf.meshes:
        raise HeadError(f"{p}: no meshes in this glTF")
    mesh = next((m for m in gltf.meshes if any(pr.targets for pr in m.primitives)), None)
    if mesh is None:
        raise HeadError(
            f"{p}: no mesh with morph targets; export the blendshapes as shape keys/morph targets"
        )
    extras = mesh.extras if isinstance(mesh.extras, dict) else {}
    names = extras.get("targetNames")
    n_targets = len(mesh.primitives[0].targets or [])
    if not isinstance(names, list) or len(names) != n_targets:
        raise HeadError(
            f"{p}: mesh.extras.targetNames must name each of the {n_targets} morph targets (got {names!r})"
        )
    vertices: list[np.ndarray] = []
    tris: list[np.ndarray] = []
    deltas: list[np.ndarray] = []
    face_mat: list[np.ndarray] = []
    mat_names: list[str] = []
    colors: dict[str, tuple[float, float, float]] = {}
    base = 0
    for prim in mesh.primitives:
        if prim.mode not in (None, 4):
            raise HeadError(f"{p}: primitive mode {prim.mode} is not triangles")
        if prim.attributes.POSITION is None:
            raise HeadError(f"{p}: a primitive has no POSITION")
        pos = _accessor(gltf, prim.attributes.POSITION, p).astype(np.float32)
        if prim.indices is None:
            idx = np.arange(pos.shape[0], dtype=np.int64).reshape(-1, 3)
        else:
            idx = _accessor(gltf, prim.indices, p).astype(np.int64).reshape(-1, 3)
        targets = prim.targets or []
        if len(targets) != n_targets:
            raise HeadError(f"{p}: primitives disagree on the number of morph targets")
        d = np.zeros((n_targets, pos.shape[0], 3), dtype=np.float32)
        for j, target in enumerate(targets):
            acc = target.get("POSITION") if isinstance(target, dict) else getattr(target, "POSITION", None)
            if acc is not None:
                d[j] = _accessor(gltf, acc, p)
        mname = "skin"
        if prim.material is not None and gltf.materials:
            mat = gltf.materials[prim.material]
            mname = mat.name or f"material{prim.material}"
            pbr = mat.pbrMetallicRoughness
            if pbr is not None and pbr.baseColorFactor is not None:
                colors[mname] = tuple(float(c) for c in pbr.baseColorFactor[:3])  # type: ignore[assignment]
        if mname not in mat_names:
            mat_names.append(mname)
        vertices.append(pos)
        tris.append(idx + base)
        deltas.append(d)
        face_mat.append(np.full(idx.shape[0], mat_names.index(mname), dtype=np.int64))
        base += pos.shape[0]
    all_tris, fm, materials, dropped = materials_by_kind(
        np.concatenate(tris).astype(np.int32), np.concatenate(face_mat), mat_names, colors
    )
    return make_head(
        name=mesh.name or p.stem,
        neutral=np.concatenate(vertices),
        triangles=all_tris,
        blendshape_names=tuple(str(n) for n in names),
        deltas=np.concatenate(deltas, axis=1),
        landmark_vertices=landmarks,
        face_material=fm,
        materials=materials,
        uv=None,
        source=str(p),
        extras={"dropped_materials": dropped},
    )
