"""Material kinds the renderer shades by, and the kinds ICT-FaceKit paints with textures,
derived from its geometry (iris and pupil caps on the eyeballs, lips inside the lip contour)."""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping, Sequence

import numpy as np

from lipsync_studio.core.head import Material
from lipsync_studio.data.heads.geometry import fit_sphere, inside_polygon
from lipsync_studio.errors import HeadError

log = logging.getLogger(__name__)

MATERIAL_KINDS: tuple[str, ...] = (
    "skin",
    "lips",
    "teeth",
    "gums",
    "tongue",
    "mouth",
    "sclera",
    "iris",
    "pupil",
    "lashes",
    "brows",
)
"""Material kinds the renderer shades by."""

KIND_COLORS: dict[str, tuple[float, float, float]] = {
    "skin": (0.60, 0.36, 0.26),
    "lips": (0.52, 0.20, 0.18),
    "teeth": (0.80, 0.77, 0.68),
    "gums": (0.55, 0.17, 0.17),
    "tongue": (0.56, 0.20, 0.20),
    "mouth": (0.06, 0.015, 0.015),
    "sclera": (0.80, 0.78, 0.74),
    "iris": (0.12, 0.20, 0.28),
    "pupil": (0.01, 0.01, 0.01),
    "lashes": (0.03, 0.02, 0.015),
    "brows": (0.09, 0.05, 0.03),
}
"""Plausible linear-RGB albedo per kind, used when a file gives no colour of its own."""

# ICT-FaceKit materials: kind by name. Its three transparent overlays (lacrimal fluid, eye blend,
# eye occlusion) would hide the eyes if drawn opaque, so their triangles are not kept.
_ICT_KINDS: dict[str, str | None] = {
    "M_Face": "skin",
    "M_BackHead": "skin",
    "M_GumsTongue": "gums",
    "M_Teeth": "teeth",
    "M_ScleraLeft": "sclera",
    "M_ScleraRight": "sclera",
    "M_IrisLeft": "iris",
    "M_IrisRight": "iris",
    "M_LacrimalFluid": None,
    "M_EyeBlend": None,
    "M_EyeOcclusion": None,
    "M_EyeLashes": "lashes",
}

# Kind from a free-form material name (OBJ usemtl, glTF material), first match wins.
_NAME_KIND_RULES: tuple[tuple[str, str | None], ...] = (
    (r"lacrimal|occlusion|eyeblend|eye_blend|tear", None),
    (r"lash", "lashes"),
    (r"brow", "brows"),
    (r"pupil", "pupil"),
    (r"iris|cornea", "iris"),
    (r"sclera|eyeball|eye", "sclera"),
    (r"teeth|tooth", "teeth"),
    (r"tongue", "tongue"),
    (r"gum", "gums"),
    (r"lip", "lips"),
    (r"mouth|socket|cavity|interior", "mouth"),
)


def material_kind(name: str) -> str | None:
    """The shading kind for a material called ``name``; None for a transparent overlay."""
    if name in _ICT_KINDS:
        return _ICT_KINDS[name]
    low = name.lower()
    for pattern, kind in _NAME_KIND_RULES:
        if re.search(pattern, low):
            return kind
    return "skin"


ICT_IRIS_HALF_ANGLE_DEG = 26.0
"""Half-angle of the iris cap seen from the eyeball centre. The kit's outer eye shell bulges into
a cornea out to about 25-30 degrees from its axis, which is where the limbus (iris edge) lies."""

ICT_PUPIL_HALF_ANGLE_DEG = 9.0
"""Half-angle of the pupil cap: a pupil of about a third of the iris diameter, as in daylight."""

OUTER_LIP_CONTOUR = tuple(range(48, 60))
"""iBUG 68-point indices of the outer lip contour, corner to corner round the mouth."""

_EYE_KINDS = ("sclera", "iris")


def _add_material(materials: list[Material], name: str, kind: str) -> int:
    materials.append(Material(name, kind, KIND_COLORS[kind]))
    return len(materials) - 1


