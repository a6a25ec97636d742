"""The head model: a neutral mesh, triangles, named blendshape deltas and 68 landmark vertices.

Coordinates: right-handed, +y up, the face looking down +z, in the head's own units
(centimetres for ICT-FaceKit and the default head). Blendshape j at weight b_j moves vertex v
by ``b_j * deltas[j, v]``.

Vertex normals live here too, once, for the renderer (every frame), the exporters and the
default-head generator: :class:`NormalAccumulator` and :func:`vertex_normals`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse

from lipsync_studio.errors import HeadError

N_LANDMARKS = 68


@dataclass(frozen=True)
class Material:
    """A material group: a name, a kind the renderer shades by, and a linear RGB colour."""

    name: str
    kind: str
    color: tuple[float, float, float]


@dataclass(frozen=True)
class Head:
    """A blendshape head.

    Attributes
    ----------
    name : str
    neutral : np.ndarray [shape=(N, 3), float32]
    triangles : np.ndarray [shape=(F, 3), int32]
    blendshape_names : tuple[str, ...] [len J]
    deltas : np.ndarray [shape=(J, N, 3), float32]
    landmark_vertices : np.ndarray [shape=(68,), int64], iBUG/Multi-PIE order
    face_material : np.ndarray [shape=(F,), int16] index into ``materials``
    materials : tuple[Material, ...]
    uv : np.ndarray [shape=(N, 2), float32] or None
    source : str, where it was loaded from
    """

    name: str
    neutral: np.ndarray
    triangles: np.ndarray
    blendshape_names: tuple[str, ...]
    deltas: np.ndarray
    landmark_vertices: np.ndarray
    face_material: np.ndarray
    materials: tuple[Material, ...]
    uv: np.ndarray | None = None
    source: str = ""
    extras: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        validate_head(self)

    @property
    def n_vertices(self) -> int:
        return int(self.neutral.shape[0])

    @property
    def n_blendshapes(self) -> int:
        return len(self.blendshape_names)

    def deform(self, weights: np.ndarray) -> np.ndarray:
        """Vertices for blendshape weights ``weights`` (J,): neutral + sum_j b_j deltas_j, (N, 3)."""
        w = np.asarray(weights, dtype=np.float32).reshape(-1)
        if w.shape[0] != self.n_blendshapes:
            raise HeadError(f"{self.name}: got {w.shape[0]} weights for {self.n_blendshapes} blendshapes")
        flat = self.deltas.reshape(self.n_blendshapes, -1)
        return self.neutral + (w @ flat).reshape(-1, 3)

    def landmarks_3d(self, weights: np.ndarray | None = None) -> np.ndarray:
        """The 68 landmark vertices, (68, 3), at the neutral or under ``weights``."""
        idx = self.landmark_vertices
        base = self.neutral[idx]
        if weights is None:
            return base
        w = np.asarray(weights, dtype=np.float32).reshape(-1)
        return base + np.einsum("j,jlc->lc", w, self.deltas[:, idx, :])


def validate_head(head: Head) -> None:
    """Raise ``HeadError`` naming the head and the fault for any inconsistency."""
    who = head.name or "head"
    v = head.neutral
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
        raise HeadError(f"{who}: neutral must be (N, 3) with N >= 3, got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise HeadError(f"{who}: the neutral mesh has non-finite vertex coordinates")
    n = v.shape[0]
    t = head.triangles
    if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] == 0:
        raise HeadError(f"{who}: triangles must be (F, 3), got {t.shape}")
    if t.min() < 0 or t.max() >= n:
        raise HeadError(f"{who}: triangle indices must lie in [0, {n}), got [{t.min()}, {t.max()}]")
    d = head.deltas
    j = len(head.blendshape_names)
    if d.ndim != 3 or d.shape != (j, n, 3):
        raise HeadError(
            f"{who}: blendshape deltas must be ({j}, {n}, 3) for {j} names and {n} vertices, got {d.shape}"
        )
    if len(set(head.blendshape_names)) != j:
        raise HeadError(f"{who}: blendshape names are not unique")
    if not np.all(np.isfinite(d)):
        bad = sorted({head.blendshape_names[i] for i in np.nonzero(~np.isfinite(d))[0]})
        raise HeadError(f"{who}: non-finite deltas in blendshapes {', '.join(bad[:5])}")
    lm = head.landmark_vertices
    if lm.shape != (N_LANDMARKS,):
        raise HeadError(f"{who}: need {N_LANDMARKS} landmark vertex indices, got {lm.shape}")
    if lm.min() < 0 or lm.max() >= n:
        raise HeadError(f"{who}: landmark vertex indices must lie in [0, {n}), got [{lm.min()}, {lm.max()}]")
    fm = head.face_material
    if fm.shape != (t.shape[0],):
        raise HeadError(
            f"{who}: face_material must have one entry per triangle ({t.shape[0]}), got {fm.shape}"
        )
    if len(head.materials) == 0 or fm.min() < 0 or fm.max() >= len(head.materials):
        raise HeadError(f"{who}: face_material indices must lie in [0, {len(head.materials)})")
    if head.uv is not None and head.uv.shape != (n, 2):
        raise HeadError(f"{who}: uv must be ({n}, 2), got {head.uv.shape}")


class NormalAccumulator:
    """Area-weighted vertex normals for a fixed triangle list, recomputed per frame.

    The normal of vertex v is the sum over its triangles of the edge cross product
    ``(p1 - p0) x (p2 - p0)``, whose length is twice the triangle's area, so big triangles
    weigh more. The vertex-triangle incidence is a sparse (N, F) matrix built once, so each call
    costs one cross product per triangle and one sparse product, cheaper than ``np.bincount``
    or ``np.add.at`` (docs/measurements.md).

    Parameters
    ----------
    triangles : np.ndarray [shape=(F, 3), int], counter-clockwise seen from outside
    n_vertices : int
    """

    def __init__(self, triangles: np.ndarray, n_vertices: int) -> None:
        tri = np.asarray(triangles, dtype=np.int64)
        if tri.ndim != 2 or tri.shape[1] != 3:
            raise HeadError(f"triangles must be (F, 3), got {tri.shape}")
        if tri.size and (tri.min() < 0 or tri.max() >= n_vertices):
            raise HeadError(f"triangle indices must lie in [0, {n_vertices}), got [{tri.min()}, {tri.max()}]")
        self.triangles = tri
        self.n_vertices = int(n_vertices)
        self._corners = tuple(np.ascontiguousarray(tri[:, k]) for k in range(3))
        n_faces = tri.shape[0]
        self._incidence = scipy.sparse.csr_matrix(
            (np.ones(3 * n_faces, dtype=np.float32), (tri.reshape(-1), np.repeat(np.arange(n_faces), 3))),
            shape=(n_vertices, n_faces),
        )

    def __call__(self, vertices: np.ndarray, *, unit: bool = True) -> np.ndarray:
        """Vertex normals of ``vertices``.

        Parameters
        ----------
        vertices : np.ndarray [shape=(N, 3)]
            float32 is computed in float32 (the renderer's case), anything else in float64.
        unit : bool
            With False the area-weighted sums are returned as they are, for a consumer that
            normalises anyway (the vertex shaders): a third cheaper.

        Returns
        -------
        np.ndarray [shape=(N, 3)], float32 or float64 as ``vertices``
            Unit length when ``unit``; a vertex on no triangle, or whose triangles cancel out,
            gets +z (facing the camera) so every normal stays unit length.
        """
        v = np.asarray(vertices)
        v = v if v.dtype == np.float32 else v.astype(np.float64)
        if v.shape != (self.n_vertices, 3):
            raise HeadError(f"vertices must be ({self.n_vertices}, 3) for these triangles, got {v.shape}")
        normals = np.asarray(self._incidence @ _face_vectors(v, self._corners), dtype=v.dtype)
        return _unit(normals) if unit else normals


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray, *, unit: bool = True) -> np.ndarray:
    """Area-weighted vertex normals (N, 3) of ``vertices`` (N, 3) and ``triangles`` (F, 3).

    A one-off :class:`NormalAccumulator`; build one yourself to recompute the normals of a
    deforming mesh. float32 vertices give float32 normals, others float64; see
    :meth:`NormalAccumulator.__call__` for ``unit`` and degenerate vertices.
    """
    v = np.asarray(vertices)
    return NormalAccumulator(triangles, int(v.shape[0]))(v, unit=unit)


def _face_vectors(vertices: np.ndarray, corners: tuple[np.ndarray, ...]) -> np.ndarray:
    """Cross products (F, 3) of triangle edges: the face normal times twice the area."""
    # Written out per component: several times faster than np.cross on (F, 3) arrays.
    x, y, z = vertices[:, 0], vertices[:, 1], vertices[:, 2]
    i0, i1, i2 = corners
    ax, ay, az = x[i0], y[i0], z[i0]
    ux, uy, uz = x[i1] - ax, y[i1] - ay, z[i1] - az
    vx, vy, vz = x[i2] - ax, y[i2] - ay, z[i2] - az
    return np.stack([uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx], axis=1)


def _unit(normals: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length in place; a zero row becomes +z."""
    length = np.linalg.norm(normals, axis=1)
    degenerate = length < 1e-20
    normals[degenerate] = (0.0, 0.0, 1.0)
    length[degenerate] = 1.0
    normals /= length[:, None]
    return normals
