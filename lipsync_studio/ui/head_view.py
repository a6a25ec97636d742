"""The head view: a ``QOpenGLWindow`` hosting the moderngl ``HeadRenderer``, embedded in the
main window through ``QWidget.createWindowContainer``.

Why not a ``QOpenGLWidget``: a window holding one composes *every* repaint of *any* widget
through OpenGL (the backing store becomes a texture). On a software rasteriser (llvmpipe,
which is what CI, Xvfb and GPU-less machines have) that made each playhead tick cost tens of
ms in a 1400x900 window, against a fraction of a ms with the GL window in a container: alone it
broke the 50 ms event-loop budget. ``lipsync bench --gui`` measures it on every run as
``playhead_update_cost``: a playhead and label update in a window whose GL view only clears,
with a widget and with a window (figures in docs/gui-performance.md). A native GL child window
swaps on its own and leaves the rest of the window raster-painted.

The GL window itself, its renderers and its camera are ``head_surface.HeadSurface``.

Drag and drop: a native child window takes the drops over its area itself (the main window's
``dropEvent`` never sees them), so the GL window accepts local files and emits ``filesDropped``.
"""

from __future__ import annotations

import numpy as np
import shiboken6
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QImage
from PySide6.QtWidgets import QVBoxLayout, QWidget

from lipsync_studio.core.head import Head
from lipsync_studio.render.camera import OrbitCamera
from lipsync_studio.ui.head_surface import HeadSurface, default_surface_format

__all__ = ["HeadView", "default_surface_format"]


class HeadView(QWidget):
    """The head view as a widget: a container around a ``HeadSurface`` (see the module notes),
    passing on its signals (``frameDrawn``, ``glFailed``, ``filesDropped``)."""

    frameDrawn = Signal()
    glFailed = Signal(str)
    filesDropped = Signal(list)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setMinimumSize(320, 240)
        self.surface = HeadSurface()
        self.surface.frameDrawn.connect(self.frameDrawn)
        self.surface.glFailed.connect(self.glFailed)
        self.surface.filesDropped.connect(self.filesDropped)
        self.container = QWidget.createWindowContainer(self.surface, self)
        self.container.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.container)

    @property
    def head(self) -> Head | None:
        return self.surface.head if shiboken6.isValid(self.surface) else None

    @property
    def camera(self) -> OrbitCamera | None:
        return self.surface.camera if shiboken6.isValid(self.surface) else None

    @property
    def weights(self) -> list[np.ndarray]:
        """Weights [shape=(J,)] of each head drawn (or about to be)."""
        return self.surface.weights if shiboken6.isValid(self.surface) else []

    @property
    def labels(self) -> list[str]:
        """The label over each head drawn (or about to be)."""
        return self.surface.labels if shiboken6.isValid(self.surface) else []

    @property
    def frames_drawn(self) -> int:
        return self.surface.frames_drawn if shiboken6.isValid(self.surface) else 0

    def set_head(self, head: Head) -> None:
        if shiboken6.isValid(self.surface):
            self.surface.set_head(head)

    def set_frame(self, weights: list[np.ndarray], methods: list[str]) -> bool:
        """Weights [shape=(J,)] of each head and the method each shows; True if it will repaint."""
        return shiboken6.isValid(self.surface) and self.surface.set_frame(weights, methods)

    def prepare(self, weights: list[np.ndarray]) -> None:
        """Blend the meshes for the next ``set_frame`` now (see ``HeadSurface.prepare``)."""
        if shiboken6.isValid(self.surface):
            self.surface.prepare(weights)

    def grab_frame(self) -> QImage:
        """The head view's pixels as drawn now (``QWidget.grab`` cannot see a GL window)."""
        return self.surface.grab_image() if shiboken6.isValid(self.surface) else QImage()

    def release_gl(self) -> None:
        """Free every GL object while the GL window's context still exists, then the GL window.

        The window goes now, not whenever Python finalises it: the container owns it in C++ and
        the wrapper in Python, and at interpreter exit that order is not defined (it crashed on
        exit when the main window was not deleted before ``QApplication``).
        """
        if not shiboken6.isValid(self.surface):
            return
        self.surface.shutdown()
        shiboken6.delete(self.container)
