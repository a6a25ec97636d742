"""The coarse copy of a head that Compare mode draws (render/level_of_detail.py)."""

from __future__ import annotations

import moderngl
import numpy as np
import pytest

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.data.heads import load_head
from lipsync_studio.render.context import OffscreenTarget
from lipsync_studio.render.level_of_detail import WELDED_KIND, coarse_head
from lipsync_studio.render.mesh_buffers import BlendshapeMesh
from lipsync_studio.render.offscreen import weights_for
from lipsync_studio.render.renderer import HeadRenderer, prepare_mesh

SLOT = (216, 240)
"""One head's part of Compare mode's canvas in the default window, in pixels."""


@pytest.fixture(scope="module")
def heads() -> tuple[Head, Head]:
    head = load_head(None)
    return head, coarse_head(head)


def test_each_coarse_vertex_is_the_mean_of_its_cell(heads: tuple[Head, Head]) -> None:
    head, coarse = heads
    assert coarse.triangles.shape[0] <= 0.65 * head.triangles.shape[0]
    cluster = np.asarray(coarse.extras["coarse_cluster"])
    assert cluster.shape == (head.n_vertices,) and cluster.max() == coarse.n_vertices - 1
    for k in (0, coarse.n_vertices // 2, coarse.n_vertices - 1):
        members = np.flatnonzero(cluster == k)
        np.testing.assert_allclose(coarse.neutral[k], head.neutral[members].mean(axis=0), atol=1e-5)
        np.testing.assert_allclose(coarse.deltas[:, k], head.deltas[:, members].mean(axis=1), atol=1e-5)
    assert coarse.blendshape_names == head.blendshape_names
    # Only skin is welded: every other material keeps every triangle.
    for m, material in enumerate(head.materials):
        if material.kind != WELDED_KIND:
            assert (coarse.face_material == m).sum() == (head.face_material == m).sum(), material.name


def test_no_shape_moves_the_coarse_landmarks_otherwise(heads: tuple[Head, Head]) -> None:
    head, coarse = heads
    # Lips and lids lie together at rest and part under their shapes: welded across, a mouth
    # would stay shut. Each landmark sits on a vertex welded only to vertices that move alike.
    scale = np.linalg.norm(head.landmarks_3d()[45] - head.landmarks_3d()[36])
    for j, name in enumerate(head.blendshape_names):
        w = np.zeros(head.n_blendshapes, np.float32)
        w[j] = 1.0
        moved = head.deform(w)[head.landmark_vertices] - head.landmarks_3d()
        coarse_moved = coarse.deform(w)[coarse.landmark_vertices] - coarse.landmarks_3d()
        assert np.abs(moved - coarse_moved).max() < 0.02 * scale, name


def _picture(ctx: moderngl.Context, mesh: BlendshapeMesh, weights: np.ndarray) -> np.ndarray:
    """(240, 216, 3) ints: ``mesh`` drawn at the size of one head in Compare mode's canvas."""
    target = OffscreenTarget(ctx, SLOT, samples=0)
    renderer = HeadRenderer(ctx, mesh.head, config=RenderConfig(samples=0), mesh=mesh)
    try:
        renderer.draw(target.framebuffer, [weights])
        return target.read(renderer.drawn_region).astype(int)
    finally:
        renderer.release()
        target.release()


@pytest.mark.parametrize(
    "pose", [{}, {"jawOpen": 0.7}, {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0}, {"eyeBlink_L": 1.0}]
)
def test_drawn_as_small_as_in_compare_mode_it_looks_the_same(
    ctx: moderngl.Context, heads: tuple[Head, Head], pose: dict[str, float]
) -> None:
    head = heads[0]
    whole = prepare_mesh(head)
    w = weights_for(head, pose)
    coarse = prepare_mesh(heads[1])
    difference = np.abs(_picture(ctx, whole, w) - _picture(ctx, coarse, w)).max(axis=2)
    # The features (brows, eyes, nose, mouth): the box of their landmarks on screen.
    camera = HeadRenderer(ctx, head, config=RenderConfig(samples=0), mesh=whole).camera
    corners = camera.project(head.deform(w)[head.landmark_vertices[17:]], SLOT)
    (x0, y0), (x1, y1) = np.floor(corners.min(axis=0)).astype(int), np.ceil(corners.max(axis=0)).astype(int)
    features = difference[y0:y1, x0:x1]
    # Shading differs a little over the skin, and the outline by a pixel in places, where
    # the cells' means round the chin and cheeks in (measured mean 1.21-1.29 levels); among
    # the features 1.81-1.88 levels, and 0.25-0.42 % of their pixels by more than 24. A
    # welded mouth or lid, or a lost eye (about 150 pixels, over 1 % of the box), differs by
    # tens of levels there.
    assert difference.mean() < 1.75
    assert features.mean() < 2.5
    assert (features > 24).mean() < 0.008
