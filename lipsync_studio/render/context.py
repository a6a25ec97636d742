"""OpenGL contexts and off-screen framebuffers.

The renderer never owns a window. Off-screen work (tests, ``lipsync render``, docs images,
benchmarks) runs on a standalone EGL context, which needs no display server; the GUI hands the
renderer the framebuffer of its ``QOpenGLWindow`` (``ui/head_surface.py``) instead.
"""

from __future__ import annotations

import logging
import os
from typing import Any

import moderngl
import numpy as np

from lipsync_studio.errors import RenderError

log = logging.getLogger(__name__)

GL_VERSION_REQUIRED = 330

_INSTALL_HINT = (
    "Install Mesa's EGL and software rasteriser (Debian/Ubuntu: apt-get install libegl1 "
    "libgl1-mesa-dri; conda: mesalib), or set LIPSYNC_GL_BACKEND=x11 when a display is available. "
    "On a machine without a GPU, LIBGL_ALWAYS_SOFTWARE=1 selects Mesa llvmpipe."
)


def create_offscreen_context(*, backend: str | None = None) -> moderngl.Context:
    """A standalone OpenGL 3.3 core context that needs no display.

    Parameters
    ----------
    backend : str or None
        ``"egl"`` (the default, headless) or ``"x11"``/``"default"`` for glcontext's platform
        default. ``$LIPSYNC_GL_BACKEND`` overrides the default.

    Raises
    ------
    RenderError
        When no context of at least GL 3.3 can be created, saying what to install.
    """
    chosen = backend or os.environ.get("LIPSYNC_GL_BACKEND", "egl")
    kwargs: dict[str, Any] = {"require": GL_VERSION_REQUIRED}
    if chosen not in ("default", "x11"):
        kwargs["backend"] = chosen
    try:
        ctx = moderngl.create_standalone_context(**kwargs)
    except Exception as exc:  # glcontext raises bare Exception for a missing libEGL or driver
        raise RenderError(f"could not create an OpenGL {GL_VERSION_REQUIRED // 100}.3 context "
                          f"with the {chosen!r} backend ({exc}). {_INSTALL_HINT}") from exc
    log.info("OpenGL context: %s, %s", ctx.info.get("GL_RENDERER"), ctx.info.get("GL_VERSION"))
    return ctx


class OffscreenTarget:
    """A colour+depth framebuffer to draw into, and what turns it into a picture.

    Multisampled (``samples`` >= 2): drawn with MSAA and resolved into a single-sample texture.
    Single-sample: drawn once per pixel and, with ``edge_filter``, smoothed by an FXAA-style pass
    (render/edge_filter.py) when read; on llvmpipe this is several times cheaper than 4x MSAA.

    Parameters
    ----------
    ctx : moderngl.Context
    size : (int, int), width and height in pixels
    samples : int, MSAA samples (0 or 1 for none); clamped to what the driver offers
    edge_filter : bool, smooth edges after drawing when not multisampled
    """

    def __init__(self, ctx: moderngl.Context, size: tuple[int, int], *, samples: int = 4,
                 edge_filter: bool = True) -> None:
        from lipsync_studio.render.edge_filter import EdgeFilter

        self.ctx = ctx
        self.size = (int(size[0]), int(size[1]))
        self.samples = min(int(samples), int(ctx.max_samples)) if samples > 1 else 0
        self.edge_filter = EdgeFilter(ctx) if edge_filter and self.samples == 0 else None
        try:
            # What read() reads: the MSAA resolve, the edge filter's output, or the drawing itself.
            self._resolved = ctx.framebuffer(color_attachments=[ctx.texture(self.size, 4)])
            if self.samples > 1:
                self.framebuffer = ctx.framebuffer(
                    color_attachments=[ctx.renderbuffer(self.size, 4, samples=self.samples)],
                    depth_attachment=ctx.depth_renderbuffer(self.size, samples=self.samples),
                )
            elif self.edge_filter is not None:
                self.framebuffer = ctx.framebuffer(
                    color_attachments=[ctx.texture(self.size, 4)],
                    depth_attachment=ctx.depth_renderbuffer(self.size),
                )
            else:
                self._resolved.release()
                self._resolved = ctx.framebuffer(
                    color_attachments=[ctx.texture(self.size, 4)],
                    depth_attachment=ctx.depth_renderbuffer(self.size),
                )
                self.framebuffer = self._resolved
        except moderngl.Error as exc:
            raise RenderError(f"could not create a {self.size[0]}x{self.size[1]} framebuffer with "
                              f"{self.samples} samples ({exc}); try a smaller --size") from exc

    def read(self, region: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Resolve the samples (or smooth the edges) and read the picture back, top row first.

        Parameters
        ----------
        region : (x, y, width, height), bottom-left origin: where edges can be (the heads); the
            edge filter leaves the rest as drawn. Everywhere if None.

        Returns
        -------
        np.ndarray [shape=(H, W, 3), uint8]
        """
        if self.edge_filter is not None:
            self.edge_filter.apply(self.framebuffer, self._resolved, region=region)
        elif self.framebuffer is not self._resolved:
            self.ctx.copy_framebuffer(self._resolved, self.framebuffer)
        # RGB with byte alignment: Mesa packs it while copying, cheaper than dropping alpha in numpy.
        raw = self._resolved.read(components=3, alignment=1)
        width, height = self.size
        image = np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 3)
        return np.ascontiguousarray(image[::-1])

    def release(self) -> None:
        if self.framebuffer is not self._resolved:
            for attachment in (*self.framebuffer.color_attachments,
                               self.framebuffer.depth_attachment):
                if attachment is not None:
                    attachment.release()
            self.framebuffer.release()
        for attachment in self._resolved.color_attachments:
            attachment.release()
        if self._resolved.depth_attachment is not None:
            self._resolved.depth_attachment.release()
        self._resolved.release()
        if self.edge_filter is not None:
            self.edge_filter.release()
