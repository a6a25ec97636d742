"""Compare mode's head drawing under Xvfb (xcb): the heads drawn at a reduced scale into a canvas,
all the changed ones in one paint, magnified onto the window, with labels at the window's own
resolution."""

from __future__ import annotations

import numpy as np
import pytest
import shiboken6

from lipsync_studio.ui.compare_canvas import COMPARE_SCALE, MIN_CANVAS_ROWS, canvas_size

pytestmark = pytest.mark.usefixtures("desktop")

SIZE = (1034, 384)
"""The head view's size in the 1400x900 main window."""
METHODS = ["conventional", "proposed", "truth"]


@pytest.mark.parametrize(
    ("window", "expected"),
    [
        # 0.6 of 384 rows is under MIN_CANVAS_ROWS: the scale becomes 240 / 384.
        ((1034, 384), (646, 240)),
        ((2000, 1000), (1200, 600)),
        # A window with fewer rows than the minimum is drawn at its own size.
        ((300, 200), (300, 200)),
    ],
)
def test_canvas_size(window: tuple[int, int], expected: tuple[int, int]) -> None:
    assert COMPARE_SCALE == 0.6 and MIN_CANVAS_ROWS == 240
    assert canvas_size(window) == expected


@pytest.fixture
def surface(qtbot):  # type: ignore[no-untyped-def]
    from lipsync_studio.data.heads.dispatch import load_head
    from lipsync_studio.ui.head_surface import HeadSurface

    s = HeadSurface()
    s.resize(*SIZE)
    s.show()
    s.set_head(load_head(None))
    qtbot.waitUntil(lambda: 3 in s._renderers, timeout=30000)
    yield s
    s.shutdown()
    # Deleted now, with its GL context: a context left to the end of the session meets the X
    # server already stopped, and Xlib ends the process (exit code 1, measured).
    shiboken6.delete(s)


def _weights(surface, jaw: list[float]) -> list[np.ndarray]:  # type: ignore[no-untyped-def]
    """One weight vector a head: jawOpen at ``jaw[k]``, mouthFunnel at 0.2 k, the rest 0."""
    names = list(surface.head.blendshape_names)
    out = []
    for k, value in enumerate(jaw):
        w = np.zeros(len(names), dtype=np.float32)
        w[names.index("jawOpen")] = value
        w[names.index("mouthFunnel")] = 0.2 * k
        out.append(w)
    return out


def _shown(qtbot, surface, weights: list[np.ndarray]) -> None:  # type: ignore[no-untyped-def]
    frames = surface.frames_drawn
    assert surface.set_frame(weights, METHODS)
    qtbot.waitUntil(lambda: surface.frames_drawn > frames and not surface._pending, timeout=10000)


def _pixels(image) -> np.ndarray:  # type: ignore[no-untyped-def]
    """A QImage as an (H, W, 3) int array."""
    from PySide6.QtGui import QImage

    rgb = image.convertToFormat(QImage.Format.Format_RGB888)
    rows = np.frombuffer(rgb.constBits(), np.uint8).reshape(rgb.height(), rgb.bytesPerLine())
    return rows[:, : 3 * rgb.width()].reshape(rgb.height(), rgb.width(), 3).astype(int)


def _window_sized(surface, draw) -> np.ndarray:  # type: ignore[no-untyped-def]
    """What ``draw(ctx, target)`` draws into a window-sized target, as (H, W, 3) ints."""
    ctx, size = surface.ctx, SIZE
    surface.makeCurrent()
    colour, depth = ctx.renderbuffer(size, 4), ctx.depth_renderbuffer(size)
    target = ctx.framebuffer(color_attachments=[colour], depth_attachment=depth)
    try:
        draw(ctx, target)
        pixels = np.frombuffer(target.read(components=3, alignment=1), np.uint8)
    finally:
        for obj in (target, colour, depth):
            obj.release()
        surface.doneCurrent()
    return pixels.reshape(size[1], size[0], 3)[::-1].astype(int)


