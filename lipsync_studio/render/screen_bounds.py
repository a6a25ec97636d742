"""Where a head is: the face box the camera frames, and the pixels a head can cover on screen.

The covered region lets the edge filter skip pixels that hold only background. It is the
projection of the neutral's convex hull (the vertices no shape moves lie inside it) and of the
vertices some shape moves, as blended on the CPU path. The GPU path has no blended positions on
the CPU; it widens the hull by how far the active shapes can move a vertex (the largest delta of
each, times |b_j|). Only vertices of drawn triangles count (heads carry hidden shells and loose
vertices).
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.spatial

from lipsync_studio.core.head import Head
from lipsync_studio.render.camera import OrbitCamera
from lipsync_studio.render.mesh_buffers import BlendshapeMesh

Region = tuple[int, int, int, int]
"""(x, y, width, height) in pixels, bottom-left origin."""


def face_box(head: Head) -> tuple[np.ndarray, np.ndarray]:
    """The box to frame: the 68 landmarks (brows to chin) with a margin, clipped to the mesh.

    Returns
    -------
    (lower, upper) : each np.ndarray [shape=(3,)]
    """
    landmarks = head.neutral[head.landmark_vertices].astype(np.float64)
    lo, hi = landmarks.min(axis=0), landmarks.max(axis=0)
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    # Room for the forehead above the brows and a little air around the jaw.
    half = half * np.array([1.12, 1.0, 1.0])
    lower = centre - half
    upper = centre + half
    upper[1] += 0.22 * (hi[1] - lo[1])
    lower[1] -= 0.08 * (hi[1] - lo[1])
    mesh_lo, mesh_hi = head.neutral.min(axis=0), head.neutral.max(axis=0)
    return np.maximum(lower, mesh_lo), np.minimum(upper, mesh_hi)


@dataclass(frozen=True, eq=False)
class MotionBounds:
    """What bounds a head on screen, from its mesh alone.

    Attributes
    ----------
    movable : np.ndarray [shape=(M,), int], drawn vertices some shape moves
    reach : np.ndarray [shape=(J,)], the largest displacement each shape gives a drawn vertex
    outline : np.ndarray [shape=(H, 3), float32], the neutral's hull points
    """

    movable: np.ndarray
    reach: np.ndarray
    outline: np.ndarray


_BOUNDS: weakref.WeakKeyDictionary[BlendshapeMesh, MotionBounds] = weakref.WeakKeyDictionary()


def motion_bounds(mesh: BlendshapeMesh) -> MotionBounds:
    """The :class:`MotionBounds` of ``mesh``, computed once per mesh (renderers sharing it share
    them)."""
    cached = _BOUNDS.get(mesh)
    if cached is not None:
        return cached
    head = mesh.head
    drawn = np.zeros(head.n_vertices, dtype=bool)
    drawn[mesh.indices.ravel()] = True
    deltas = np.asarray(head.deltas, dtype=np.float32)
    movable = np.abs(deltas).max(axis=(0, 2)) > 0.0 if head.n_blendshapes else ~drawn
    reach = (
        np.linalg.norm(deltas[:, drawn], axis=2).max(axis=1)
        if head.n_blendshapes
        else np.zeros(0, np.float32)
    )
    bounds = MotionBounds(np.flatnonzero(movable & drawn), reach, _hull_points(head.neutral[drawn]))
    _BOUNDS[mesh] = bounds
    return bounds


def _hull_points(vertices: np.ndarray) -> np.ndarray:
    """The vertices (H, 3) float32 on the convex hull of ``vertices`` (N, 3): what can be outermost
    on screen from any view. All of them for a flat or tiny mesh, which has no 3-D hull."""
    v = np.asarray(vertices, dtype=np.float32)
    try:
        return np.ascontiguousarray(v[scipy.spatial.ConvexHull(v).vertices])
    except scipy.spatial.QhullError:
        return v


def head_region(
    camera: OrbitCamera,
    viewport: Region,
    bounds: MotionBounds,
    *,
    weights: np.ndarray | None,
    moved: np.ndarray | None,
) -> Region:
    """Pixels of ``viewport`` that a head drawn there by ``camera`` can cover.

    Parameters
    ----------
    camera : OrbitCamera, the one the head is drawn with
    viewport : Region, the head's part of the framebuffer
    bounds : MotionBounds of the head's mesh
    weights : np.ndarray [shape=(J,)] or None, the head's last weights (None: neutral)
    moved : np.ndarray [shape=(M, 3)] or None, the blended positions of ``bounds.movable`` (CPU
        path); None widens the outline by the reach of ``weights`` instead (GPU path)
    """
    x, y, width, height = viewport
    grow = float(np.abs(weights) @ bounds.reach) if moved is None and weights is not None else 0.0
    view, projection = camera.matrices(width / max(height, 1))
    to_clip = (projection @ view).astype(np.float32)
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    nearest = np.inf
    for points in (bounds.outline, moved):
        if points is None or len(points) == 0:
            continue
        # Only x, y and w of clip space: three matrix-vector products, not a full transform.
        clip_w = points @ to_clip[3, :3] + to_clip[3, 3]
        nearest = min(nearest, float(clip_w.min()))
        if nearest <= 1e-6:
            return viewport  # the head reaches the eye: no useful bound
        for axis in (0, 1):
            ndc = (points @ to_clip[axis, :3] + to_clip[axis, 3]) / clip_w
            lo[axis] = min(lo[axis], float(ndc.min()))
            hi[axis] = max(hi[axis], float(ndc.max()))
    nearest -= grow
    if not np.isfinite(nearest) or nearest <= 1e-6:
        return viewport
    # The growth seen at the nearest depth, and two pixels for rounding and the filter's taps.
    margin = grow * float(projection[1, 1]) * 0.5 * height / nearest + 2.0
    x0 = max(int(np.floor(x + (lo[0] + 1.0) * 0.5 * width - margin)), x)
    x1 = min(int(np.ceil(x + (hi[0] + 1.0) * 0.5 * width + margin)), x + width)
    y0 = max(int(np.floor(y + (lo[1] + 1.0) * 0.5 * height - margin)), y)
    y1 = min(int(np.ceil(y + (hi[1] + 1.0) * 0.5 * height + margin)), y + height)
    return (x0, y0, max(x1 - x0, 0), max(y1 - y0, 0))


def union(regions: Sequence[Region]) -> Region:
    """The smallest region holding every non-empty one of ``regions``."""
    boxes = [r for r in regions if r[2] > 0 and r[3] > 0]
    if not boxes:
        return (0, 0, 0, 0)
    x0 = min(r[0] for r in boxes)
    y0 = min(r[1] for r in boxes)
    x1 = max(r[0] + r[2] for r in boxes)
    y1 = max(r[1] + r[3] for r in boxes)
    return (x0, y0, x1 - x0, y1 - y0)
