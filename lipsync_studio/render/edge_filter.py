"""Edge smoothing after single-sample rendering: an FXAA-style full-screen pass.

On llvmpipe 4x MSAA roughly triples the cost of a frame (every sample is rasterised, shaded for
each partly covered block and resolved); drawing one sample and smoothing edges afterwards keeps
silhouettes and lip contours smooth for a fraction of that (``lipsync bench --render`` measures
both, ``bench/render.py``).
"""

from __future__ import annotations

import moderngl

from lipsync_studio.errors import RenderError
from lipsync_studio.render.shading import shader_source


class EdgeFilter:
    """The pass of ``shaders/edge_filter.frag``: smooths luma edges of a picture into a framebuffer.

    Parameters
    ----------
    ctx : moderngl.Context
    """

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self._program = ctx.program(vertex_shader=shader_source("background.vert"),
                                    fragment_shader=shader_source("edge_filter.frag"))
        self._vao = ctx.vertex_array(self._program, [])
        self._program["u_image"] = 0

    def apply(self, source: moderngl.Framebuffer, target: moderngl.Framebuffer, *,
              region: tuple[int, int, int, int] | None = None, copy_rest: bool = True) -> None:
        """Write the picture of ``source`` with smoothed edges into ``target``.

        Parameters
        ----------
        source : framebuffer whose first colour attachment is a single-sample RGBA8 texture
        target : framebuffer of the same size, not sampling that texture
        region : (x, y, width, height), bottom-left origin: filter only there; the whole
            picture if None
        copy_rest : copy the rest of the picture as drawn (which must be free of edges: the
            background), and the outermost pixels too; when False only ``region`` of
            ``target`` is written, the rest keeps what it held (Compare mode's canvas, which
            redraws one head's part at a time)
        """
        ctx = self.ctx
        picture = source.color_attachments[0]
        if not isinstance(picture, moderngl.Texture):
            raise RenderError("the edge filter reads a framebuffer drawn into a texture")
        width, height = picture.size
        x, y, w, h = region if region is not None else (0, 0, width, height)
        if copy_rest:
            # The filter's cost is per pixel, so only the heads' box is filtered; a copy fills
            # in the rest (background and the border) for a tenth of that.
            ctx.scissor = None
            ctx.copy_framebuffer(target, source)
            x0, y0 = max(x, 1), max(y, 1)
            x1, y1 = min(x + w, width - 1), min(y + h, height - 1)
        else:
            x0, y0 = max(x, 0), max(y, 0)
            x1, y1 = min(x + w, width), min(y + h, height)
        if x1 <= x0 or y1 <= y0:
            return
        target.use()
        ctx.viewport = (0, 0, width, height)
        ctx.scissor = (x0, y0, x1 - x0, y1 - y0)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        picture.use(0)
        self._vao.render(moderngl.TRIANGLES, vertices=3)
        ctx.scissor = None

    def release(self) -> None:
        self._vao.release()
        self._program.release()
