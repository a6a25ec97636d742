"""The head view's canvas: heads drawn into a persistent off-screen framebuffer, their edges
smoothed, and shown whole by every paint. In the Compare layout the heads are drawn one at a
time at a reduced scale and magnified with linear filtering; one head is drawn at full size.

Why a reduced scale: on a software rasteriser (llvmpipe) a head's draw is its vertex work,
which no size changes, plus its pixels. Side by side, each head is a third of the window
wide, so its pixels are cheap already; drawing them at ``COMPARE_SCALE`` of the window's
pixels a side and magnifying the canvas in one blit keeps each head's outline smooth (linear
filtering softens, it does not make blocks) while the pixel work falls with the scale squared.

Why a persistent canvas: the window's back buffer holds nothing defined after a swap, so a
paint that redraws only one head must start from a copy of the others.

The labels are not drawn into the canvas but over the magnified picture, at the window's own
resolution, so that their text stays sharp and as large as over one head.

Why an edge filter: magnifying a single-sample canvas magnifies its stair steps too (the
silhouettes, the lip line). Each redrawn head's part of the canvas goes through the same
FXAA-style pass as off-screen renders (``render/edge_filter.py``) before it is shown; at the
canvas's scale that costs about a tenth of drawing the head.

With the canvas, every changed head redrawn in one paint, the meshes blended only in the paint
and a coarser head side by side (``head_surface``), ``lipsync bench --gui`` reports how often
each head in Compare mode is redrawn against one head on the same clip (``compare_vs_one_head``;
figures in docs/gui-performance.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import moderngl
import numpy as np
from PySide6.QtGui import QOpenGLContext

from lipsync_studio.errors import ParameterError
from lipsync_studio.render.edge_filter import EdgeFilter
from lipsync_studio.render.labels import LabelTextures
from lipsync_studio.render.renderer import HeadRenderer, slot_viewport
from lipsync_studio.render.shading import shader_source

COMPARE_SCALE = 0.6
"""Canvas pixels a side per window pixel in Compare mode (see the module notes)."""
MIN_CANVAS_ROWS = 240
"""The canvas keeps at least this many rows (or the window's, if fewer): a small window's heads
are cheap to draw, and magnifying them further would show."""

_GL_COLOR_BUFFER_BIT = 0x4000
_GL_LINEAR = 0x2601
_GL_READ_FRAMEBUFFER = 0x8CA8
_GL_DRAW_FRAMEBUFFER = 0x8CA9


def canvas_size(window: tuple[int, int], *, scale: float = COMPARE_SCALE) -> tuple[int, int]:
    """Canvas (width, height) in pixels for a window of ``window`` (width, height) pixels."""
    width, height = max(int(window[0]), 1), max(int(window[1]), 1)
    scale = min(max(scale, MIN_CANVAS_ROWS / height), 1.0)
    return (max(round(width * scale), 1), max(round(height * scale), 1))


class CompareCanvas:
    """A colour and depth target of ``canvas_size(window)``, made in ``ctx`` (which must be
    current whenever a method here is called).

    Parameters
    ----------
    ctx : moderngl.Context, the GL window's context
    window : (width, height) of the window in device pixels
    scale : canvas pixels a side per window pixel, in (0, 1]
    smooth : pass each redrawn head through the edge filter (see the module notes)
    tight : for a renderer of one head at ``scale`` 1: filter only the pixels it may cover
        (``HeadRenderer.drawn_region``) and copy the rest as drawn, straight onto the window
        when shown. At the window's full size that halves the filter's pixels; a third of a
        reduced canvas is cheaper to filter whole.
    """

    def __init__(
        self,
        ctx: moderngl.Context,
        window: tuple[int, int],
        *,
        scale: float = COMPARE_SCALE,
        smooth: bool = True,
        tight: bool = False,
    ) -> None:
        self.window = (int(window[0]), int(window[1]))
        self.size = canvas_size(self.window, scale=scale)
        self._filter = EdgeFilter(ctx) if smooth else None
        self._tight = tight and smooth
        self._region: tuple[int, int, int, int] | None = None
        # What is drawn into (a texture when the edge filter reads it), and what is blitted onto
        # the window: the heads as drawn, or as the filter left them. A tight canvas is filtered
        # straight onto the window and needs no second picture.
        self._drawn = ctx.texture(self.size, 4) if smooth else ctx.renderbuffer(self.size, 4)
        self._depth = ctx.depth_renderbuffer(self.size)
        self._target = ctx.framebuffer(color_attachments=[self._drawn], depth_attachment=self._depth)
        self._colour = None if self._tight or not smooth else ctx.renderbuffer(self.size, 4)
        # Blitting depth into the window's own depth buffer fails when the formats differ
        # (GL_INVALID_OPERATION, measured), and a linear blit may not carry depth at all: the
        # canvas is shown through a colour-only view.
        self._colour_only = ctx.framebuffer(
            color_attachments=[self._colour if self._colour is not None else self._drawn]
        )
        self._ctx = ctx
        self._label_program = ctx.program(
            vertex_shader=shader_source("label.vert"), fragment_shader=shader_source("label.frag")
        )
        self._label_vao = ctx.vertex_array(self._label_program, [])
        self._label_textures = LabelTextures(ctx)

    def fits(self, window: tuple[int, int]) -> bool:
        """Whether this canvas was made for a window of ``window`` pixels."""
        return self.window == (int(window[0]), int(window[1]))

    def draw(self, renderer: HeadRenderer, slots: Sequence[int]) -> None:
        """Redraw heads ``slots`` of ``renderer`` (at their last ``set_weights``) in their part
        of the canvas, leaving the others as they were."""
        if len(set(slots)) == renderer.n_heads:
            # All of them: the whole-frame path, which copies a cached background.
            renderer.draw(self._target, None)
        else:
            renderer.draw(self._target, None, slots=slots)
        if self._filter is None:
            return
        if self._tight:
            if renderer.n_heads != 1:
                raise ParameterError(f"a tight canvas shows one head, not {renderer.n_heads}")
            # Filtered straight onto the window when shown: one copy of the picture less.
            self._region = renderer.drawn_region
            return
        for slot in slots:
            region = slot_viewport((0, 0, *self.size), renderer.n_heads, slot)
            self._filter.apply(self._target, self._colour_only, region=region, copy_rest=False)

    def show(self, gl: QOpenGLContext, target: moderngl.Framebuffer, labels: Sequence[str]) -> None:
        """Blit the whole canvas onto ``target`` (the window's framebuffer, or a same-sized
        off-screen one), magnified to the window's size with linear filtering, then draw the
        ``labels``, one over each head, as ``HeadRenderer`` places them.

        moderngl's ``copy_framebuffer`` copies pixel for pixel and cannot magnify, so the blit
        goes through Qt's GL functions, on the same context.
        """
        if self._tight:
            assert self._filter is not None
            self._filter.apply(self._target, target, region=self._region)
        else:
            f = gl.extraFunctions()
            f.glBindFramebuffer(_GL_READ_FRAMEBUFFER, self._colour_only.glo)
            f.glBindFramebuffer(_GL_DRAW_FRAMEBUFFER, target.glo)
            w, h = self.size
            f.glBlitFramebuffer(0, 0, w, h, 0, 0, *self.window, _GL_COLOR_BUFFER_BIT, _GL_LINEAR)
        # Leave the target bound for reading and drawing, as moderngl's use() would.
        target.use()
        for slot, text in enumerate(labels):
            if text:
                self._draw_label(text, slot_viewport((0, 0, *self.window), len(labels), slot))
        self._ctx.viewport = (0, 0, *self.window)

    def _draw_label(self, text: str, viewport: tuple[int, int, int, int]) -> None:
        """``text`` at the top centre of ``viewport``, its box 6 % of the height (18..64 px)."""
        x, y, width, height = viewport
        box = int(np.clip(height * 0.06, 18, 64))
        texture = self._label_textures.get(text, box)
        tw, th = min(texture.size[0], width), texture.size[1]
        top = y + height - box // 2
        ctx = self._ctx
        ctx.viewport = (x + (width - tw) // 2, top - th, tw, th)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        texture.use(0)
        self._label_program["u_text"] = 0
        self._label_program["u_rect"] = (-1.0, -1.0, 1.0, 1.0)
        self._label_vao.render(moderngl.TRIANGLE_STRIP, vertices=4)
        ctx.disable(moderngl.BLEND)

    def release(self) -> None:
        self._label_textures.release()
        for obj in (self._label_vao, self._label_program, self._colour_only, self._target):
            obj.release()
        if self._filter is not None:
            self._filter.release()
        for attachment in (self._drawn, self._colour, self._depth):
            if attachment is not None:
                attachment.release()


def canvas_for(
    ctx: moderngl.Context, window: tuple[int, int], heads: int, *, smooth: bool = True
) -> CompareCanvas:
    """The canvas the head view draws ``heads`` heads side by side through: Compare mode's at
    ``COMPARE_SCALE``, or one head's at full size with a tight edge filter."""
    if heads == 1:
        return CompareCanvas(ctx, window, scale=1.0, smooth=smooth, tight=True)
    return CompareCanvas(ctx, window, smooth=smooth)


def draw_compare(
    ctx: moderngl.Context,
    gl: QOpenGLContext,
    renderer: HeadRenderer,
    target: moderngl.Framebuffer,
    weights: Sequence[np.ndarray],
    labels: Sequence[str],
    *,
    smooth: bool = True,
) -> None:
    """Every head of ``renderer`` at ``weights`` [each shape=(J,)] drawn onto ``target`` as the
    window shows them: through the canvas ``canvas_for`` makes for ``target``'s size (``smooth``
    as there), then freed."""
    canvas = canvas_for(ctx, (int(target.size[0]), int(target.size[1])), len(weights), smooth=smooth)
    try:
        for slot, w in enumerate(weights):
            renderer.set_weights(slot, w)
        canvas.draw(renderer, range(len(weights)))
        canvas.show(gl, target, labels)
    finally:
        canvas.release()
