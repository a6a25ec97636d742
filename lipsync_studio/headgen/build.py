"""Putting it together: sculpt the eyes and lips, raise the hair cap, paint the lips, brows
and hair, add the separate parts, blend the fields into blendshapes and pick the landmarks;
and the command that writes the npz."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from lipsync_studio.core.head import Head, vertex_normals
from lipsync_studio.data.heads import save_npz_head
from lipsync_studio.headgen.anatomy import (
    BLENDSHAPE_NAMES,
    BROW_BANDS,
    HAIR_BANDS,
    MAT,
    MATERIALS,
    MOUTH_Y,
)
from lipsync_studio.headgen.blendshapes import blendshape_deltas, teeth_clearance
from lipsync_studio.headgen.fields import skin_fields
from lipsync_studio.headgen.geometry import pick, smoothstep
from lipsync_studio.headgen.hair import brow_density, raise_hair
from lipsync_studio.headgen.landmarks import landmark_vertices
from lipsync_studio.headgen.mesh import Mesh, build_skin
from lipsync_studio.headgen.parts import add_ears, add_eyeballs, add_lip_lining, add_mouth
from lipsync_studio.headgen.sculpt import sculpt_eyes, sculpt_lips

log = logging.getLogger(__name__)


def _skin_materials(tris: np.ndarray, red: np.ndarray, brows: np.ndarray, hair: np.ndarray) -> np.ndarray:
    """Lips, brows (in bands by their mean density) and hair painted on the skin's triangles."""
    mat = np.full(len(tris), MAT["skin"])
    cover = hair[tris].mean(axis=1)
    for name, least in HAIR_BANDS[::-1]:
        mat[cover >= least] = MAT[name]
    density = brows[tris].mean(axis=1)
    for name, least in BROW_BANDS[::-1]:
        mat[density >= least] = MAT[name]
    mat[red[tris].all(axis=1)] = MAT["lips"]
    return mat


def _keep_the_slit_closed(deltas: np.ndarray, upper: np.ndarray, lower: np.ndarray) -> None:
    """Where a shape would lift the lower lip's edge above the upper lip's, move both edges to
    the height between, so no shape (and no sum of shapes at positive weights) crosses the lips.

    mouthClose is left alone: it undoes jawOpen on the lower lip and is only used under it.
    """
    for j, name in enumerate(BLENDSHAPE_NAMES):
        if name == "mouthClose":
            continue
        du, dl = deltas[j, upper, 1], deltas[j, lower, 1]
        crossing = dl > du
        middle = 0.5 * (du + dl)
        deltas[j, upper[crossing], 1] = middle[crossing]
        deltas[j, lower[crossing], 1] = middle[crossing]


def build_default_head() -> Head:
    """Build the default head from scratch; any machine builds the same head (every choice
    breaks its ties by ``geometry.pick``)."""
    skin = build_skin()
    sculpt_eyes(skin)
    sculpt_lips(skin)
    hair = raise_hair(skin)
    brows = brow_density(skin.vertices)
    mesh = Mesh()
    skin_mat = _skin_materials(skin.triangles, skin.lip_red, brows, hair)
    skin_idx = mesh.add("skin", skin.vertices, skin.triangles, skin_mat)
    lining = add_lip_lining(mesh, skin, skin_idx)
    add_eyeballs(mesh)
    centre_seam = pick(skin.seam_upper, np.abs(skin.vertices[skin.seam_upper, 0]))
    add_mouth(mesh, float(skin.vertices[centre_seam, 2]))
    add_ears(mesh)
    verts, tris, face_mat = mesh.arrays()

    fields = skin_fields(skin)
    jaw_weight = np.zeros(len(verts))
    jaw_weight[skin_idx] = fields.jaw
    rigid_jaw = np.zeros(len(verts), dtype=bool)
    for name in ("teeth_lower", "gums_lower", "tongue"):
        rigid_jaw[mesh.parts[name]] = True
    jaw_weight[rigid_jaw] = 1.0
    bag = mesh.parts["mouth_bag"]
    jaw_weight[bag] = smoothstep(MOUTH_Y + 0.4, MOUTH_Y - 0.6, verts[bag, 1])

    teeth_front = float(verts[mesh.parts["teeth_upper"], 2].max())
    shapes = blendshape_deltas(verts, skin_idx, fields, rigid_jaw, jaw_weight, teeth_front=teeth_front)
    deltas = np.stack([shapes[name] for name in BLENDSHAPE_NAMES]).astype(np.float32)
    _keep_the_slit_closed(deltas, skin_idx[skin.seam_upper], skin_idx[skin.seam_lower])
    for tag in ("upper", "lower"):
        index = lining[f"{tag}_index"]
        deltas[:, index] = deltas[:, skin_idx[lining[tag]]]
        # the lining lies behind the slit it follows: under the lips' own shapes it goes back
        # no further than the teeth (the jaw's carry the lower teeth along with it)
        room = teeth_clearance(verts[index], teeth_front).astype(np.float32)
        for j in (j for j, name in enumerate(BLENDSHAPE_NAMES) if not name.startswith("jaw")):
            deltas[j, index, 2] = np.maximum(deltas[j, index, 2], -room)
    normals = vertex_normals(verts, tris)
    landmarks = landmark_vertices(verts, skin, skin_idx, normals)
    return Head(
        name="default head",
        neutral=verts.astype(np.float32),
        triangles=tris.astype(np.int32),
        blendshape_names=BLENDSHAPE_NAMES,
        deltas=deltas,
        landmark_vertices=landmarks,
        face_material=face_mat.astype(np.int16),
        materials=MATERIALS,
        uv=None,
        source="lipsync_studio.headgen",
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Generate the bundled default head (npz).")
    parser.add_argument("-o", "--output", type=Path, required=True, help="where to write the .npz")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    head = build_default_head()
    path = save_npz_head(head, args.output)
    log.info(
        "wrote %s: %d vertices, %d triangles, %d blendshapes, %.2f MB",
        path,
        head.n_vertices,
        len(head.triangles),
        head.n_blendshapes,
        path.stat().st_size / 1e6,
    )
    return 0
