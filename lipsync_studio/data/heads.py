"""Loaders for blendshape heads: the bundled default head, ICT-FaceKit, OBJ folders and glTF.

Every loader returns a :class:`~lipsync_studio.core.head.Head` whose 68 landmark vertices are in
iBUG/Multi-PIE order; the paper's 2-D key shapes (section 3.2, eq. 12-14) are projections of
these vertices, so a head is only usable once they are right.

Sources accepted by :func:`load_head`:

``None`` or ``"default"``
    The head bundled in ``assets/heads/default_head.npz``, made by
    :mod:`lipsync_studio.data.default_head_builder`.
``"ict"``
    ``shared_data_dir()/ict_facekit/ict_facekit_expressions.npz``.
a ``.npz`` file
    Either our own head format (below) or the ICT-FaceKit npz.
a folder
    The ICT-FaceKit ``FaceXModel`` layout (``generic_neutral_mesh.obj``, one OBJ per expression
    and ``vertex_indices.json`` whose ``idx_to_landmark_verts`` holds the 68 landmark vertices),
    or a plain OBJ folder (``neutral.obj``, ``<shape>.obj`` per blendshape and
    ``landmarks.json`` = ``{"landmarks": [68 ints]}``).
a ``.glb`` / ``.gltf`` file
    Morph targets named by ``mesh.extras.targetNames``, with a sidecar ``<stem>.landmarks.json``.

Our own npz format (``format = "lipsync-studio.head"``, ``version = 1``), loaded without pickle:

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

import json
import logging
import os
import re
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.head import N_LANDMARKS, Head, Material
from lipsync_studio.errors import HeadError
from lipsync_studio.resources import default_head_path, shared_data_dir

log = logging.getLogger(__name__)

HEAD_FORMAT = "lipsync-studio.head"
HEAD_FORMAT_VERSION = 1

ICT_NPZ_NAME = "ict_facekit_expressions.npz"
ICT_NEUTRAL_OBJ = "generic_neutral_mesh.obj"
ICT_VERTEX_INDICES = "vertex_indices.json"
OBJ_NEUTRAL = "neutral.obj"
OBJ_LANDMARKS = "landmarks.json"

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


_ARKIT_SIDE = re.compile(r"^(?P<stem>.+)_(?P<side>[LR])$")


def arkit_name(name: str) -> str:
    """The Apple ARKit spelling of a blendshape name: ``mouthSmile_L`` -> ``mouthSmileLeft``.

    ``_L`` is the character's left (+x when the face looks down +z), which ARKit also calls Left.
    """
    m = _ARKIT_SIDE.match(name)
    if m is None:
        return name
    return m.group("stem") + ("Left" if m.group("side") == "L" else "Right")


# ---------------------------------------------------------------------------------------------
# public entry point
# ---------------------------------------------------------------------------------------------


def load_head(source: str | os.PathLike[str] | None = None) -> Head:
    """Load a head from a name, an ``.npz``, a folder of OBJ files or a glTF file.

    Parameters
    ----------
    source : str or path or None
        ``None``/``"default"`` (the bundled head), ``"ict"`` (ICT-FaceKit from the shared data),
        or a path; see the module docstring for the formats.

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
                "`python -m lipsync_studio.data.default_head_builder -o assets/heads/default_head.npz`"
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


# ---------------------------------------------------------------------------------------------
# npz: ours and ICT-FaceKit's
# ---------------------------------------------------------------------------------------------


