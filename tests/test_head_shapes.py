"""The default head's blendshapes read: each is as large as ICT-FaceKit's, moves its own region,
and combinations of the mouth shapes keep lips and teeth from passing through each other."""

from __future__ import annotations

import numpy as np
import pytest

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads import load_head

LEGIBLE_SHARE = 0.7
"""Least size of each shape, as a share of ICT-FaceKit's same shape (both in inter-ocular units)."""

OWN_REGION_SHARE = 0.9
"""Least share of a shape's total vertex motion that lies in its own region."""


@pytest.fixture(scope="module")
def default() -> Head:
    return load_head()


def _iod(head: Head) -> float:
    lm = head.landmarks_3d()
    return float(np.linalg.norm(lm[36:42].mean(axis=0) - lm[42:48].mean(axis=0)))


def _peak(head: Head, name: str) -> float:
    """Largest vertex displacement of shape ``name`` at weight 1, in inter-ocular distances."""
    d = head.deltas[head.blendshape_names.index(name)]
    return float(np.linalg.norm(d, axis=1).max()) / _iod(head)


def test_every_shared_shape_is_at_least_most_of_ict_facekits(default: Head, ict_head: Head) -> None:
    shared = [n for n in default.blendshape_names if n in ict_head.blendshape_names]
    assert len(shared) >= 35
    ratios = {n: _peak(default, n) / _peak(ict_head, n) for n in shared}
    small = {n: round(r, 2) for n, r in ratios.items() if r < LEGIBLE_SHARE}
    assert not small, f"shapes smaller than {LEGIBLE_SHARE} of ICT-FaceKit's: {small}"
    # nor absurdly larger: a shape twice the standard rig's would halve the solved weights
    large = {n: round(r, 2) for n, r in ratios.items() if r > 2.0}
    assert not large, f"shapes over twice ICT-FaceKit's: {large}"


def _regions(head: Head) -> dict[str, np.ndarray]:
    """Vertex masks of the face's regions, placed by the head's own landmarks."""
    v = head.neutral
    lm = head.landmarks_3d()
    x, y = v[:, 0], v[:, 1]
    nose_base = lm[33, 1]
    eye_y = lm[36:48, 1].mean()
    brow_y = lm[17:27, 1].mean()
    eye_l, eye_r = lm[42:48].mean(axis=0), lm[36:42].mean(axis=0)
    iod = _iod(head)
    near = 0.45 * iod
    return {
        "lower_face": y < nose_base + 0.1 * iod,
        "mid_face": (y > lm[51, 1]) & (y < brow_y),
        "upper_face": y > eye_y - 0.1 * iod,
        "below_eyes": y < eye_y - 0.1 * iod,
        "eye_L": np.linalg.norm(v[:, :2] - eye_l[:2], axis=1) < near,
        "eye_R": np.linalg.norm(v[:, :2] - eye_r[:2], axis=1) < near,
        "left": x > -0.02 * iod,
        "right": x < 0.02 * iod,
    }


def _region_of(name: str) -> tuple[str, ...]:
    side = ("left",) if name.endswith("_L") else ("right",) if name.endswith("_R") else ()
    if name.startswith("eyeBlink"):
        return (f"eye_{name[-1]}",)
    if name.startswith("brow"):
        return ("upper_face", *side)
    if name.startswith(("cheekSquint", "noseSneer")):
        return ("mid_face", *side)
    if name == "cheekPuff" or name.startswith("mouthSmile"):
        # a puff fills the cheeks, a smile raises them as well as the corners
        return ("below_eyes", *side)
    return ("lower_face", *side)


def test_each_shape_moves_its_own_region(default: Head) -> None:
    regions = _regions(default)
    strays = {}
    for j, name in enumerate(default.blendshape_names):
        motion = np.linalg.norm(default.deltas[j], axis=1)
        inside = np.logical_and.reduce([regions[r] for r in _region_of(name)])
        share = float(motion[inside].sum() / motion.sum())
        if share < OWN_REGION_SHARE:
            strays[name] = round(share, 3)
    assert not strays, f"shapes moving much outside their region (share inside): {strays}"


