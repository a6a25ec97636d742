"""Renderer tests on a headless EGL context, with the ICT-FaceKit head from LIPSYNC_DATA: mesh
normals, the camera, what is drawn, and the contact sheet, stills, video and command built on it."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import moderngl
import numpy as np
import pytest
import soundfile

from lipsync_studio.bench.contact_sheet import contact_sheet
from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head, Material
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ParameterError
from lipsync_studio.render import (
    HeadRenderer,
    OffscreenRenderer,
    OrbitCamera,
    create_offscreen_context,
    weights_for,
)
from lipsync_studio.render.labels import label_image
from lipsync_studio.render.mesh_buffers import BlendshapeMesh
from lipsync_studio.render.video import write_stills, write_video

SMALL = RenderConfig(width=320, height=240, samples=4)


def _changed(a: np.ndarray, b: np.ndarray, threshold: int = 24) -> np.ndarray:
    return np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=2) > threshold


def _sine_wav(path: Path, seconds: float) -> Path:
    t = np.arange(int(16000 * seconds)) / 16000.0
    soundfile.write(path, (0.2 * np.sin(2 * np.pi * 220.0 * t)).astype(np.float32), 16000)
    return path


# --- mesh and normals -------------------------------------------------------------------------


def test_normals_stay_unit_length_under_random_weights(ict_head: Head, rng: np.random.Generator) -> None:
    mesh = BlendshapeMesh(ict_head)
    for _ in range(3):
        w = rng.uniform(0.0, 1.0, ict_head.n_blendshapes) * (rng.random(ict_head.n_blendshapes) < 0.3)
        positions, normals = mesh.deform(w)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)
        np.testing.assert_allclose(positions, ict_head.deform(w), atol=1e-4)


def test_normals_follow_the_deformation(ict_head: Head) -> None:
    mesh = BlendshapeMesh(ict_head)
    w = weights_for(ict_head, {"jawOpen": 1.0})
    _, neutral_normals = mesh.deform(np.zeros(ict_head.n_blendshapes))
    _, open_normals = mesh.deform(w)
    delta = np.linalg.norm(ict_head.deltas[ict_head.blendshape_names.index("jawOpen")], axis=1)
    moved = delta > 0.5
    # A vertex keeps its normal only if no triangle around it moved.
    touched = np.zeros(ict_head.n_vertices, bool)
    touched[ict_head.triangles[(delta[ict_head.triangles] > 0).any(axis=1)].ravel()] = True
    still = ~touched
    turned = np.einsum("ij,ij->i", neutral_normals, open_normals)
    assert np.median(turned[moved]) < 0.999
    np.testing.assert_allclose(turned[still], 1.0, atol=1e-5)


def test_dense_and_sparse_blending_agree(ict_head: Head, rng: np.random.Generator) -> None:
    mesh = BlendshapeMesh(ict_head)
    few = np.zeros(ict_head.n_blendshapes)
    few[rng.choice(ict_head.n_blendshapes, 4, replace=False)] = rng.uniform(0.2, 1.0, 4)
    many = rng.uniform(0.0, 1.0, ict_head.n_blendshapes)
    for w in (few, many):
        np.testing.assert_allclose(mesh.blend(w), ict_head.deform(w), atol=1e-4)


# --- camera ------------------------------------------------------------------------------------


def test_camera_frames_the_face_and_resets() -> None:
    camera = OrbitCamera.framing(np.array([-8.0, -10.0, 0.0]), np.array([8.0, 10.0, 12.0]))
    corners = np.array([[x, y, 12.0] for x in (-8.0, 8.0) for y in (-10.0, 10.0)])
    px = camera.project(corners, (800, 600))
    assert px[:, 0].min() > 0 and px[:, 0].max() < 800
    assert px[:, 1].min() > 0 and px[:, 1].max() < 600
    # the box fills most of the height
    assert px[:, 1].max() - px[:, 1].min() > 0.8 * 600
    centre = camera.project(camera.target[None], (800, 600))[0]
    np.testing.assert_allclose(centre, (400, 300), atol=1e-6)
    camera.orbit(40.0, 200.0)
    camera.pan(0.1, -0.2)
    camera.zoom_by(2.0)
    assert camera.pitch == 85.0
    camera.reset()
    assert (camera.yaw, camera.pitch, camera.zoom) == (0.0, 0.0, 1.0)
    np.testing.assert_allclose(camera.project(camera.target[None], (800, 600))[0], (400, 300))


def test_camera_presets_turn_the_head() -> None:
    camera = OrbitCamera.framing(np.array([-8.0, -10.0, 0.0]), np.array([8.0, 10.0, 12.0]))
    nose = np.array([[0.0, 0.0, 12.0]])
    front = camera.project(nose, (600, 600))[0]
    camera.set_preset("profile")
    profile = camera.project(nose, (600, 600))[0]
    # seen from the head's left (+x), the nose points to the left of the picture
    assert abs(front[0] - 300) < 1e-6 and profile[0] < 300 - 100
    with pytest.raises(ParameterError, match="unknown view"):
        camera.set_preset("top")


# --- drawing -----------------------------------------------------------------------------------


def test_neutral_and_jaw_open_differ_only_around_the_mouth(ctx: moderngl.Context, ict_head: Head) -> None:
    size = (SMALL.width, SMALL.height)
    opened_weights = weights_for(ict_head, {"jawOpen": 1.0})
    # The lower face: jaw contour (ear to ear), nose base and lips, before and after opening.
    lower = np.r_[0:17, 31:36, 48:68]
    with OffscreenRenderer(ict_head, SMALL, ctx=ctx) as r:
        neutral = r.render([weights_for(ict_head, {})])
        opened = r.render([opened_weights])
        box_px = r.camera.project(
            np.r_[ict_head.landmarks_3d()[lower], ict_head.landmarks_3d(opened_weights)[lower]], size
        )
        eyes_px = r.camera.project(ict_head.landmarks_3d()[36:48], size)
        brows_px = r.camera.project(ict_head.landmarks_3d()[17:27], size)
    changed = _changed(neutral, opened)
    assert changed.sum() > 0.01 * changed.size, "jawOpen should visibly change the picture"
    x0, y0 = box_px.min(axis=0) - 4
    x1, y1 = box_px.max(axis=0) + 4
    ys, xs = np.nonzero(changed)
    outside = (xs < x0) | (xs > x1) | (ys < y0) | (ys > y1)
    assert outside.mean() < 0.05, f"{outside.sum()} of {changed.sum()} changed pixels off the mouth"
    # ICT's jawOpen nudges the skull sides by up to 1 mm: a few silhouette pixels, no more.
    assert (ys < eyes_px[:, 1].max()).mean() < 0.03, "the eyes and above barely change"
    assert (ys < brows_px[:, 1].min()).sum() < 10, "nothing of note above the brows moves"


def test_same_weights_give_the_same_image(
    ctx: moderngl.Context, ict_head: Head, rng: np.random.Generator
) -> None:
    w = rng.uniform(0.0, 0.6, ict_head.n_blendshapes)
    with OffscreenRenderer(ict_head, SMALL, ctx=ctx) as r:
        first = r.render([w])
        r.render([rng.uniform(0.0, 1.0, ict_head.n_blendshapes)])
        again = r.render([w.copy()])
    np.testing.assert_array_equal(first, again)


def test_background_gradient_and_head_in_frame(ctx: moderngl.Context, ict_head: Head) -> None:
    with OffscreenRenderer(ict_head, SMALL, ctx=ctx) as r:
        image = r.render().astype(int)
    top, bottom = image[2, 2].sum(), image[-3, 2].sum()
    assert top > bottom + 20, "the background brightens towards the top"
    background = np.abs(image - image[:, :1]).max(axis=2) < 10
    head_fraction = 1.0 - background.mean()
    assert head_fraction > 0.35, f"the face should fill the view, covers {head_fraction:.0%}"


def test_gpu_blend_matches_cpu_blend(ctx: moderngl.Context, ict_head: Head) -> None:
    w = weights_for(ict_head, {"jawOpen": 0.7, "mouthSmile_L": 0.5, "mouthSmile_R": 0.5})
    with OffscreenRenderer(ict_head, SMALL, ctx=ctx, blend="cpu") as r:
        cpu = r.render([w])
    with OffscreenRenderer(ict_head, SMALL, ctx=ctx, blend="gpu") as r:
        gpu = r.render([w])
    # Positions agree exactly; the GPU path blends normal offsets, an approximation.
    assert np.abs(cpu.astype(int) - gpu.astype(int)).mean() < 2.0
    assert _changed(cpu, gpu, 40).mean() < 0.01


def test_three_heads_side_by_side(ctx: moderngl.Context, ict_head: Head) -> None:
    config = RenderConfig(width=480, height=200, samples=4)
    neutral = weights_for(ict_head, {})
    opened = weights_for(ict_head, {"jawOpen": 1.0})
    with OffscreenRenderer(ict_head, config, heads=3, ctx=ctx) as r:
        image = r.render([neutral, opened, neutral])
    left, middle, right = image[:, :160], image[:, 160:320], image[:, 320:]
    # Identical weights in same-sized viewports: the same picture, apart from the vignette,
    # which spans the whole frame.
    assert np.abs(left.astype(int) - right[:, ::-1][:, ::-1].astype(int)).mean() < 3.0
    assert _changed(left, middle).mean() > 0.01
    for third in (left, middle, right):
        assert (np.abs(third.astype(int) - third[:, :1].astype(int)).max(axis=2) > 10).mean() > 0.3


def test_heads_redrawn_one_at_a_time_give_the_picture_drawn_at_once(
    ctx: moderngl.Context, ict_head: Head
) -> None:
    """What the app's head view does in Compare mode: one head per paint into a kept canvas."""
    size = (480, 200)
    weights = [weights_for(ict_head, {k: 1.0} if k else {}) for k in ("", "jawOpen", "mouthPucker")]
    labels = ["Conventional", "Proposed", "Ground truth"]
    renderer = HeadRenderer(ctx, ict_head, config=RenderConfig(samples=0), heads=3)
    targets = [
        ctx.framebuffer(
            color_attachments=[ctx.renderbuffer(size, 4)], depth_attachment=ctx.depth_renderbuffer(size)
        )
        for _ in range(2)
    ]
    try:
        renderer.draw(targets[0], weights, labels=labels)
        at_once = np.frombuffer(targets[0].read(components=3), np.uint8).reshape(size[1], size[0], 3)
        renderer.draw(targets[1], [weights_for(ict_head, {"eyeBlink_L": 1.0})] * 3, labels=["x"] * 3)  # stale
        for slot in (2, 0, 1):
            renderer.set_weights(slot, weights[slot])
            renderer.draw(targets[1], None, labels=labels, slots=[slot])
            partial = np.frombuffer(targets[1].read(components=3), np.uint8).reshape(size[1], size[0], 3)
            third = slice(slot * 160, (slot + 1) * 160)
            assert np.abs(partial[:, third].astype(int) - at_once[:, third].astype(int)).max() <= 2
        assert np.abs(partial.astype(int) - at_once.astype(int)).max() <= 2
        with pytest.raises(ParameterError, match="slot 3"):
            renderer.draw(targets[1], None, slots=[3])
    finally:
        renderer.release()
        for t in targets:
            t.release()


