"""A coarser copy of a head for drawing it small: Compare mode's heads, a third of the window
wide at a reduced scale.

On llvmpipe a head's draw costs per triangle, not per pixel, once the triangles are a few pixels
big: vertex work and binning on the main thread, triangle set-up in the raster threads. Side by
side, the default head's 34k triangles are mostly under two pixels each, so most of that work
draws nothing anyone could see.

The coarse copy is made by vertex clustering (Rossignac and Borrel, 1993): the drawn vertices are
binned on a grid of cells a few edges wide, and each cell's vertices are welded into one at their
mean; triangles that lose a corner go. Two rules make it safe for blendshapes:
- vertices are welded only within one material, so lips, eyes and teeth keep their edges;
- vertices are welded only if every shape moves them alike (within a share of the cell), so the
  lips, which lie together at rest and part under jawOpen, or the lids, are never welded shut.
A welded vertex moves as the mean of its cell does, exactly, since blendshapes are linear. Only
skin is welded; the small, detailed parts (eyes, lips, brows, teeth, the mouth) are kept whole.
Welded onto one of their own vertices instead, the cells showed as facets on the nose and a
zigzag along the chin.

Cells of 1.8 edges keep a little over half the default head's triangles and draw Compare mode's
three heads markedly faster; coarser cells show as facets on the skin (docs/measurements.md has
the counts and timings).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse

from lipsync_studio.core.head import Head

CELL_EDGES = 1.8
"""Grid cell side, in median edge lengths of the head's mesh."""
WELDED_KIND = "skin"
"""The material kind whose vertices are welded; all others are kept as they are."""
MOTION_TOLERANCE = 0.25
"""Vertices move alike when no shape at weight 1 displaces them more than this share of a cell
apart; one that moves otherwise than its cell's first vertex keeps a cell of its own."""


def coarse_head(head: Head, *, cell_edges: float = CELL_EDGES) -> Head:
    """``head`` with its vertices welded on a grid of ``cell_edges`` median edges.

    Returns
    -------
    Head whose every vertex is the mean of the ``head`` vertices welded into it, in the neutral
    and in every shape (blendshapes are linear, so it moves as their mean does), with fewer
    triangles; ``extras["coarse_cluster"]`` [shape=(N,)] gives the coarse vertex each source
    vertex went into (-1 for a vertex of no triangle).
    """
    v = np.asarray(head.neutral, dtype=np.float64)
    tris = np.asarray(head.triangles, dtype=np.int64)
    deltas = np.asarray(head.deltas, dtype=np.float32)
    n = head.n_vertices
    vertex_material = np.full(n, -1, dtype=np.int64)
    for corner in range(3):
        vertex_material[tris[:, corner]] = head.face_material
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    cell = cell_edges * float(np.median(np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)))
    if not np.isfinite(cell) or cell <= 0.0:
        return head
    key = np.c_[np.floor(v / cell).astype(np.int64), vertex_material]
    # Only skin is welded, and only away from other materials: eyes, lips, brows, teeth and the
    # mouth are few triangles and all detail.
    welded_kind = np.array([m.kind == WELDED_KIND for m in head.materials])[head.face_material]
    weldable = vertex_material >= 0
    for corner in range(3):
        np.logical_and.at(weldable, tris[:, corner], welded_kind)
    key[~weldable] = -1 - np.arange(n)[~weldable, None]
    cluster = np.unique(key, axis=0, return_inverse=True)[1].ravel()
    if head.n_blendshapes:
        # Each cell's first vertex stands for how the cell moves.
        order = np.argsort(cluster, kind="stable")
        first = np.empty(cluster.max() + 1, dtype=np.int64)
        first[cluster[order[::-1]]] = order[::-1]
        apart = np.abs(deltas - deltas[:, first[cluster]]).max(axis=(0, 2))
        alone = apart > MOTION_TOLERANCE * cell
        cluster = np.where(alone, cluster.max() + 1 + np.arange(n), cluster)
    # Vertices of no triangle go nowhere; the others are numbered cell by cell.
    used = vertex_material >= 0
    cluster = np.where(used, cluster, -1)
    labels, cluster[used] = np.unique(cluster[used], return_inverse=True)
    average = cluster_means(cluster, labels.size)
    t = cluster[tris]
    whole = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    t, material = t[whole], np.asarray(head.face_material)[whole]
    # Two triangles welded onto the same three corners are one.
    unique = np.sort(np.unique(np.sort(t, axis=1), axis=0, return_index=True)[1])
    t, material = t[unique], material[unique]
    neutral = average @ np.asarray(head.neutral, dtype=np.float64)
    # every shape's deltas averaged in one product: (N, J*3) -> (N', J*3)
    by_vertex = deltas.transpose(1, 0, 2).reshape(n, -1).astype(np.float64)
    coarse_deltas = (average @ by_vertex).reshape(labels.size, head.n_blendshapes, 3).transpose(1, 0, 2)
    return dataclasses.replace(
        head,
        name=f"{head.name} (coarse)",
        neutral=neutral.astype(np.float32),
        triangles=t.astype(np.int32),
        deltas=np.ascontiguousarray(coarse_deltas, dtype=np.float32),
        landmark_vertices=cluster[np.asarray(head.landmark_vertices)],
        face_material=material.astype(np.asarray(head.face_material).dtype),
        uv=None if head.uv is None else (average @ np.asarray(head.uv, dtype=np.float64)).astype(np.float32),
        extras={**head.extras, "coarse_cluster": cluster},
    )


def cluster_means(cluster: np.ndarray, clusters: int) -> scipy.sparse.csr_matrix:
    """(clusters, N) sparse matrix whose product with per-vertex values (N, ...) averages each
    cluster's; ``cluster`` [shape=(N,)] labels each vertex, -1 for none."""
    member = np.flatnonzero(cluster >= 0)
    counts = np.bincount(cluster[member], minlength=clusters).astype(np.float64)
    return scipy.sparse.csr_matrix(
        (1.0 / counts[cluster[member]], (cluster[member], member)), shape=(clusters, cluster.size)
    )
