"""Mesh helpers the exporters share: moved vertices and retargeted blendshapes.

``vertex_normals`` is the one in :mod:`lipsync_studio.core.head`, importable from here beside the
other mesh helpers.
"""

from __future__ import annotations

import numpy as np

from lipsync_studio.core.head import Head, vertex_normals

__all__ = ["MOVED_TOLERANCE", "merged_deltas", "moved_vertices", "vertex_normals"]

MOVED_TOLERANCE = 1e-6
"""A vertex takes part in a blendshape when its delta is longer than this fraction of the
neutral's bounding-box diagonal (ICT-FaceKit's deltas carry ~1e-13 cm of float noise)."""


def moved_vertices(head: Head) -> list[np.ndarray]:
    """For each blendshape, the sorted vertex indices (int64) it moves beyond MOVED_TOLERANCE."""
    extent = np.ptp(head.neutral, axis=0)
    eps = MOVED_TOLERANCE * float(np.linalg.norm(extent))
    lengths = np.linalg.norm(head.deltas, axis=2)
    return [np.flatnonzero(lengths[j] > eps) for j in range(head.n_blendshapes)]


def merged_deltas(head: Head, channels: tuple[tuple[str, tuple[str, ...]], ...]) -> np.ndarray:
    """Blendshape deltas for retargeted channels: each the sum of its sources' deltas on ``head``.

    A channel driven by the mean of sources a and b (a name map's merge) moves the head as a
    and b together when both are at the same weight, which is what merging means. Sources the
    head lacks add nothing.

    Returns
    -------
    np.ndarray [shape=(K, N, 3), float32]
    """
    from lipsync_studio.io.export.name_map import arkit_name

    names = head.blendshape_names
    out = np.zeros((len(channels), head.n_vertices, 3), dtype=np.float32)
    for k, (_, sources) in enumerate(channels):
        for s in sources:
            if s in names:
                out[k] += head.deltas[names.index(s)]
                continue
            a = arkit_name(s)
            hits = [i for i, n in enumerate(names) if a is not None and arkit_name(n) == a]
            for i in hits:
                out[k] += head.deltas[i]
    return out