def _derive_eyes(
    neutral: np.ndarray,
    triangles: np.ndarray,
    face_mat: np.ndarray,
    materials: list[Material],
    *,
    iris_half_angle: float,
    pupil_half_angle: float,
) -> list[dict[str, object]]:
    """Split each eyeball into sclera, iris and pupil caps about +z; edits ``face_mat`` in place.

    Eye materials (kind sclera or iris) whose fitted spheres share a centre (closer than half the
    smaller radius) form one eyeball, e.g. the kit's outer cornea/sclera shell and its inner iris
    shell, both textured over the whole sphere. A triangle whose centroid, seen from its shell's
    centre, lies within ``pupil_half_angle`` of +z (where the face looks) is pupil, within
    ``iris_half_angle`` iris, else sclera. The caps are fixed to the mesh, so eyeLook blendshapes
    that turn the eyeball turn them with it.
    """
    kinds = [m.kind for m in materials]
    if "pupil" in kinds and np.isin(face_mat, [i for i, k in enumerate(kinds) if k == "pupil"]).any():
        return []
    centroids = neutral[triangles].mean(axis=1)
    # faces per material before any is reassigned, so the order of the shells does not matter
    original = face_mat.copy()
    shells: list[tuple[int, np.ndarray, float]] = []
    for m, kind in enumerate(kinds):
        if kind not in _EYE_KINDS:
            continue
        used = np.unique(triangles[original == m])
        if used.size >= 4:
            centre, radius = fit_sphere(neutral[used])
            shells.append((m, centre, radius))
    eyeballs: list[list[tuple[int, np.ndarray, float]]] = []
    for shell in shells:
        for eyeball in eyeballs:
            if np.linalg.norm(eyeball[0][1] - shell[1]) < 0.5 * min(eyeball[0][2], shell[2]):
                eyeball.append(shell)
                break
        else:
            eyeballs.append([shell])
    forward = np.array([0.0, 0.0, 1.0])
    cos_iris, cos_pupil = np.cos(np.radians(iris_half_angle)), np.cos(np.radians(pupil_half_angle))
    iris = pupil = -1
    report: list[dict[str, object]] = []
    for eyeball in eyeballs:
        sclera = next((m for m, _, _ in eyeball if kinds[m] == "sclera"), -1)
        counts = {"sclera": 0, "iris": 0, "pupil": 0}
        for m, centre, _ in eyeball:
            faces = np.flatnonzero(original == m)
            direction = centroids[faces] - centre
            cos = direction @ forward / np.maximum(np.linalg.norm(direction, axis=1), 1e-12)
            in_pupil = cos >= cos_pupil
            in_iris = (cos >= cos_iris) & ~in_pupil
            if in_pupil.any() and pupil < 0:
                pupil = _add_material(materials, "pupil (derived)", "pupil")
            if in_iris.any() and iris < 0:
                iris = _add_material(materials, "iris (derived)", "iris")
            face_mat[faces[in_pupil]] = pupil
            face_mat[faces[in_iris]] = iris
            rest = faces[~in_pupil & ~in_iris]
            if kinds[m] != "sclera":
                if sclera < 0:
                    sclera = _add_material(materials, "sclera (derived)", "sclera")
                face_mat[rest] = sclera
            counts["pupil"] += int(in_pupil.sum())
            counts["iris"] += int(in_iris.sum())
            counts["sclera"] += rest.size
        outer = max(eyeball, key=lambda s: s[2])
        report.append(
            {
                "materials": [materials[m].name for m, _, _ in eyeball],
                "centre": [round(float(c), 4) for c in outer[1]],
                "radius": round(outer[2], 4),
                "forward": forward.tolist(),
                "triangles": counts,
            }
        )
    return report


def _derive_lips(
    neutral: np.ndarray,
    triangles: np.ndarray,
    face_mat: np.ndarray,
    materials: list[Material],
    landmark_vertices: np.ndarray,
) -> dict[str, object] | None:
    """Mark skin triangles on the lips as lips; edits ``face_mat`` in place.

    A skin triangle is on the lips when its centroid, seen from the front (x, y), lies inside the
    outer lip contour (landmarks 48-59) and in front of the teeth (z above the frontmost tooth
    vertex, or above the deepest contour landmark for a head without teeth), which leaves out the
    mouth socket behind them.
    """
    kinds = [m.kind for m in materials]
    lip_mats = [i for i, k in enumerate(kinds) if k == "lips"]
    if lip_mats and np.isin(face_mat, lip_mats).any():
        return None
    contour = neutral[landmark_vertices[list(OUTER_LIP_CONTOUR)]]
    teeth = np.isin(face_mat, [i for i, k in enumerate(kinds) if k == "teeth"])
    if teeth.any():
        depth = float(neutral[np.unique(triangles[teeth]), 2].max())
    else:
        depth = float(contour[:, 2].min())
    skin = np.flatnonzero(np.isin(face_mat, [i for i, k in enumerate(kinds) if k == "skin"]))
    centroids = neutral[triangles[skin]].mean(axis=1)
    on_lips = skin[inside_polygon(centroids[:, :2], contour[:, :2]) & (centroids[:, 2] > depth)]
    if on_lips.size:
        face_mat[on_lips] = _add_material(materials, "lips (derived)", "lips")
    return {
        "triangles": int(on_lips.size),
        "contour_landmarks": list(OUTER_LIP_CONTOUR),
        "depth": round(depth, 4),
    }


