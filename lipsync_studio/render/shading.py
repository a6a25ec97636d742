"""What the head shaders compute with: the GLSL sources in ``render/shaders``, the
Blinn-Phong parameters of each material kind, and what they read per vertex (the surface's
albedo, and where each eye vertex lies about its eye's axis for the procedural iris)."""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from importlib import resources

import numpy as np

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads import KIND_COLORS, fit_sphere
from lipsync_studio.errors import HeadError
from lipsync_studio.render.mesh_buffers import BlendshapeMesh


@dataclass(frozen=True)
class Shading:
    """Blinn-Phong parameters of one material kind."""

    specular: float
    shininess: float
    wrap: float
    exposure: float = 1.0
    """Light reaching the surface: below 1 inside the mouth, where the lips shade it."""


SHADING: dict[str, Shading] = {
    "skin": Shading(0.10, 20.0, 0.35),
    "lips": Shading(0.22, 36.0, 0.30),
    "teeth": Shading(0.30, 60.0, 0.15, 0.85),
    "gums": Shading(0.25, 40.0, 0.25, 0.5),
    "tongue": Shading(0.28, 40.0, 0.25, 0.5),
    "mouth": Shading(0.05, 10.0, 0.30, 0.4),
    "sclera": Shading(0.35, 80.0, 0.20),
    "iris": Shading(0.45, 90.0, 0.10),
    "pupil": Shading(0.55, 110.0, 0.0),
    "lashes": Shading(0.02, 8.0, 0.50),
    "brows": Shading(0.02, 8.0, 0.50),
}
"""Shading by material kind; a kind not listed is shaded as skin."""


def shading_of(kind: str) -> Shading:
    """The shading of material ``kind``, or skin's for a kind not in ``SHADING``."""
    return SHADING.get(kind, SHADING["skin"])


def shader_source(name: str) -> str:
    """Text of ``render/shaders/<name>``."""
    return resources.files("lipsync_studio.render").joinpath("shaders", name).read_text("utf-8")


def vertex_shader_source(name: str, *, eyes: bool = False) -> str:
    """A head vertex shader with the shared lighting code (GLSL has no #include) in front,
    compiled for the eyes' program (``eye.frag``) when ``eyes``, else for every other surface."""
    return (
        "#version 330 core\n"
        + ("#define EYE_PROGRAM\n" if eyes else "")
        + shader_source("display.glsl")
        + shader_source("lighting.glsl")
        + shader_source(name)
    )


def fragment_shader_source(name: str) -> str:
    """A head fragment shader with the display transform (``display.glsl``) in front."""
    return "#version 330 core\n" + shader_source("display.glsl") + shader_source(name)


MODE_UNIFORM, MODE_VERTEX_ALBEDO, MODE_EYE = 0, 1, 2
"""How a draw range is coloured: by its material's albedo, by a per-vertex albedo (the two share
the surface program; ``u_uniform_albedo`` picks one), or procedurally as an eye (sclera, limbal
ring, iris and pupil; the eye program, ``EYE_PROGRAM`` in lighting.glsl, and ``eye.frag``)."""

SURFACE_KINDS: frozenset[str] = frozenset({"skin", "lips", "brows"})
"""Kinds coloured per vertex: where two of them meet, each vertex takes the mean colour of its
triangles, so brows, hair and lips fade into the skin over a triangle instead of a hard edge."""

EYE_KINDS: frozenset[str] = frozenset({"sclera", "iris", "pupil"})

PUPIL_RADIUS_RANGE = (0.28, 0.45)
"""Pupil radius as a share of the iris's: from a bright room's to a dim one's."""


@dataclass(frozen=True)
class VertexShading:
    """What the head shaders read per vertex (the static ``in_vertex_data`` attribute).

    Attributes
    ----------
    data : np.ndarray [shape=(N, 4), float32], per vertex: RGB albedo for surface kinds; for
        eye vertices (u, v) of its rest-pose direction from its eye's centre, across the eye's
        axis and scaled so that 1 is the iris's edge (the back of the eye lies far outside)
    pupil_radius : float, the pupil's edge in the same units
    eye_colors : (sclera, iris, pupil) linear RGB
    procedural_eyes : bool, whether the head has eyes with an iris to draw this way
    """

    data: np.ndarray
    pupil_radius: float
    eye_colors: tuple[tuple[float, float, float], ...]
    procedural_eyes: bool


_SHADING: weakref.WeakKeyDictionary[BlendshapeMesh, VertexShading] = weakref.WeakKeyDictionary()


def mesh_shading(mesh: BlendshapeMesh) -> VertexShading:
    """:func:`vertex_shading` of ``mesh``'s head, computed once per mesh: renderers sharing a mesh
    share it, and ``prepare_mesh`` computes it on the mesh-builder thread, off the GUI's."""
    cached = _SHADING.get(mesh)
    if cached is None:
        cached = _SHADING[mesh] = vertex_shading(mesh.head)
    return cached