def _full_resolution(surface, weights: list[np.ndarray]) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The same heads drawn by the renderer straight into a window-sized target (no canvas)."""
    renderer, labels = surface._renderer(3), surface.labels
    return _window_sized(surface, lambda _ctx, target: renderer.draw(target, weights, labels=labels))


def test_compare_redraws_every_changed_head_in_one_paint(qtbot, surface) -> None:  # type: ignore[no-untyped-def]
    _shown(qtbot, surface, _weights(surface, [0.0, 0.3, 0.6]))
    draws, frames = surface.head_draws, surface.frames_drawn
    _shown(qtbot, surface, _weights(surface, [0.5, 0.1, 0.2]))
    assert surface.frames_drawn - frames == 1
    assert surface.head_draws - draws == 3
    # A head whose weights did not change is not drawn again.
    draws = surface.head_draws
    _shown(qtbot, surface, _weights(surface, [0.5, 0.1, 0.9]))
    assert surface.head_draws - draws == 1


def test_compare_on_screen_is_the_heads_magnified_with_sharp_labels(qtbot, surface) -> None:  # type: ignore[no-untyped-def]
    weights = _weights(surface, [0.0, 0.3, 0.6])
    _shown(qtbot, surface, weights)
    qtbot.wait(100)
    screen = _pixels(surface.screen().grabWindow(surface.winId()).toImage())
    assert screen.shape == (SIZE[1], SIZE[0], 3)
    reference = _full_resolution(surface, weights)
    third = SIZE[0] // 3
    for k in range(3):
        a, b = screen[:, k * third : (k + 1) * third], reference[:, k * third : (k + 1) * third]
        # Magnified from 240 rows, a head differs from one drawn at full size only along its
        # edges (measured: mean 0.7-1.1 levels); a canvas shown unmagnified, offset or from the
        # wrong head differs by tens of levels over a third of the picture.
        assert np.abs(a - b).mean() < 4.0, k
        # The label (a box 6 % of the rows high, half a box below the top) is drawn at the
        # window's resolution: what the renderer draws at full size, but for the background
        # showing through the box (measured max 2 levels); magnified from the canvas it would
        # be 5 rows taller and soft (measured max 160).
        box = round(0.06 * SIZE[1])
        rows, cols = slice(box // 2, box // 2 + box), slice(third // 2 - 30, third // 2 + 30)
        assert np.abs(a[rows, cols] - b[rows, cols]).max() <= 8, k
        # No blocks: magnifying 240 rows to 384 by repeating pixels would repeat 1 - 240 / 384
        # = 37.5 % of the face's rows and columns exactly (measured 37 %); linear filtering
        # repeats almost none (measured 0-2 %), as in the full-size picture (0 %).
        face = a[100:300, third // 2 - 50 : third // 2 + 50]
        for axis in (0, 1):
            repeated = np.abs(np.diff(face, axis=axis)).max(axis=(2, 1 - axis)) == 0
            assert repeated.mean() < 0.1, (k, axis)
    # The app's own grab shows what the screen shows.
    grabbed = _pixels(surface.grab_image())
    assert np.abs(grabbed - screen).mean() < 1.0


def _drawn(surface, weights, *, smooth: bool) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The heads drawn into a window-sized target through a canvas, smoothed or not; (H, W, 3)."""
    from lipsync_studio.ui.compare_canvas import draw_compare

    renderer, gl, labels = surface._renderer(len(weights)), surface.context(), [""] * len(weights)
    return _window_sized(
        surface, lambda ctx, target: draw_compare(ctx, gl, renderer, target, weights, labels, smooth=smooth)
    )


def _step_contrast(picture: np.ndarray, where: np.ndarray) -> float:
    """Mean absolute difference to the right and lower neighbours over the pixels ``where``."""
    right = np.abs(np.diff(picture, axis=1)).max(axis=2)[:-1, :]
    down = np.abs(np.diff(picture, axis=0)).max(axis=2)[:, :-1]
    return float((right + down)[where[:-1, :-1]].mean())


@pytest.mark.parametrize("heads", [1, 3])
def test_heads_have_their_edges_smoothed(qtbot, surface, heads: int) -> None:  # type: ignore[no-untyped-def]
    weights = _weights(surface, [0.0, 0.3, 0.6][:heads])
    frames = surface.frames_drawn
    assert surface.set_frame(weights, METHODS[:heads])
    qtbot.waitUntil(lambda: surface.frames_drawn > frames and not surface._pending, timeout=10000)
    smoothed = _drawn(surface, weights, smooth=True)
    stepped = _drawn(surface, weights, smooth=False)
    changed = np.abs(smoothed - stepped).max(axis=2) > 8
    part = SIZE[0] // heads
    for k in range(heads):
        # Every head's edges are filtered, and only its edges: a few percent of its pixels
        # (measured 2.0-2.7 % in Compare mode, 0.4 % for one head at full size).
        share = changed[:, k * part : (k + 1) * part].mean()
        assert 0.002 < share < 0.08, (k, share)
    # Where the filter acted, neighbouring pixels differ less: stair steps of silhouettes and
    # lip lines are softened (measured 33.3 against 37.4 levels in Compare mode, where
    # magnifying spreads each step over more than one pixel, and 58.9 against 78.3 for one head).
    soft, hard = _step_contrast(smoothed, changed), _step_contrast(stepped, changed)
    assert soft < 0.95 * hard, (soft, hard)