def derive_untextured_materials(
    neutral: np.ndarray,
    triangles: np.ndarray,
    face_material: np.ndarray,
    materials: Sequence[Material],
    landmark_vertices: np.ndarray,
    *,
    iris_half_angle: float = ICT_IRIS_HALF_ANGLE_DEG,
    pupil_half_angle: float = ICT_PUPIL_HALF_ANGLE_DEG,
) -> tuple[np.ndarray, tuple[Material, ...], dict[str, object]]:
    """Material kinds a head paints with textures, derived from its geometry instead.

    The ICT-FaceKit draws the iris and pupil, and the lip colour, from textures we do not have:
    its eyeballs are whole spheres of one material and its lips are part of the face. Without
    this the renderer shows blank white eyes and skin-coloured lips. Eyeballs get sclera, iris
    and pupil caps about +z (see :func:`_derive_eyes`); skin inside the outer lip contour and in
    front of the teeth becomes lips. A part the head already has (a pupil or lips material with
    triangles) is left alone. The materials passed in keep their indices; new ones are appended.

    Parameters
    ----------
    neutral : np.ndarray [shape=(N, 3)], +y up, the face looking down +z
    triangles : np.ndarray [shape=(F, 3)]
    face_material : np.ndarray [shape=(F,)], index into ``materials``
    materials : sequence of Material
    landmark_vertices : np.ndarray [shape=(68,)], iBUG order
    iris_half_angle, pupil_half_angle : float
        Degrees from the eyeball's forward axis, seen from its centre.

    Returns
    -------
    face_material : np.ndarray [shape=(F,), int16]
    materials : tuple[Material, ...], the input ones followed by the derived ones
    derived : dict, what was derived ("eyes": one entry per eyeball, "lips"), for ``Head.extras``
    """
    if not 0.0 < pupil_half_angle < iris_half_angle < 90.0:
        raise HeadError(
            f"need 0 < pupil_half_angle < iris_half_angle < 90 degrees, got {pupil_half_angle} and "
            f"{iris_half_angle}"
        )
    v = np.asarray(neutral, dtype=np.float64)
    tris = np.asarray(triangles, dtype=np.int64)
    face_mat = np.array(face_material, dtype=np.int64)
    mats = list(materials)
    eyes = _derive_eyes(
        v, tris, face_mat, mats, iris_half_angle=iris_half_angle, pupil_half_angle=pupil_half_angle
    )
    lips = _derive_lips(v, tris, face_mat, mats, np.asarray(landmark_vertices, dtype=np.int64))
    derived: dict[str, object] = {
        "eyes": eyes,
        "lips": lips,
        "iris_half_angle_deg": iris_half_angle,
        "pupil_half_angle_deg": pupil_half_angle,
    }
    log.info(
        "derived materials: %d eyeballs split into sclera/iris/pupil, %d lip triangles",
        len(eyes),
        0 if lips is None else lips["triangles"],
    )
    return face_mat.astype(np.int16), tuple(mats), derived


def materials_by_kind(
    tris: np.ndarray,
    face_mat: np.ndarray,
    names: Sequence[str],
    colors: Mapping[str, tuple[float, float, float]],
) -> tuple[np.ndarray, np.ndarray, tuple[Material, ...], list[str]]:
    """Map named materials to kinds, drop triangles of transparent overlays, renumber."""
    kinds = [material_kind(n) for n in names]
    keep_mat = [k is not None for k in kinds]
    dropped = [n for n, k in zip(names, kinds, strict=True) if k is None]
    keep = np.asarray(keep_mat, dtype=bool)[face_mat] if len(names) else np.ones(len(tris), dtype=bool)
    new_index = np.cumsum(keep_mat) - 1
    materials = tuple(
        Material(n, k, colors.get(n, KIND_COLORS[k]))
        for n, k in zip(names, kinds, strict=True)
        if k is not None
    )
    if not materials:
        materials = (Material("skin", "skin", KIND_COLORS["skin"]),)
        return tris, np.zeros(len(tris), dtype=np.int16), materials, dropped
    if dropped:
        log.info("dropped triangles of transparent overlay materials %s", ", ".join(dropped))
    return tris[keep], new_index[face_mat[keep]].astype(np.int16), materials, dropped