def test_labels_are_drawn_at_the_top(ctx: moderngl.Context, ict_head: Head) -> None:
    config = RenderConfig(width=480, height=240, samples=4)
    w = [weights_for(ict_head, {})] * 2
    with OffscreenRenderer(ict_head, config, heads=2, ctx=ctx) as r:
        plain = r.render(w)
        labelled = r.render(w, ["conventional", "proposed"])
    changed = _changed(plain, labelled, 30)
    ys, xs = np.nonzero(changed)
    assert ys.size > 100 and ys.max() < 60, "labels belong in the top band"
    assert (xs < 240).any() and (xs >= 240).any(), "one label over each head"
    # text is light on a dark box
    assert labelled[changed].max() > 200
    image = label_image("truth", height=30)
    assert image.shape[0] == 30 and image[..., 3].max() == 255


def test_draws_only_inside_the_given_viewport(ctx: moderngl.Context, ict_head: Head) -> None:
    # The GUI hands a framebuffer and a viewport; pixels outside it must be left alone.
    color = ctx.renderbuffer((200, 100), 4)
    depth = ctx.depth_renderbuffer((200, 100))
    fbo = ctx.framebuffer([color], depth)
    fbo.clear(1.0, 0.0, 1.0, 1.0)
    renderer = HeadRenderer(ctx, ict_head)
    renderer.draw(fbo, [weights_for(ict_head, {})], viewport=(100, 0, 100, 100))
    pixels = np.frombuffer(fbo.read(components=3), np.uint8).reshape(100, 200, 3)
    assert (pixels[:, :100] == (255, 0, 255)).all()
    assert not (pixels[:, 100:] == (255, 0, 255)).all(axis=2).any()
    renderer.release()
    fbo.release()
    color.release()
    depth.release()