def vertex_shading(head: Head) -> VertexShading:
    """Per-vertex albedo of the surface kinds and the eye coordinates of ``head``."""
    kinds = np.array([m.kind for m in head.materials])
    colors = np.array([m.color for m in head.materials], dtype=np.float64).reshape(-1, 3)
    tri_kind = kinds[head.face_material]
    tris = np.asarray(head.triangles, dtype=np.int64)
    n = head.n_vertices
    data = np.zeros((n, 4), dtype=np.float32)
    surface = np.isin(tri_kind, list(SURFACE_KINDS))
    total = np.zeros((n, 3))
    count = np.zeros(n)
    for corner in range(3):
        np.add.at(total, tris[surface, corner], colors[head.face_material[surface]])
        np.add.at(count, tris[surface, corner], 1.0)
    touched = count > 0
    data[touched, :3] = total[touched] / count[touched, None]

    def first_color(kind: str) -> tuple[float, float, float]:
        index = np.flatnonzero(kinds == kind)
        fallback = KIND_COLORS[kind]
        return tuple(float(c) for c in colors[index[0]]) if index.size else fallback  # type: ignore[return-value]

    eye_colors = (first_color("sclera"), first_color("iris"), first_color("pupil"))
    eyes = _eye_coordinates(head, tris, tri_kind)
    if eyes is None:
        return VertexShading(data, 0.0, eye_colors, False)
    uv, pupil_radius = eyes
    in_eye = np.unique(tris[np.isin(tri_kind, list(EYE_KINDS))])
    data[in_eye, :2] = uv[in_eye]
    data[in_eye, 2:] = 0.0
    return VertexShading(data, pupil_radius, eye_colors, True)


def _eye_coordinates(head: Head, tris: np.ndarray, tri_kind: np.ndarray) -> tuple[np.ndarray, float] | None:
    """(u, v) (N, 2) of every eye vertex and the pupil's radius, or None for a head whose eyes
    cannot be found (no iris, or an eye too small to fit a sphere to)."""
    v = np.asarray(head.neutral, dtype=np.float64)
    sclera, iris, pupil = (np.unique(tris[tri_kind == k]) for k in ("sclera", "iris", "pupil"))
    if iris.size == 0:
        return None
    mid_x = 0.5 * (v[:, 0].min() + v[:, 0].max())
    uv = np.full((len(v), 2), 8.0)
    pupil_ratios = []
    for side in (1.0, -1.0):
        mine = [s[side * (v[s, 0] - mid_x) > 0] for s in (sclera, iris, pupil)]
        shell = mine[0] if mine[0].size >= 4 else np.concatenate(mine)
        if shell.size < 4 or mine[1].size == 0:
            return None
        try:
            centre, _ = fit_sphere(v[shell])
        except HeadError:
            return None
        front = np.concatenate(mine[1:])
        axis = v[front].mean(axis=0) - centre
        axis /= np.linalg.norm(axis)
        helper = np.array([0.0, 1.0, 0.0]) if abs(axis[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        e1 = np.cross(helper, axis)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        eye = np.unique(np.concatenate(mine))
        d = v[eye] - centre
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        angle = np.arccos(np.clip(d @ axis, -1.0, 1.0))
        angle_of = dict(zip(eye.tolist(), angle, strict=True))

        def edge(inner: np.ndarray, outer: np.ndarray, angle_of: dict[int, float] = angle_of) -> float:
            # the material's boundary: between its outermost vertex and its outermost vertex
            # that no triangle of the next material shares
            a = np.array([angle_of[int(k)] for k in inner])
            own = np.array([angle_of[int(k)] for k in np.setdiff1d(inner, outer)] or [a.max()])
            return 0.5 * (float(a.max()) + float(own.max()))

        iris_edge = edge(np.concatenate([mine[1], mine[2]]), mine[0])
        scale = 1.0 / np.sin(iris_edge)
        local = np.stack([d @ e1, d @ e2], axis=1) * scale
        # the back of the eye is far outside the iris whatever its (u, v)
        local[angle > 0.5 * np.pi] = 8.0
        uv[eye] = local
        if mine[2].size:
            pupil_ratios.append(np.sin(edge(mine[2], mine[1])) * scale)
    # An eye of nested shells (ICT-FaceKit's cornea over its iris) measures its pupil on the
    # inner shell, from the outer one's centre, and comes out wide: keep it to a resting pupil.
    pupil_radius = float(np.mean(pupil_ratios)) if pupil_ratios else PUPIL_RADIUS_RANGE[1]
    return uv.astype(np.float32), float(np.clip(pupil_radius, *PUPIL_RADIUS_RANGE))
