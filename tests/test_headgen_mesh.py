"""The default head's mesh: closed and consistently wound, within its triangle budget, no thin
slivers behind the ears, a clean bottom edge to the bust, lips whose red ends on their borders
and a neck that stretches smoothly when the jaw moves."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads import load_head
from lipsync_studio.headgen.anatomy import lower_vermilion, upper_vermilion

MOUTH_Y = -3.2
"""Height (cm) of the default head's mouth slit."""


@pytest.fixture(scope="module")
def default() -> Head:
    return load_head()


def _edges(head: Head) -> np.ndarray:
    """Directed edges (3T, 2) of the head's triangles."""
    t = np.asarray(head.triangles, dtype=np.int64)
    return np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])


def test_the_surfaces_are_closed_and_consistently_wound(default: Head) -> None:
    n = default.n_vertices
    directed = _edges(default)
    key = directed[:, 0] * n + directed[:, 1]
    # an edge walked twice the same way is a flipped triangle or a non-manifold edge
    assert len(np.unique(key)) == len(key), "some edge is walked twice in the same direction"
    reverse = directed[:, 1] * n + directed[:, 0]
    open_edges = directed[~np.isin(key, reverse)]
    # the only open edges are the lip lining's far edge, inside the mouth; a crack or a
    # T-junction anywhere else would show here
    ends = default.neutral[np.unique(open_edges)]
    assert len(open_edges) > 0
    assert np.all(np.abs(ends[:, 0]) < 2.6), "open edges outside the mouth"
    assert np.all(np.abs(ends[:, 1] - MOUTH_Y) < 2.0), "open edges outside the mouth"
    assert np.all(ends[:, 2] > 6.0), "open edges outside the mouth"


def test_the_head_keeps_to_its_triangle_budget(default: Head) -> None:
    # the software rasteriser's frame time grows with the triangle count
    assert len(default.triangles) <= 36_000


def _aspect(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Longest edge over the height onto it, per triangle (1.15 for an equilateral one)."""
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    longest = np.max(
        [np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1), np.linalg.norm(a - c, axis=1)], 0
    )
    return longest**2 / (2.0 * area)


def test_no_thin_slivers_behind_the_ears(default: Head) -> None:
    v = default.neutral.astype(np.float64)
    t = np.asarray(default.triangles, dtype=np.int64)
    kinds = np.array([m.kind for m in default.materials])[default.face_material]
    centre = v[t].mean(axis=1)
    back = (centre[:, 2] < -3.0) & (centre[:, 1] > -8.0) & (kinds == "skin")
    aspect = _aspect(v, t[back])
    assert np.percentile(aspect, 90) < 3.5, f"90th percentile aspect {np.percentile(aspect, 90):.2f}"


def test_the_red_of_the_lips_ends_on_the_vermilion_borders(default: Head) -> None:
    # The edges between the lips' material and the skin's are the borders the head was designed
    # with, not a saw-tooth of whole triangles on either side of them (the previous head's upper
    # border strayed 0.17 cm from its curve). The corners, where the red tapers, are left out.
    kinds = np.array([m.kind for m in default.materials])[default.face_material]
    t = np.asarray(default.triangles, dtype=np.int64)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    kind = np.tile(kinds, 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, kind = edges[order], kind[order]
    pair = np.all(edges[1:] == edges[:-1], axis=1)
    lip_skin = (
        pair
        & (kind[1:] != kind[:-1])
        & np.isin(kind[1:], ["lips", "skin"])
        & np.isin(kind[:-1], ["lips", "skin"])
    )
    border = np.unique(edges[:-1][lip_skin])
    x, my = default.neutral[border, 0].astype(np.float64), default.neutral[border, 1] - MOUTH_Y
    inner = np.abs(x) < 2.2
    upper, lower = inner & (my > 0.0), inner & (my < 0.0)
    assert upper.sum() >= 20 and lower.sum() >= 20
    assert np.abs(my[upper] - upper_vermilion(x[upper])).max() < 0.03
    assert np.abs(-my[lower] - lower_vermilion(x[lower])).max() < 0.03


def test_the_bust_ends_on_a_clean_edge(default: Head) -> None:
    v = default.neutral.astype(np.float64)
    edges = _edges(default)
    bottom = np.abs(v[:, 1] - v[:, 1].min()) < 1e-3
    # the rim of the flat underside: its vertices with a neighbour up the side
    rim = np.unique(edges[bottom[edges[:, 0]] & ~bottom[edges[:, 1]], 0])
    assert rim.size > 50
    # a clean cut has them all on the underside's outline; a saw-tooth leaves some inside it
    hull = ConvexHull(v[bottom][:, [0, 2]])
    inside = -np.max(v[rim][:, [0, 2]] @ hull.equations[:, :2].T + hull.equations[:, 2], axis=1)
    assert inside.max() < 1e-3, (
        f"{(inside > 1e-3).sum()} rim vertices up to {inside.max():.2f} cm inside the edge"
    )


@pytest.mark.parametrize(("name", "most"), [("jawOpen", 1.2), ("jawForward", 0.5)])
def test_the_neck_stretches_smoothly_under_the_jaw(default: Head, name: str, most: float) -> None:
    """The largest change of the shape's displacement along a neck edge, per cm of edge: a
    crease in the jaw's weight shows as a sudden jump between neighbouring vertices."""
    v = default.neutral.astype(np.float64)
    d = default.deltas[default.blendshape_names.index(name)].astype(np.float64)
    edges = np.unique(np.sort(_edges(default), axis=1), axis=0)
    middle = 0.5 * (v[edges[:, 0]] + v[edges[:, 1]])
    neck = (middle[:, 1] < -7.5) & (middle[:, 1] > -13.0) & (middle[:, 2] > -1.0)
    a, b = edges[neck, 0], edges[neck, 1]
    strain = np.linalg.norm(d[a] - d[b], axis=1) / np.linalg.norm(v[a] - v[b], axis=1)
    assert neck.sum() > 200
    assert strain.max() < most, (
        f"{name}: strain {strain.max():.2f} at {middle[neck][np.argmax(strain)].round(1)}"
    )