def test_bad_inputs_raise_parameter_errors(ctx: moderngl.Context, ict_head: Head) -> None:
    with OffscreenRenderer(ict_head, SMALL, ctx=ctx, heads=2) as r:
        with pytest.raises(ParameterError, match="2 heads"):
            r.render([weights_for(ict_head, {})])
        with pytest.raises(ParameterError, match="blendshapes"):
            r.render([np.zeros(3), np.zeros(3)])
    with pytest.raises(ParameterError, match="no blendshape"):
        weights_for(ict_head, {"jawOpenWide": 1.0})
    with pytest.raises(ParameterError, match="blend"):
        HeadRenderer(ctx, ict_head, blend="cuda")


def test_any_head_renders_with_its_material_colours(ctx: moderngl.Context) -> None:
    # A small made-up head (a red octahedron "face" with one blendshape) proves nothing is
    # specific to ICT-FaceKit.
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float32)
    faces = np.array(
        [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], np.int32
    )
    deltas = np.zeros((1, 6, 3), np.float32)
    deltas[0, 4, 2] = 1.0
    head = Head(
        name="octa",
        neutral=v,
        triangles=faces,
        blendshape_names=("pushOut",),
        deltas=deltas,
        landmark_vertices=np.resize(np.arange(6), 68),
        face_material=np.zeros(8, np.int16),
        materials=(Material("red", "skin", (0.8, 0.05, 0.05)),),
    )
    with OffscreenRenderer(head, SMALL, ctx=ctx) as r:
        image = r.render([np.zeros(1)]).astype(int)
    centre = image[100:140, 140:180].reshape(-1, 3).mean(axis=0)
    assert centre[0] > 2 * centre[1] and centre[0] > 2 * centre[2]


