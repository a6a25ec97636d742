"""Heads for the exporter tests: a small synthetic one and ICT-FaceKit from the shared data."""

from __future__ import annotations

import numpy as np
import trimesh

from lipsync_studio.core.head import Head, Material
from lipsync_studio.resources import shared_data_dir

SMALL_NAMES = (
    "jawOpen",
    "mouthSmile_L",
    "mouthSmile_R",
    "browInnerUp_L",
    "browInnerUp_R",
    "eyeBlink_L",
    "mouthFunnel",
)
"""The synthetic head's channels: ICT-style names, browInnerUp split like ICT's, and
mouthFunnel, whose deltas are all zero (a channel that moves nothing must survive export)."""


def small_head() -> Head:
    """An icosphere of radius 10 cm with seven blendshapes, two materials, and UVs."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    v = np.asarray(sphere.vertices, dtype=np.float32)
    f = np.asarray(sphere.faces, dtype=np.int32)
    n = v.shape[0]
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    deltas = np.zeros((len(SMALL_NAMES), n, 3), dtype=np.float32)
    lower = (y < -3) & (z > 0)
    deltas[0, lower, 1] = -2.0
    deltas[1, (x > 3) & (z > 0), 1] = 1.0
    deltas[2, (x < -3) & (z > 0), 1] = 1.0
    deltas[3, (x > 0) & (y > 6), 1] = 0.8
    deltas[4, (x < 0) & (y > 6), 1] = 0.8
    deltas[5, (x > 2) & (y > 2) & (z > 5), 2] = -0.5
    centroid_y = v[f].mean(axis=1)[:, 1]
    face_material = np.where(centroid_y < -3, 1, 0).astype(np.int16)
    uv = np.stack([0.5 + np.arctan2(x, z) / (2 * np.pi), 0.5 + y / 20.0], axis=1).astype(np.float32)
    return Head(
        name="small",
        neutral=v,
        triangles=f,
        blendshape_names=SMALL_NAMES,
        deltas=deltas,
        landmark_vertices=np.arange(68, dtype=np.int64),
        face_material=face_material,
        materials=(
            Material("skin", "skin", (0.8, 0.6, 0.5)),
            Material("lips", "lips", (0.7, 0.3, 0.3)),
        ),
        uv=uv,
        source="synthetic",
    )


def ict_head() -> Head:
    """ICT-FaceKit from LIPSYNC_DATA/ict_facekit/ict_facekit_expressions.npz, quads split in two."""
    path = shared_data_dir() / "ict_facekit" / "ict_facekit_expressions.npz"
    if not path.is_file():
        raise AssertionError(
            f"ICT-FaceKit data not found at {path}; set LIPSYNC_DATA to the shared data folder"
        )
    z = np.load(path, allow_pickle=False)
    faces = z["faces"]
    tri = faces[:, 3] < 0
    first = faces[:, [0, 1, 2]]
    second = faces[~tri][:, [0, 2, 3]]
    triangles = np.concatenate([first, second]).astype(np.int32)
    fm = z["face_material"].astype(np.int16)
    face_material = np.concatenate([fm, fm[~tri]])
    kinds = (
        "skin",
        "skin",
        "tongue",
        "teeth",
        "eye",
        "eye",
        "eye",
        "eye",
        "eye",
        "eye",
        "eye",
        "eye",
    )
    materials = tuple(
        Material(str(name), kinds[i] if i < len(kinds) else "skin", (0.8, 0.6, 0.5))
        for i, name in enumerate(z["materials"])
    )
    return Head(
        name="ict",
        neutral=z["neutral"].astype(np.float32),
        triangles=triangles,
        blendshape_names=tuple(str(s) for s in z["expression_names"]),
        deltas=z["expression_deltas"].astype(np.float32),
        landmark_vertices=z["landmarks_multipie68"].astype(np.int64),
        face_material=face_material,
        materials=materials,
        source=str(path),
    )
