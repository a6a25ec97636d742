"""The renderer's speed paths on a headless EGL context, with the ICT-FaceKit head: the edge
filter, the copied background, the head region, raw normals, the lash cards left out, and the
render bench."""

from __future__ import annotations

import moderngl
import numpy as np
import pytest

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.render import HeadRenderer, OffscreenRenderer, weights_for
from lipsync_studio.render.mesh_buffers import BlendshapeMesh


def _filtered(
    ctx: moderngl.Context, picture: np.ndarray, region: tuple[int, int, int, int] | None = None
) -> np.ndarray:
    """Run the edge filter on an (H, W, 3) uint8 picture (bottom row first, as GL stores it)."""
    from lipsync_studio.render.edge_filter import EdgeFilter

    height, width = picture.shape[:2]
    rgba = np.concatenate([picture, np.full((height, width, 1), 255, np.uint8)], axis=2)
    source = ctx.framebuffer([ctx.texture((width, height), 4, rgba.tobytes())])
    target = ctx.framebuffer([ctx.texture((width, height), 4)])
    edge_filter = EdgeFilter(ctx)
    edge_filter.apply(source, target, region=region)
    out = np.frombuffer(target.read(components=3), np.uint8).reshape(height, width, 3).copy()
    edge_filter.release()
    for fbo in (source, target):
        fbo.color_attachments[0].release()
        fbo.release()
    return out


def test_edge_filter_softens_a_step_and_leaves_flat_regions_alone(ctx: moderngl.Context) -> None:
    picture = np.full((40, 60, 3), 30, np.uint8)
    picture[:, 30:] = 220  # a hard vertical edge between columns 29 and 30
    out = _filtered(ctx, picture)
    inner = slice(1, -1)  # the outermost rows are copied as they are
    # Both sides of the edge move towards each other, by at most half the step.
    assert (out[inner, 29] > 60).all() and (out[inner, 29] < 126).all()
    assert (out[inner, 30] < 190).all() and (out[inner, 30] > 124).all()
    # Two pixels away nothing changes; flat pictures pass through untouched.
    np.testing.assert_array_equal(out[:, :28], picture[:, :28])
    np.testing.assert_array_equal(out[:, 32:], picture[:, 32:])
    np.testing.assert_array_equal(out[[0, -1]], picture[[0, -1]])
    flat = np.full((20, 20, 3), 128, np.uint8)
    np.testing.assert_array_equal(_filtered(ctx, flat), flat)
    # A faint gradient (the background) is below the edge threshold.
    ramp = np.repeat(np.linspace(40, 60, 50).astype(np.uint8)[None, :, None], 20, 0).repeat(3, 2)
    np.testing.assert_array_equal(_filtered(ctx, ramp), ramp)


def test_edge_filter_touches_only_its_region(ctx: moderngl.Context) -> None:
    picture = np.full((40, 60, 3), 30, np.uint8)
    picture[:, 30:] = 220
    region = (0, 0, 60, 20)  # bottom half only (GL rows 0..19)
    out = _filtered(ctx, picture, region)
    np.testing.assert_array_equal(out[20:], picture[20:])
    assert (out[1:19, 29] > 60).all()


def test_edge_filter_in_place_writes_only_its_region_up_to_the_border(ctx: moderngl.Context) -> None:
    # Compare mode's canvas: one head's part is filtered into a target that holds the others.
    from lipsync_studio.render.edge_filter import EdgeFilter

    height, width = 40, 60
    picture = np.full((height, width, 4), 30, np.uint8)
    picture[:, 30:, :3] = 220
    held = np.full((height, width, 4), 77, np.uint8)
    source = ctx.framebuffer([ctx.texture((width, height), 4, picture.tobytes())])
    target = ctx.framebuffer([ctx.texture((width, height), 4, held.tobytes())])
    edge_filter = EdgeFilter(ctx)
    edge_filter.apply(source, target, region=(20, 0, 20, 20), copy_rest=False)
    out = np.frombuffer(target.read(components=3), np.uint8).reshape(height, width, 3).copy()
    edge_filter.release()
    for fbo in (source, target):
        fbo.color_attachments[0].release()
        fbo.release()
    # Outside the region the target keeps what it held; inside, the picture with its step
    # softened, on the picture's bottom row too (the neighbours past the border repeat it).
    outside = np.ones((height, width), bool)
    outside[:20, 20:40] = False
    assert (out[outside] == 77).all()
    np.testing.assert_array_equal(out[:20, 20:28], picture[:20, 20:28, :3])
    assert (out[:20, 29] > 60).all() and (out[:20, 29] < 126).all()
    assert (out[:20, 30] < 190).all() and (out[:20, 30] > 124).all()