# --- contact sheet, stills, video, command ---------------------------------------------------


def test_contact_sheet_tiles_each_blendshape(ctx: moderngl.Context, ict_head: Head, tmp_path: Path) -> None:
    names = ["jawOpen", "mouthPucker"]
    sheet = contact_sheet(ict_head, names, tmp_path / "sheet.png", tile=(120, 120), columns=2, ctx=ctx)
    assert sheet.shape == (240, 240, 3)
    assert (tmp_path / "sheet.png").is_file()
    neutral, jaw = sheet[:120, :120], sheet[:120, 120:]
    assert _changed(neutral, jaw).mean() > 0.005
    assert (sheet[120:, 120:] == 24).all(), "the unused fourth tile stays empty"


def _track(ict_head: Head, frames: int, fps: float = 25.0) -> WeightTrack:
    w = np.zeros((frames, ict_head.n_blendshapes), np.float32)
    w[:, ict_head.blendshape_names.index("jawOpen")] = 0.5 + 0.5 * np.sin(np.arange(frames) / 3.0)
    return WeightTrack(fps=fps, names=ict_head.blendshape_names, weights=w)


def test_write_stills_and_video(ict_head: Head, tmp_path: Path) -> None:
    import imageio_ffmpeg

    track = _track(ict_head, 20)
    config = RenderConfig(width=160, height=120, samples=2)
    paths = write_stills(
        ict_head, [track, track], tmp_path / "stills", [0, 9], labels=["a", "b"], config=config
    )
    assert [p.name for p in paths] == ["frame_00000.png", "frame_00009.png"]
    with pytest.raises(ParameterError, match="outside"):
        write_stills(ict_head, [track], tmp_path, [20], config=config)
    audio = _sine_wav(tmp_path / "tone.wav", 20 / 25.0)
    out = write_video(ict_head, [track], tmp_path / "clip.mp4", audio=audio, config=config)
    n_frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert n_frames == 20 and abs(seconds - 0.8) < 0.1
    probe = subprocess.run(
        [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(out)], capture_output=True, text=True
    )
    assert "Video: h264" in probe.stderr and "Audio: aac" in probe.stderr
    with pytest.raises(ParameterError, match="even"):
        write_video(ict_head, [track], tmp_path / "odd.mp4", config=RenderConfig(width=161, height=120))


def test_render_command_writes_stills_from_a_track(ict_head: Head, tmp_path: Path) -> None:
    import argparse

    from lipsync_studio.commands import render as render_command
    from lipsync_studio.io.export.json_track import write_track

    track_path = write_track(_track(ict_head, 12), tmp_path / "track.json")
    audio = _sine_wav(tmp_path / "speech.wav", 0.5)
    parser = argparse.ArgumentParser()
    render_command.add_parser(parser.add_subparsers())
    args = parser.parse_args(
        [
            "render",
            str(audio),
            "-o",
            str(tmp_path / "out"),
            "--frames",
            "0,5",
            "--size",
            "160x120",
            "--head",
            "ict",
            "--track",
            str(track_path),
        ]
    )
    assert args.run(args) == 0
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written == ["frame_00000.png", "frame_00005.png"]
    json.loads(track_path.read_text())


def test_compare_strip_rows_are_frames_and_columns_are_tracks(ict_head: Head, tmp_path: Path) -> None:
    from lipsync_studio.bench.gallery import compare_strip

    moving = _track(ict_head, 10)
    still = WeightTrack(
        fps=25.0, names=ict_head.blendshape_names, weights=np.zeros((10, ict_head.n_blendshapes), np.float32)
    )
    strip = compare_strip(
        ict_head, [still, moving], ["still", "moving"], [0, 4], tmp_path / "s.png", tile=(100, 100)
    )
    assert strip.shape == (200, 200, 3)
    # the still track's column is the same in both rows (above each row's time stamp, which
    # differs by design); the moving one's is not
    assert not _changed(strip[:74, :100], strip[100:174, :100]).any()
    assert _changed(strip[:100, 100:], strip[100:, 100:]).mean() > 0.005


def test_a_missing_gl_backend_is_a_render_error_saying_what_to_install() -> None:
    from lipsync_studio.errors import RenderError

    with pytest.raises(RenderError, match="apt-get install libegl1"):
        create_offscreen_context(backend="no-such-backend")
