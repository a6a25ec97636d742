"""CPU side of the head mesh: blendshape blending, normals that follow it, and draw ranges.

Blending is the linear combination of basis poses of the paper's section 3.2: with weights
``b`` (the solution of eq. 12-14), vertex ``v`` sits at ``neutral[v] + sum_j b_j deltas[j, v]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lipsync_studio.core.head import Head, NormalAccumulator
from lipsync_studio.errors import HeadError

HIDDEN_KINDS: frozenset[str] = frozenset({"hidden", "lashes"})
"""Material kinds that are not drawn: blended tear-film or occlusion shells, and lash cards.
Lash cards are made for an alpha texture (the renderer draws no textures); drawn solid, ICT's
showed as thick dark bands above and below each eye, so the eyes are shown without them."""

INTERIOR_KINDS: frozenset[str] = frozenset({"mouth", "teeth", "gums", "tongue"})
"""Material kinds inside the mouth, darkened with depth to stand in for occlusion by the lips."""

TWO_SIDED_KINDS: frozenset[str] = frozenset({"lashes", "brows"})
"""Kinds made of thin cards, seen from both sides whatever their winding."""

OUTWARD_FRACTION = 0.5
"""A consistently wound material is culled when more than this share of it faces outward."""

ACTIVE_WEIGHT = 1e-6
"""Weights at or below this magnitude are skipped when blending."""


@dataclass(frozen=True)
class DrawRange:
    """A run of triangles of one material in the sorted index buffer."""

    material: int
    first: int
    count: int
    two_sided: bool


class BlendshapeMesh:
    """A head ready to draw: triangles sorted by material, per-vertex occlusion, CPU blending.

    Parameters
    ----------
    head : Head

    Attributes
    ----------
    indices : np.ndarray [shape=(F', 3), uint32], visible triangles sorted by material
    ranges : list[DrawRange], one per visible material, in index (not triangle) units
    occlusion : np.ndarray [shape=(N,), float32], 1 outside the mouth, down to ~0.2 at its back
    """

    def __init__(self, head: Head) -> None:
        self.head = head
        kinds = [m.kind for m in head.materials]
        face_material = np.asarray(head.face_material, dtype=np.int64)
        visible = np.array([kinds[m] not in HIDDEN_KINDS for m in face_material])
        if not visible.any():
            raise HeadError(f"{head.name}: every material is of a hidden kind; nothing to draw")
        order = np.argsort(face_material[visible], kind="stable")
        tris = np.asarray(head.triangles, dtype=np.int64)[visible][order]
        mats = face_material[visible][order]
        self.indices = tris.astype(np.uint32)
        starts = np.flatnonzero(np.r_[True, mats[1:] != mats[:-1]])
        ends = np.r_[starts[1:], mats.shape[0]]
        centre = (head.neutral.min(axis=0) + head.neutral.max(axis=0)) / 2.0
        ranges = []
        for s, e in zip(starts, ends, strict=True):
            material = int(mats[s])
            kind = kinds[material]
            # A mouth bag is wound to be seen from inside: culling hides its near wall, which
            # would otherwise cover the teeth. Outside surfaces are culled only if wound outward.
            two_sided = (
                kind in TWO_SIDED_KINDS
                or not _consistently_wound(tris[s:e], head.n_vertices)
                or (
                    kind not in INTERIOR_KINDS
                    and _outward_fraction(head.neutral, tris[s:e], centre) <= OUTWARD_FRACTION
                )
            )
            ranges.append(
                DrawRange(material=material, first=int(s) * 3, count=int(e - s) * 3, two_sided=two_sided)
            )
        # Big closed surfaces first: they fill the depth buffer early, so the mouth interior and
        # the back of the head behind them are rejected before shading.
        self.ranges: list[DrawRange] = sorted(ranges, key=lambda r: (r.two_sided, -r.count))
        self.normals = NormalAccumulator(tris, head.n_vertices)
        # Triangles no shape moves keep their neutral normals: their share of each vertex's sum
        # is added once here, and per frame only the others are recomputed (on the default head
        # most of its triangles move under no shape).
        moving_faces = (np.asarray(head.deltas) != 0.0).any(axis=(0, 2))[tris].any(axis=1)
        self._moving_normals = NormalAccumulator(tris[moving_faces], head.n_vertices)
        neutral32 = np.ascontiguousarray(head.neutral, dtype=np.float32)
        self._still_normals = NormalAccumulator(tris[~moving_faces], head.n_vertices)(neutral32, unit=False)
        self._flat_deltas = np.ascontiguousarray(
            head.deltas.reshape(head.n_blendshapes, -1), dtype=np.float32
        )
        self._neutral = np.ascontiguousarray(head.neutral, dtype=np.float32)
        self._dense_above = max(head.n_blendshapes // 3, 1)
        self.occlusion = _mouth_occlusion(head, tris, mats)

    def blend(self, weights: np.ndarray) -> np.ndarray:
        """Positions (N, 3) float32 for weights ``b`` (J,): neutral + sum_j b_j deltas_j."""
        w = np.asarray(weights, dtype=np.float32).reshape(-1)
        if w.shape[0] != self.head.n_blendshapes:
            raise HeadError(
                f"{self.head.name}: got {w.shape[0]} weights for {self.head.n_blendshapes} blendshapes"
            )
        active = np.flatnonzero(np.abs(w) > ACTIVE_WEIGHT)
        if active.size == 0:
            return self._neutral.copy()
        if active.size > self._dense_above:
            offset = w @ self._flat_deltas
        else:
            # Speech moves a handful of shapes: adding their rows in place beats a full product
            # and, unlike fancy indexing, copies nothing.
            offset = np.zeros(self._flat_deltas.shape[1], dtype=np.float32)
            for j in active:
                offset += w[j] * self._flat_deltas[j]
        return self._neutral + offset.reshape(-1, 3)

    def deform(self, weights: np.ndarray, *, unit: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """(positions, normals), each (N, 3) float32, for weights (J,).

        Normals are unit length unless ``unit=False`` (see
        :class:`~lipsync_studio.core.head.NormalAccumulator`), the renderer's case: then only the
        triangles some shape moves are recomputed, the same sums to float32 rounding.
        """
        positions = self.blend(weights)
        if unit:
            return positions, self.normals(positions, unit=True)
        return positions, self._still_normals + self._moving_normals(positions, unit=False)


def _consistently_wound(tris: np.ndarray, n_vertices: int) -> bool:
    """True when no edge is walked twice in the same direction (neighbours agree on winding)."""
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    codes = directed[:, 0].astype(np.int64) * n_vertices + directed[:, 1]
    return bool(np.unique(codes).size == codes.size)


def _outward_fraction(vertices: np.ndarray, tris: np.ndarray, centre: np.ndarray) -> float:
    """Share of triangles whose winding normal points away from the head's centre.

    Above one half for an outward-wound skin or eyeball; below it for an inward-wound one,
    which culling would hollow out.
    """
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    normal = np.cross(b - a, c - a)
    centroid = (a + b + c) / 3.0
    return float(np.mean(np.einsum("ij,ij->i", normal, centroid - centre) > 0.0))


def _mouth_occlusion(head: Head, tris: np.ndarray, mats: np.ndarray) -> np.ndarray:
    """Per-vertex light factor: 1 outside, falling with depth behind the front of the mouth.

    Without shadows the key light would light the back of the mouth as brightly as the cheek;
    this cheap stand-in keeps the interior dark but readable and the front teeth bright.
    """
    occlusion = np.ones(head.n_vertices, dtype=np.float32)
    interior = np.array([head.materials[m].kind in INTERIOR_KINDS for m in mats])
    if not interior.any():
        return occlusion
    inside = np.unique(tris[interior])
    outside = np.unique(tris[~interior])
    inside = np.setdiff1d(inside, outside)
    if inside.size == 0:
        return occlusion
    z = head.neutral[inside, 2]
    front, back = float(z.max()), float(z.min())
    depth = (front - z) / max(front - back, 1e-6)
    occlusion[inside] = 0.2 + 0.8 * (1.0 - depth) ** 2
    return occlusion
