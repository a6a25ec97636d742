"""The small synthetic head of the exporter tests (ICT-FaceKit is the ``ict_head`` fixture)."""

from __future__ import annotations

import numpy as np
import trimesh

from lipsync_studio.core.head import Head, Material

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
