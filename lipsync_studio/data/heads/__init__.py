"""Loaders for blendshape heads: the bundled default head, ICT-FaceKit, OBJ folders and glTF.

Every loader returns a :class:`~lipsync_studio.core.head.Head` whose 68 landmark vertices are in
iBUG/Multi-PIE order; the paper's 2-D key shapes (section 3.2, eq. 12-14) are projections of
these vertices, so a head is only usable once they are right.

Sources accepted by :func:`load_head`:

``None`` or ``"default"``
    The head bundled in ``assets/heads/default_head.npz``, made by
    :mod:`lipsync_studio.headgen`.
``"ict"``
    ``shared_data_dir()/ict_facekit/ict_facekit_expressions.npz``.
a ``.npz`` file
    Either our own head format (:mod:`.npz`) or the ICT-FaceKit npz.
a folder
    The ICT-FaceKit ``FaceXModel`` layout (``generic_neutral_mesh.obj``, one OBJ per expression
    and ``vertex_indices.json`` whose ``idx_to_landmark_verts`` holds the 68 landmark vertices),
    or a plain OBJ folder (``neutral.obj``, ``<shape>.obj`` per blendshape and
    ``landmarks.json`` = ``{"landmarks": [68 ints]}``).
a ``.glb`` / ``.gltf`` file
    Morph targets named by ``mesh.extras.targetNames``, with a sidecar ``<stem>.landmarks.json``.

One module a job: :mod:`.dispatch` (the source resolution above), :mod:`.npz` (our format),
:mod:`.ict`, :mod:`.obj`, :mod:`.gltf`, :mod:`.materials` (kinds, colours and the materials
derived from geometry), :mod:`.geometry` (sphere fit, point in polygon) and :mod:`.common`
(what the loaders share). The public names are importable from this package.
"""

from __future__ import annotations

from lipsync_studio.data.heads.dispatch import load_head
from lipsync_studio.data.heads.geometry import fit_sphere, inside_polygon
from lipsync_studio.data.heads.gltf import load_gltf_head
from lipsync_studio.data.heads.ict import (
    ICT_NEUTRAL_OBJ,
    ICT_NPZ_NAME,
    ICT_VERTEX_INDICES,
    load_ict_folder,
    load_ict_npz,
    triangulate_quads,
)
from lipsync_studio.data.heads.materials import (
    ICT_IRIS_HALF_ANGLE_DEG,
    ICT_PUPIL_HALF_ANGLE_DEG,
    KIND_COLORS,
    MATERIAL_KINDS,
    OUTER_LIP_CONTOUR,
    derive_untextured_materials,
    material_kind,
)
from lipsync_studio.data.heads.npz import (
    HEAD_FORMAT,
    HEAD_FORMAT_VERSION,
    expand_sparse_deltas,
    load_npz_head,
    save_npz_head,
    sparse_deltas,
)
from lipsync_studio.data.heads.obj import OBJ_LANDMARKS, OBJ_NEUTRAL, load_obj_folder

__all__ = [
    "HEAD_FORMAT",
    "HEAD_FORMAT_VERSION",
    "ICT_IRIS_HALF_ANGLE_DEG",
    "ICT_NEUTRAL_OBJ",
    "ICT_NPZ_NAME",
    "ICT_PUPIL_HALF_ANGLE_DEG",
    "ICT_VERTEX_INDICES",
    "KIND_COLORS",
    "MATERIAL_KINDS",
    "OBJ_LANDMARKS",
    "OBJ_NEUTRAL",
    "OUTER_LIP_CONTOUR",
    "derive_untextured_materials",
    "expand_sparse_deltas",
    "fit_sphere",
    "inside_polygon",
    "load_gltf_head",
    "load_head",
    "load_ict_folder",
    "load_ict_npz",
    "load_npz_head",
    "load_obj_folder",
    "material_kind",
    "save_npz_head",
    "sparse_deltas",
    "triangulate_quads",
]