def _open_npz(path: Path) -> Mapping[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as exc:
        raise HeadError(f"{path}: holds pickled objects or is not an npz ({exc}); re-export it") from exc
    except OSError as exc:
        raise HeadError(f"{path}: cannot read the npz ({exc})") from exc


def load_npz_head(path: str | os.PathLike[str]) -> Head:
    """Load our own head npz or the ICT-FaceKit npz, told apart by their keys."""
    p = Path(path)
    z = _open_npz(p)
    if "expression_deltas" in z and "landmarks_multipie68" in z:
        return _ict_from_arrays(z, p)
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


def _require(z: Mapping[str, np.ndarray], keys: Sequence[str], path: Path) -> None:
    missing = [k for k in keys if k not in z]
    if missing:
        raise HeadError(f"{path}: missing keys {', '.join(missing)}")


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
    _require(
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
        _require(z, ["delta_offsets", "delta_vertices", "delta_values"], path)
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
    return _make_head(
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


def load_ict_npz(path: str | os.PathLike[str]) -> Head:
    """Load the ICT-FaceKit npz (keys as in its README in the shared data).

    The iris, pupil and lips, which the kit paints from textures, are derived from the geometry
    by :func:`derive_untextured_materials`; ``extras["derived_materials"]`` says what was made.
    """
    p = Path(path)
    return _ict_from_arrays(_open_npz(p), p)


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


def _ict_from_arrays(z: Mapping[str, np.ndarray], path: Path) -> Head:
    _require(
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
    tris, face_mat_out, materials, dropped = _materials_by_kind(tris, face_mat, mat_names, {})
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
    return _make_head(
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


# ---------------------------------------------------------------------------------------------
# materials the ICT-FaceKit paints with textures, derived from geometry
# ---------------------------------------------------------------------------------------------

ICT_IRIS_HALF_ANGLE_DEG = 26.0
"""Half-angle of the iris cap seen from the eyeball centre. The kit's outer eye shell bulges into
a cornea out to about 25-30 degrees from its axis, which is where the limbus (iris edge) lies."""

ICT_PUPIL_HALF_ANGLE_DEG = 9.0
"""Half-angle of the pupil cap: a pupil of about a third of the iris diameter, as in daylight."""

OUTER_LIP_CONTOUR = tuple(range(48, 60))
"""iBUG 68-point indices of the outer lip contour, corner to corner round the mouth."""

_EYE_KINDS = ("sclera", "iris")


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares sphere through ``points``.

    ``|p - c|^2 = r^2`` is linear in ``(c, r^2 - |c|^2)``: ``2 p.c + k = |p|^2``.

    Parameters
    ----------
    points : np.ndarray [shape=(P, 3)], P >= 4, not coplanar

    Returns
    -------
    centre : np.ndarray [shape=(3,), float64]
    radius : float
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 4:
        raise HeadError(f"a sphere needs at least 4 points of shape (P, 3), got {p.shape}")
    a = np.column_stack([2.0 * p, np.ones(p.shape[0])])
    solution, _, rank, _ = np.linalg.lstsq(a, (p**2).sum(axis=1), rcond=None)
    if rank < 4:
        raise HeadError(f"the {p.shape[0]} points are coplanar or collinear: no sphere fits them")
    centre = solution[:3]
    return centre, float(np.sqrt(max(solution[3] + centre @ centre, 0.0)))


def inside_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd test of points against a closed polygon.

    Parameters
    ----------
    points : np.ndarray [shape=(P, 2)]
    polygon : np.ndarray [shape=(K, 2)], vertices in order; the last joins the first

    Returns
    -------
    np.ndarray [shape=(P,), bool]
    """
    pts = np.asarray(points, dtype=np.float64)
    poly = np.asarray(polygon, dtype=np.float64)
    x, y = pts[:, 0:1], pts[:, 1:2]
    x0, y0 = poly[:, 0], poly[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 > y) != (y1 > y)
    # only straddling edges are counted, so y1 != y0 wherever the quotient is used
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.count_nonzero(straddles & (x < x_cross), axis=1) % 2 == 1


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


def _materials_by_kind(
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


# ---------------------------------------------------------------------------------------------
# OBJ folders (trimesh)
# ---------------------------------------------------------------------------------------------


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


def _landmarks_json(path: Path, key: str) -> np.ndarray:
    if not path.is_file():
        raise HeadError(
            f"{path} is missing: it must give the {N_LANDMARKS} landmark vertex indices as "
            f'{{"{key}": [{N_LANDMARKS} ints]}}'
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        values = data[key]
        lm = np.asarray(values, dtype=np.int64)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise HeadError(f"{path}: expected a JSON object with {key!r}: [{N_LANDMARKS} ints] ({exc})") from exc
    if lm.shape != (N_LANDMARKS,):
        raise HeadError(f"{path}: {key!r} must hold {N_LANDMARKS} vertex indices, got shape {lm.shape}")
    return lm


def _obj_folder_head(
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
    tris, face_mat_out, materials, dropped = _materials_by_kind(tris, face_mat, mat_names, colors)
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
    return _make_head(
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


def load_ict_folder(folder: str | os.PathLike[str]) -> Head:
    """Load the ICT-FaceKit's published ``FaceXModel`` folder.

    Expressions are those listed under ``expressions`` in ``vertex_indices.json`` (identity
    OBJs and the rest are ignored); landmarks are its ``idx_to_landmark_verts``. Iris, pupil and
    lips are derived from the geometry as for :func:`load_ict_npz`.
    """
    f = Path(folder)
    config_path = f / ICT_VERTEX_INDICES
    landmarks = _landmarks_json(config_path, "idx_to_landmark_verts")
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
    return _obj_folder_head(f, ICT_NEUTRAL_OBJ, expressions, landmarks, "ICT-FaceKit", derive_materials=True)


def load_obj_folder(folder: str | os.PathLike[str]) -> Head:
    """Load ``neutral.obj`` plus ``<shape>.obj`` per blendshape and ``landmarks.json``."""
    f = Path(folder)
    landmarks = _landmarks_json(f / OBJ_LANDMARKS, "landmarks")
    shapes = sorted(p.stem for p in f.glob("*.obj") if p.name != OBJ_NEUTRAL)
    return _obj_folder_head(f, OBJ_NEUTRAL, shapes, landmarks, f.name)


# ---------------------------------------------------------------------------------------------
# glTF / GLB (pygltflib: trimesh drops morph targets)
# ---------------------------------------------------------------------------------------------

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
    landmarks = _landmarks_json(sidecar, "landmarks")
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
    all_tris, fm, materials, dropped = _materials_by_kind(
        np.concatenate(tris).astype(np.int32), np.concatenate(face_mat), mat_names, colors
    )
    return _make_head(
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


# ---------------------------------------------------------------------------------------------


def _make_head(
    *,
    name: str,
    neutral: np.ndarray,
    triangles: np.ndarray,
    blendshape_names: tuple[str, ...],
    deltas: np.ndarray,
    landmark_vertices: np.ndarray,
    face_material: np.ndarray,
    materials: tuple[Material, ...],
    uv: np.ndarray | None,
    source: str,
    extras: dict[str, object] | None = None,
) -> Head:
    """Build a Head with canonical dtypes; validation failures name the source file."""
    try:
        return Head(
            name=name,
            neutral=np.ascontiguousarray(neutral, dtype=np.float32),
            triangles=np.ascontiguousarray(triangles, dtype=np.int32),
            blendshape_names=blendshape_names,
            deltas=np.ascontiguousarray(deltas, dtype=np.float32),
            landmark_vertices=np.asarray(landmark_vertices, dtype=np.int64).reshape(-1),
            face_material=np.asarray(face_material, dtype=np.int16),
            materials=materials,
            uv=uv,
            source=source,
            extras=dict(extras or {}),
        )
    except HeadError as exc:
        raise HeadError(f"{source}: {exc}; fix or re-export the head") from exc
