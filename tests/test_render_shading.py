"""The head shaders' two programs: every surface but the eyes, coloured by its material or by
its vertices' own albedo (a vertex attribute), and the eyes with their procedural iris; and the
normals they light with."""

from __future__ import annotations

import moderngl
import numpy as np
import pytest

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head, Material
from lipsync_studio.data.heads import load_head
from lipsync_studio.render import OffscreenRenderer
from lipsync_studio.render.mesh_buffers import BlendshapeMesh
from lipsync_studio.render.shading import mesh_shading

SMALL = RenderConfig(width=320, height=240, samples=4)


def _octahedron(kind: str, color: tuple[float, float, float]) -> Head:
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    faces = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], np.int32
    )
    return Head(
        name="octa",
        neutral=v,
        triangles=faces,
        blendshape_names=("pushOut",),
        deltas=np.zeros((1, 6, 3), np.float32),
        landmark_vertices=np.resize(np.arange(6), 68),
        face_material=np.zeros(8, np.int16),
        materials=(Material("one", kind, color),),
    )


@pytest.mark.parametrize("blend", ["cpu", "gpu"])
def test_per_vertex_and_material_albedo_give_the_same_picture(ctx: moderngl.Context, blend: str) -> None:
    # Skin is coloured by its vertices' albedo (the mean of their triangles' colours), a kind
    # the renderer does not know by its material's; both are shaded as skin. With one colour
    # on every triangle the two must agree, and show that colour.
    color = (0.15, 0.55, 0.25)
    images = []
    for kind in ("skin", "cap"):
        with OffscreenRenderer(_octahedron(kind, color), SMALL, ctx=ctx, blend=blend) as r:
            images.append(r.render([np.zeros(1)]).astype(int))
    skin, cap = images
    np.testing.assert_array_equal(skin, cap)
    centre = skin[100:140, 140:180].reshape(-1, 3).mean(axis=0)
    # green after lighting and the display transform, which pale it
    assert centre[1] > centre[0] + 40 and centre[1] > centre[2] + 40


def _luma(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Luma of ``image`` at pixel ``points`` (P, 2), x right and y down."""
    x, y = np.round(points).astype(int).T
    return image[y, x].astype(float) @ np.array([0.299, 0.587, 0.114])


@pytest.mark.parametrize("blend", ["cpu", "gpu"])
def test_default_head_eyes_show_pupil_iris_and_sclera(ctx: moderngl.Context, blend: str) -> None:
    # Zoomed on the left eye, where each vertex's (u, v) about the eye's axis says what it should
    # show (1 at the iris's edge): dark pupil at the centre, the iris around it, a light sclera
    # beside it. All three come from the eye program reading the per-vertex (u, v).
    head = load_head(None)
    with OffscreenRenderer(head, RenderConfig(width=400, height=400, samples=4), ctx=ctx, blend=blend) as r:
        shading = mesh_shading(r.renderer.mesh)
        assert shading.procedural_eyes
        kinds = np.array([m.kind for m in head.materials])[head.face_material]
        eye = np.unique(head.triangles[np.isin(kinds, ["sclera", "iris", "pupil"])])
        eye = eye[head.neutral[eye, 0] > 0.5 * (head.neutral[:, 0].min() + head.neutral[:, 0].max())]
        uv = shading.data[eye, :2]
        radius = np.linalg.norm(uv, axis=1)
        centre = head.neutral[eye[np.argmin(radius)]]
        r.camera.target = centre
        r.camera.zoom_by(8.0)
        image = r.render()

        def seen(mask: np.ndarray) -> np.ndarray:
            return r.camera.project(head.neutral[eye[mask]], (400, 400))

        pupil = _luma(image, seen(radius < 0.5 * shading.pupil_radius))
        iris = _luma(image, seen((radius > 0.55) & (radius < 0.7)))
        # the sclera beside the iris, not under the lids
        sclera = _luma(
            image, seen((radius > 1.3) & (radius < 1.6) & (np.abs(uv[:, 1]) < 0.3 * np.abs(uv[:, 0])))
        )
    assert pupil.size and iris.size and sclera.size
    assert np.median(pupil) < 0.6 * np.median(iris)
    assert np.median(iris) < 0.8 * np.median(sclera)
    assert np.median(sclera) > 120


def test_raw_normals_recomputed_where_shapes_move_equal_the_whole_sum(rng: np.random.Generator) -> None:
    # The renderer's normals add the triangles no shape moves once and recompute the rest; the
    # sums must be those of every triangle recomputed, to float32 rounding.
    head = load_head(None)
    mesh = BlendshapeMesh(head)
    for _ in range(3):
        w = rng.uniform(0.0, 1.0, head.n_blendshapes) * (rng.random(head.n_blendshapes) < 0.3)
        positions, raw = mesh.deform(w, unit=False)
        whole = mesh.normals(positions, unit=False)
        scale = np.linalg.norm(whole, axis=1, keepdims=True)
        assert np.all(np.abs(raw - whole) <= 1e-5 * scale + 1e-12)
