"""The head view: a QOpenGLWidget hosting the moderngl ``HeadRenderer``.

The moderngl context wraps the widget's own GL context (made in ``initializeGL``); every
``paintGL`` draws into ``ctx.detect_framebuffer(self.defaultFramebufferObject())`` because Qt
may recreate that framebuffer on resize. Mouse: left drag orbits, right or middle drag pans,
the wheel zooms, a double click resets the camera.
"""

from __future__ import annotations

import logging

import moderngl
import numpy as np
from PySide6.QtCore import QPointF, Qt, Signal
from PySide6.QtGui import QMouseEvent, QSurfaceFormat, QWheelEvent
from PySide6.QtOpenGLWidgets import QOpenGLWidget
from PySide6.QtWidgets import QWidget

from lipsync_studio.config import RenderConfig
from lipsync_studio.data.head import Head
from lipsync_studio.errors import LipsyncError
from lipsync_studio.render.camera import OrbitCamera
from lipsync_studio.render.renderer import MAX_HEADS, HeadRenderer

logger = logging.getLogger(__name__)

LABELS: dict[str, str] = {
    "conventional": "Conventional",
    "proposed": "Proposed",
    "trajectory": "Trajectory",
    "truth": "Ground truth",
    "live": "Live",
}

RENDER_SAMPLES = 0
"""MSAA samples of the widget's surface: llvmpipe draws 0 samples far faster than 4 (see report)."""


def default_surface_format() -> QSurfaceFormat:
    """OpenGL 3.3 core, which the renderer's shaders need; set before the QApplication exists."""
    fmt = QSurfaceFormat()
    fmt.setVersion(3, 3)
    fmt.setProfile(QSurfaceFormat.OpenGLContextProfile.CoreProfile)
    fmt.setDepthBufferSize(24)
    fmt.setSamples(RENDER_SAMPLES)
    fmt.setSwapInterval(0)
    return fmt


class HeadView(QOpenGLWidget):
    """Draws one head per shown method, side by side, each with its label.

    Signals
    -------
    frameDrawn() : a frame with weights was drawn (the app's --screenshot waits for it)
    glFailed(str) : the GL context or the renderer could not be made
    """

    frameDrawn = Signal()
    glFailed = Signal(str)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setMinimumSize(320, 240)
        self.ctx: moderngl.Context | None = None
        self.head: Head | None = None
        self._renderers: dict[int, HeadRenderer] = {}
        self._weights: list[np.ndarray] = []
        self._labels: list[str] = []
        self._camera: OrbitCamera | None = None
        self._drag: tuple[Qt.MouseButton, QPointF] | None = None
        self.frames_drawn = 0

    # -- what to draw (main thread) ------------------------------------------------------------
    def set_head(self, head: Head) -> None:
        """Show another head; renderers are rebuilt for it at the next paint."""
        self.head = head
        self._camera = None
        self._drop_renderers()
        self._weights, self._labels = [], []
        if self.ctx is not None and self.context() is not None:
            self.makeCurrent()
            self._prebuild()
            self.doneCurrent()
        self.update()

    def set_frame(self, weights: list[np.ndarray], methods: list[str]) -> None:
        """Weights [shape=(J,)] of each head to draw, and the method each shows."""
        self._weights = [np.asarray(w) for w in weights[:MAX_HEADS]]
        self._labels = [LABELS.get(m, m) for m in methods[: len(self._weights)]]
        self.update()

    @property
    def camera(self) -> OrbitCamera | None:
        return self._camera

    # -- GL ------------------------------------------------------------------------------------
    def initializeGL(self) -> None:
        try:
            self.ctx = moderngl.create_context()
        except Exception as exc:  # noqa: BLE001 - any GL failure is reported the same way
            self.ctx = None
            self.glFailed.emit(f"no OpenGL 3.3 context for the head view ({exc}); the plots still work")
            return
        logger.info("head view GL: %s", self.ctx.info.get("GL_RENDERER"))
        ctx = self.context()
        if ctx is not None:
            ctx.aboutToBeDestroyed.connect(self.release_gl)
        self._prebuild()

    def _prebuild(self) -> None:
        """Build the one-, two- and three-head renderers now (the context is current), so that
        neither the first frame of a conversion nor the Compare toggle stalls the event loop."""
        for n in (1, 2, 3):
            self._renderer(n)

    def _renderer(self, n: int) -> HeadRenderer | None:
        if self.ctx is None or self.head is None:
            return None
        renderer = self._renderers.get(n)
        if renderer is None:
            try:
                renderer = HeadRenderer(
                    self.ctx, self.head, config=RenderConfig(samples=RENDER_SAMPLES), heads=n
                )
            except LipsyncError as exc:
                self.glFailed.emit(str(exc))
                return None
            # One camera for every layout, so toggling Compare keeps the view.
            if self._camera is None:
                self._camera = renderer.camera
            renderer.camera = self._camera
            self._renderers[n] = renderer
        return renderer

    def paintGL(self) -> None:
        if self.ctx is None:
            return
        fbo = self.ctx.detect_framebuffer(self.defaultFramebufferObject())
        ratio = self.devicePixelRatio()
        viewport = (0, 0, int(self.width() * ratio), int(self.height() * ratio))
        if not self._weights or self.head is None:
            fbo.use()
            self.ctx.viewport = viewport
            fbo.clear(0.12, 0.13, 0.15, 1.0)
            return
        renderer = self._renderer(len(self._weights))
        if renderer is None:
            return
        try:
            renderer.draw(fbo, self._weights, labels=self._labels, viewport=viewport)
        except LipsyncError as exc:
            self.glFailed.emit(str(exc))
            return
        self.frames_drawn += 1
        self.frameDrawn.emit()

    def _drop_renderers(self) -> None:
        if not self._renderers:
            return
        if self.ctx is not None and self.context() is not None:
            self.makeCurrent()
            for r in self._renderers.values():
                r.release()
            self.doneCurrent()
        self._renderers.clear()

    def release_gl(self) -> None:
        """Free every GL object while the widget's context still exists."""
        self._drop_renderers()
        if self.ctx is not None:
            self.ctx = None

    # -- camera under the mouse ----------------------------------------------------------------
    def mousePressEvent(self, event: QMouseEvent) -> None:
        self._drag = (event.button(), event.position())

    def mouseMoveEvent(self, event: QMouseEvent) -> None:
        if self._drag is None or self._camera is None:
            return
        button, last = self._drag
        d = event.position() - last
        self._drag = (button, event.position())
        if button == Qt.MouseButton.LeftButton:
            self._camera.orbit(-0.4 * d.x(), 0.4 * d.y())
        else:
            h = max(self.height(), 1)
            self._camera.pan(-d.x() / h, d.y() / h)
        self.update()

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        self._drag = None

    def mouseDoubleClickEvent(self, event: QMouseEvent) -> None:
        if self._camera is not None:
            self._camera.reset()
            self.update()

    def wheelEvent(self, event: QWheelEvent) -> None:
        if self._camera is not None:
            self._camera.zoom_by(float(1.0015 ** event.angleDelta().y()))
            self.update()