def _kinds(head: Head) -> np.ndarray:
    return np.array([m.kind for m in head.materials])[head.face_material]


def _slit_pairs(head: Head) -> tuple[np.ndarray, np.ndarray]:
    """(upper, lower): the two lips' vertices that coincide on the closed mouth's slit."""
    lips = np.unique(head.triangles[_kinds(head) == "lips"])
    v = head.neutral[lips]
    order = np.lexsort(v.T[::-1])
    same = np.all(np.abs(np.diff(v[order], axis=0)) < 1e-6, axis=1)
    a, b = lips[order[:-1][same]], lips[order[1:][same]]
    # which of each pair is on the upper lip: the one whose neighbours lie higher
    tris = head.triangles

    def mean_neighbour_y(k: int) -> float:
        return float(head.neutral[tris[np.any(tris == k, axis=1)].ravel(), 1].mean())

    upper_first = np.array([mean_neighbour_y(i) > mean_neighbour_y(j) for i, j in zip(a, b, strict=True)])
    return np.where(upper_first, a, b), np.where(upper_first, b, a)


def _combinations(names: tuple[str, ...], rng: np.random.Generator) -> list[np.ndarray]:
    """jawOpen with mouthClose (never more than the jaw is open, as on an ARKit rig), funnel,
    pucker, smile and stretch, at the corners of their ranges and at random weights."""
    index = {n: i for i, n in enumerate(names)}
    partners = (
        "mouthFunnel",
        "mouthPucker",
        "mouthSmile_L",
        "mouthSmile_R",
        "mouthStretch_L",
        "mouthStretch_R",
        "mouthRollLower",
        "mouthRollUpper",
        "mouthPress_L",
        "mouthPress_R",
    )
    out = []
    for jaw in (0.0, 0.3, 1.0):
        for close in (0.0, 0.5, 1.0):
            for partner in (None, *partners):
                w = np.zeros(len(names))
                w[index["jawOpen"]] = jaw
                w[index["mouthClose"]] = close * jaw
                if partner:
                    w[index[partner]] = 1.0
                out.append(w)
    for _ in range(60):
        w = np.zeros(len(names))
        w[index["jawOpen"]] = rng.uniform(0.0, 1.0)
        w[index["mouthClose"]] = rng.uniform(0.0, 1.0) * w[index["jawOpen"]]
        for n in rng.choice(partners, size=3, replace=False):
            w[index[n]] = rng.uniform(0.0, 1.0)
        out.append(w)
    return out


def test_lips_and_teeth_never_pass_through_each_other(default: Head, rng: np.random.Generator) -> None:
    kinds = _kinds(default)
    upper, lower = _slit_pairs(default)
    assert upper.size >= 20, "the two lips should meet along the slit"
    teeth = np.unique(default.triangles[kinds == "teeth"])
    lips = np.unique(default.triangles[kinds == "lips"])
    # the lips' outer and front inner surface: everything of theirs in front of the teeth at rest
    front = lips[default.neutral[lips, 2] > default.neutral[teeth, 2].max() + 0.1]
    cell = 0.2
    failures = []
    for w in _combinations(default.blendshape_names, rng):
        p = default.deform(w)
        # the upper lip's edge stays above the lower lip's, all along the slit
        overlap = p[lower, 1] - p[upper, 1]
        if overlap.max() > 0.02:
            failures.append(f"lips cross by {overlap.max():.3f} cm at {_describe(default, w)}")
            continue
        # and every lip vertex over the teeth (seen from the front) stays in front of them
        keys = np.floor(p[teeth, :2] / cell).astype(np.int64)
        teeth_front: dict[tuple[int, int], float] = {}
        for (kx, ky), z in zip(map(tuple, keys), p[teeth, 2], strict=True):
            teeth_front[(kx, ky)] = max(teeth_front.get((kx, ky), -np.inf), float(z))
        lip_keys = np.floor(p[front, :2] / cell).astype(np.int64)
        depth = [
            p[k, 2] - teeth_front[tuple(c)]
            for k, c in zip(front, lip_keys, strict=True)
            if tuple(c) in teeth_front
        ]
        if depth and min(depth) < 0.0:
            failures.append(f"a lip goes {-min(depth):.3f} cm into the teeth at {_describe(default, w)}")
    assert not failures, f"{len(failures)} combinations interpenetrate, e.g. " + "; ".join(failures[:3])