def test_edge_filtered_frame_is_close_to_msaa(ctx: moderngl.Context, ict_head: Head) -> None:
    w = weights_for(ict_head, {"jawOpen": 0.6, "mouthSmile_L": 0.4, "mouthSmile_R": 0.4})
    config = RenderConfig(width=400, height=300, samples=0)
    with OffscreenRenderer(ict_head, RenderConfig(width=400, height=300, samples=4), ctx=ctx) as r:
        msaa = r.render([w]).astype(int)
    with OffscreenRenderer(ict_head, config, ctx=ctx, edge_filter=False) as r:
        raw = r.render([w]).astype(int)
    with OffscreenRenderer(ict_head, config, ctx=ctx) as r:
        filtered = r.render([w]).astype(int)
    edges = np.abs(raw - msaa).max(axis=2) > 24
    assert edges.mean() > 0.002, "a single-sample frame should alias somewhere"
    raw_error = np.abs(raw - msaa)[edges].mean()
    filtered_error = np.abs(filtered - msaa)[edges].mean()
    assert filtered_error < 0.8 * raw_error, (raw_error, filtered_error)
    assert np.abs(filtered - msaa).mean() < 2.0


def test_copied_background_equals_the_drawn_gradient(ctx: moderngl.Context, ict_head: Head) -> None:
    # A viewport covering the framebuffer takes the copy; one row short of it, the shader.
    renderer = HeadRenderer(ctx, ict_head)
    pictures = []
    for size, viewport in (((160, 120), None), ((160, 121), (0, 1, 160, 120))):
        color = ctx.texture(size, 4)
        fbo = ctx.framebuffer([color], ctx.depth_renderbuffer(size))
        renderer.draw(fbo, [weights_for(ict_head, {"jawOpen": 0.5})], viewport=viewport)
        image = np.frombuffer(fbo.read(components=3), np.uint8).reshape(size[1], size[0], 3)
        pictures.append(image[-120:].astype(int))
        depth = fbo.depth_attachment
        fbo.release()
        color.release()
        if depth is not None:
            depth.release()
    renderer.release()
    copied, drawn = pictures
    # The same gradient and head; rasterising one row up may round a level differently.
    assert np.abs(copied - drawn).max() <= 1
    assert np.abs(copied - drawn).mean() < 0.05


def test_head_region_holds_every_pixel_the_head_covers(ctx: moderngl.Context, ict_head: Head) -> None:
    config = RenderConfig(width=320, height=240, samples=0)
    opened = weights_for(ict_head, {"jawOpen": 1.0})
    for view in ("front", "profile"):
        with OffscreenRenderer(ict_head, config, ctx=ctx, edge_filter=False) as r:
            r.camera.set_preset(view)
            image = r.render([opened])
            x, y, width, height = r.renderer.drawn_region
            r.renderer.n_heads = 1
            r.renderer.mesh.ranges = []  # background only
            background = r.render([opened])
        covered = np.abs(image.astype(int) - background.astype(int)).max(axis=2) > 0
        rows, cols = np.nonzero(covered[::-1])  # GL rows: bottom first
        assert rows.size > 0.2 * covered.size
        assert cols.min() >= x and cols.max() < x + width
        assert rows.min() >= y and rows.max() < y + height
        # Not the whole frame, or the edge filter would gain nothing from it. (It is not tight:
        # the box also holds the neck below the frame, wider than the face.)
        assert width < 0.9 * config.width


def test_raw_normals_point_the_same_way_as_unit_ones(ict_head: Head, rng: np.random.Generator) -> None:
    mesh = BlendshapeMesh(ict_head)
    w = rng.uniform(0.0, 1.0, ict_head.n_blendshapes) * (rng.random(ict_head.n_blendshapes) < 0.2)
    _, unit = mesh.deform(w)
    _, raw = mesh.deform(w, unit=False)
    length = np.linalg.norm(raw, axis=1)
    used = length > 0
    np.testing.assert_allclose(raw[used] / length[used, None], unit[used], atol=1e-5)


def test_lash_cards_are_not_drawn(ict_head: Head) -> None:
    """Made for an alpha texture, drawn solid they were thick bands around the eyes."""
    mesh = BlendshapeMesh(ict_head)
    lashes = [i for i, m in enumerate(ict_head.materials) if m.kind == "lashes"]
    assert lashes, "the test head has lash cards"
    assert all(r.material not in lashes for r in mesh.ranges)
    drawn = int(sum(r.count for r in mesh.ranges)) // 3
    face_material = np.asarray(ict_head.face_material)
    assert drawn == int(np.sum(~np.isin(face_material, lashes) & (face_material >= 0)))


def test_render_bench_reports_its_frames(ict_head: Head) -> None:
    from lipsync_studio.bench.render import render_bench

    figures = render_bench(ict_head, size=(96, 64), frames=6, warmup=1)
    assert figures["n_triangles"] == ict_head.triangles.shape[0] and figures["frames"] == 6
    mean_ms, median_ms = float(figures["ms_per_frame"]), float(figures["median_ms_per_frame"])
    assert figures["render_fps"] == pytest.approx(1000.0 / mean_ms)
    assert figures["render_fps_median"] == pytest.approx(1000.0 / median_ms)
    # Six frames' median lies within their spread, which their mean bounds from above by 6x.
    assert 0.0 < median_ms < 6.0 * mean_ms
    assert figures["edge_filter"] == 1 and figures["read_back"] == 1