def _describe(head: Head, w: np.ndarray) -> str:
    return ", ".join(f"{n}={w[i]:.2f}" for i, n in enumerate(head.blendshape_names) if w[i] > 0) or "rest"


def test_the_bust_keeps_to_its_budget(default: Head) -> None:
    assert 10_000 <= default.n_vertices <= 40_000
    v = default.neutral
    lm = default.landmarks_3d()
    # head, neck and shoulders: the bust's shoulders stand well out past the face
    face_width = lm[16, 0] - lm[0, 0]
    assert v[:, 0].max() - v[:, 0].min() > 1.5 * face_width
    assert v[:, 1].min() < lm[8, 1] - face_width


def _parts(head: Head) -> list[np.ndarray]:
    """Vertex sets of the mesh's connected pieces."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    t = np.asarray(head.triangles, dtype=np.int64)
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]]])
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(head.n_vertices,) * 2)
    _, label = connected_components(graph, directed=False)
    return [np.flatnonzero(label == k) for k in np.unique(label)]


def test_the_face_follows_anthropometric_proportions(default: Head) -> None:
    v = default.neutral
    lm = default.landmarks_3d()
    names = np.array([m.name for m in default.materials])[default.face_material]
    hair = np.unique(default.triangles[names == "hair"])
    hair = hair[(np.abs(v[hair, 0]) < 0.6) & (v[hair, 2] > 0.0)]
    assert hair.size, "the head should have a hair cap over the forehead"
    hairline, brows, nose_base, chin = v[hair, 1].min(), lm[17:27, 1].mean(), lm[33, 1], lm[8, 1]
    thirds = np.array([hairline - brows, brows - nose_base, nose_base - chin])
    assert np.all(np.abs(thirds / thirds.mean() - 1.0) < 0.15), f"facial thirds (cm): {thirds.round(2)}"
    # the eyes are about an eye's width apart
    eye_width = lm[45, 0] - lm[42, 0]
    between = lm[42, 0] - lm[39, 0]
    assert 0.9 < between / eye_width < 1.35, f"eyes {between:.2f} cm apart, {eye_width:.2f} cm wide"
    # the mouth is about as wide as the inner edges of the irises are apart
    kinds = np.array([m.kind for m in default.materials])[default.face_material]
    iris = np.unique(default.triangles[kinds == "iris"])
    inner_edges = v[iris[v[iris, 0] > 0], 0].min() - v[iris[v[iris, 0] < 0], 0].max()
    mouth = lm[54, 0] - lm[48, 0]
    assert abs(mouth / inner_edges - 1.0) < 0.12, (
        f"mouth {mouth:.2f} cm, irises' inner edges {inner_edges:.2f}"
    )
    # the ears run from about the brows' height down to about the nose base's
    ears = [p for p in _parts(default) if abs(v[p, 0].mean()) > 0.9 * np.abs(lm[[0, 16], 0]).max()]
    assert len(ears) == 2, "two ears, each its own piece"
    for ear in ears:
        top, bottom = v[ear, 1].max(), v[ear, 1].min()
        assert lm[36:48, 1].mean() < top < brows + 0.8, f"ear top at {top:.2f} cm"
        assert nose_base - 0.8 < bottom < nose_base + 0.8, f"ear bottom at {bottom:.2f} cm"
        assert top - bottom > 0.75 * (brows - nose_base)
