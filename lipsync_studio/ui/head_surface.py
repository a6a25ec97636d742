"""The GL window that draws the heads: one moderngl ``HeadRenderer`` per layout (1 to 3 heads
side by side), camera under the mouse, files dropped on it. ``head_view.HeadView`` embeds it in
the main window and says why it is a window, not a widget.

The moderngl context wraps the GL window's own context (made in ``initializeGL``); every
``paintGL`` draws into ``ctx.detect_framebuffer(defaultFramebufferObject())`` because Qt may
recreate that framebuffer on resize. Mouse: left drag orbits, right or middle drag pans,
the wheel zooms, a double click resets the camera.

A head's CPU-side mesh (triangles, normals, occlusion) is built by an executor the surface owns
and shuts down in ``shutdown``.
"""

from __future__ import annotations

import logging
from concurrent.futures import Future, ThreadPoolExecutor
from typing import NamedTuple

import moderngl
import numpy as np
from PySide6.QtCore import QPointF, Qt, QTimer, Signal
from PySide6.QtGui import QImage, QMouseEvent, QSurfaceFormat, QWheelEvent
from PySide6.QtOpenGL import QOpenGLWindow

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.errors import LipsyncError
from lipsync_studio.render.camera import OrbitCamera
from lipsync_studio.render.level_of_detail import coarse_head
from lipsync_studio.render.mesh_buffers import BlendshapeMesh
from lipsync_studio.render.renderer import MAX_HEADS, HeadRenderer, prepare_mesh
from lipsync_studio.ui.compare_canvas import CompareCanvas, canvas_for, draw_compare
from lipsync_studio.ui.drops import catch_drops

logger = logging.getLogger(__name__)

LABELS: dict[str, str] = {
    "conventional": "Conventional",
    "proposed": "Proposed",
    "trajectory": "Trajectory",
    "truth": "Ground truth",
    "live": "Live",
}

MESH_POLL_MS = 20
"""How often the GL window checks whether the mesh is built, before building its renderers."""
MAX_PREBUILT = 3
"""Renderers for 1..MAX_PREBUILT heads side by side are built ahead of their first use."""
WARM_UP_SIZE = 64
"""Pixels a side of the off-screen target each renderer draws once into when it is built."""
RENDER_SAMPLES = 0
"""MSAA samples of the surface: llvmpipe draws 0 samples far faster than 4; the edges are
smoothed by the canvas instead (``compare_canvas``)."""


class LayoutMeshes(NamedTuple):
    """A head's CPU-side meshes: ``whole`` for one head, ``side_by_side`` for Compare mode, where
    each head is small enough that a coarser copy (``render.level_of_detail``) looks the same
    and draws in about three quarters of the time."""

    whole: BlendshapeMesh
    side_by_side: BlendshapeMesh


def layout_meshes(head: Head) -> LayoutMeshes:
    """Both meshes of ``head``, built off the GUI thread."""
    return LayoutMeshes(prepare_mesh(head), prepare_mesh(coarse_head(head)))


def default_surface_format() -> QSurfaceFormat:
    """OpenGL 3.3 core, which the renderer's shaders need; set before the QApplication exists."""
    fmt = QSurfaceFormat()
    fmt.setVersion(3, 3)
    fmt.setProfile(QSurfaceFormat.OpenGLContextProfile.CoreProfile)
    fmt.setDepthBufferSize(24)
    fmt.setSamples(RENDER_SAMPLES)
    fmt.setSwapInterval(0)
    return fmt


class HeadSurface(QOpenGLWindow):
    """The GL window: draws one head per shown method, side by side, each with its label.

    Signals
    -------
    frameDrawn() : every head shows a newer frame than before (the app's --screenshot waits for it)
    glFailed(str) : the GL context or the renderer could not be made
    filesDropped(list) : local file paths dropped on the head area
    """

    frameDrawn = Signal()
    glFailed = Signal(str)
    filesDropped = Signal(list)

    def __init__(self) -> None:
        super().__init__()
        self.ctx: moderngl.Context | None = None
        self.head: Head | None = None
        self._renderers: dict[int, HeadRenderer] = {}
        self._weights: list[np.ndarray] = []
        self._labels: list[str] = []
        self._camera: OrbitCamera | None = None
        self._drag: tuple[Qt.MouseButton, QPointF] | None = None
        self.frames_drawn = 0
        """Paints after which every head shows a newer ``set_frame`` than before (frameDrawn)."""
        self.head_draws = 0
        """Heads drawn, one count per head (several per paint when all are drawn at once)."""
        self._mesh: Future[LayoutMeshes] | None = None
        self._mesh_builder: ThreadPoolExecutor | None = ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="lipsync-mesh"
        )
        # Several heads are drawn into a persistent canvas at a reduced scale, which each paint
        # shows whole: only the heads whose weights changed are drawn again, all in one paint
        # (each paint also costs a swap and a blit, so one head a paint costs more CPU a frame
        # of three heads; docs/gui-performance.md).
        self._canvas: CompareCanvas | None = None
        self._canvas_heads = 0
        self._pending: list[int] = []
        """Heads whose weights changed since they were last drawn, oldest first."""
        self._generation = 0
        self._slot_generation: list[int] = []
        """For each head, the generation of ``set_frame`` whose weights it shows."""
        self._pending_generation: dict[int, int] = {}
        self._shown_generation = 0
        self._drops = catch_drops(self)
        self._drops.dropped.connect(self.filesDropped)

    # -- what to draw (main thread) ------------------------------------------------------------
    def set_head(self, head: Head) -> None:
        """Show another head; its CPU-side mesh is built on a thread now, renderers after."""
        self.head = head
        self._camera = None
        self._drop_renderers()
        self._weights, self._labels = [], []
        if self._mesh_builder is None:
            return  # released: the window is closing
        self._mesh = self._mesh_builder.submit(layout_meshes, head)
        if self.ctx is not None and self.context() is not None:
            self._prebuild()
        self.update()

    def prepare(self, weights: list[np.ndarray]) -> None:
        """Blend and upload the meshes for these weights now, so that the paint that shows them
        (``set_frame``) has only drawing left: the two halves then fit in separate event-loop
        turns (blending three heads is tens of ms of numpy, drawing them as much again on
        llvmpipe)."""
        weights = weights[:MAX_HEADS]
        if self.ctx is None or self.context() is None or not weights:
            return
        self.makeCurrent()
        try:
            renderer = self._renderer(len(weights))
            if renderer is not None:
                for slot, w in enumerate(weights):
                    renderer.set_weights(slot, w)
        except LipsyncError as exc:
            self.glFailed.emit(str(exc))
        finally:
            self.doneCurrent()

    @property
    def weights(self) -> list[np.ndarray]:
        """Weights [shape=(J,)] of each head drawn (or about to be)."""
        return list(self._weights)

    @property
    def labels(self) -> list[str]:
        """The label over each head drawn (or about to be)."""
        return list(self._labels)

    def set_frame(self, weights: list[np.ndarray], methods: list[str]) -> bool:
        """Weights [shape=(J,)] of each head to draw, and the method each shows.

        Repaints only when something changed: a paused playhead or a re-solve that left this
        frame alone costs nothing. Returns whether a repaint was asked for.
        """
        new = [np.asarray(w) for w in weights[:MAX_HEADS]]
        labels = [LABELS.get(m, m) for m in methods[: len(new)]]
        layout_same = labels == self._labels and len(new) == len(self._weights)
        changed = [
            slot
            for slot, w in enumerate(new)
            if not layout_same or not np.array_equal(w, self._weights[slot])
        ]
        if not changed:
            return False
        self._weights, self._labels = new, labels
        self._generation += 1
        if not layout_same:
            self._slot_generation = [0] * len(new)
            self._pending = []
            self._pending_generation = {}
        self._mark(changed)
        # The meshes are blended in the paint, not here: the playhead moves more often than
        # heads are drawn, and a blend per move would be work no paint shows.
        self.update()
        return True

    def _mark(self, slots: list[int]) -> None:
        """Heads ``slots`` need drawing for the current generation; the others already show it."""
        for slot in slots:
            self._pending_generation[slot] = self._generation
            if slot not in self._pending:
                self._pending.append(slot)
        for slot in range(len(self._slot_generation)):
            if slot not in self._pending:
                self._slot_generation[slot] = self._generation

    def _redraw_all(self) -> None:
        """The camera or the view's size changed: every head is drawn again, in one paint, so
        that they never show different views."""
        if self._weights:
            self._generation += 1
            self._mark(list(range(len(self._weights))))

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
        """Build the one-, two- and three-head renderers in later event-loop turns, one per turn,
        once the mesh is built, drawing each once off screen: then neither the first frame of a
        conversion nor the Compare toggle stalls, and start-up is not one long freeze. llvmpipe
        compiles a shader variant at its first draw, not when the program is linked. The mesh
        (most of a renderer's set-up) is built on a thread and shared by all three."""
        head = self.head
        QTimer.singleShot(0, lambda: self._warm_later(1, head))

    def _warm_later(self, n: int, head: Head | None) -> None:
        if head is not self.head or self.ctx is None or self.context() is None:
            return
        if self._mesh is not None and not self._mesh.done():
            QTimer.singleShot(MESH_POLL_MS, lambda: self._warm_later(n, head))
            return
        if n < MAX_PREBUILT:
            QTimer.singleShot(0, lambda: self._warm_later(n + 1, head))
        if n in self._renderers:
            return
        self.makeCurrent()
        try:
            self._warm(n)
        finally:
            self.doneCurrent()

    def _warm(self, n: int) -> None:
        """Build the ``n``-head renderer and draw it once into a small target (context current)."""
        if self.ctx is None or self.head is None:
            return
        size = (WARM_UP_SIZE, WARM_UP_SIZE)
        colour = self.ctx.renderbuffer(size, 4)
        depth = self.ctx.depth_renderbuffer(size)
        target = self.ctx.framebuffer(color_attachments=[colour], depth_attachment=depth)
        neutral = np.zeros(self.head.n_blendshapes, dtype=np.float32)
        try:
            renderer = self._renderer(n)
            if renderer is not None:
                renderer.draw(target, [neutral] * n, labels=[LABELS["proposed"]] * n)
            gl = self.context()
            if renderer is not None and n == 1 and self._canvas is None and gl is not None:
                # The one-head canvas too, drawn once now: its programs compile at their first
                # draw, which would otherwise be the first clip's first frame, over the 50 ms
                # the window keeps to (docs/gui-performance.md).
                window = self._pixels()
                self._canvas, self._canvas_heads = canvas_for(self.ctx, window, 1), 1
                self._canvas.draw(renderer, [0])
                # shown onto a target of the window's size, as a paint shows it
                shown = self.ctx.framebuffer(color_attachments=[self.ctx.renderbuffer(window, 4)])
                try:
                    self._canvas.show(gl, shown, [LABELS["proposed"]])
                finally:
                    shown.color_attachments[0].release()
                    shown.release()
            self.ctx.finish()
        except LipsyncError as exc:
            self.glFailed.emit(str(exc))
        finally:
            for obj in (target, colour, depth):
                obj.release()

    def _renderer(self, n: int) -> HeadRenderer | None:
        if self.ctx is None or self.head is None:
            return None
        renderer = self._renderers.get(n)
        if renderer is None:
            try:
                shared = self._shared_mesh(n)
                if shared is None:
                    return None
                renderer = HeadRenderer(
                    self.ctx, shared.head, config=RenderConfig(samples=RENDER_SAMPLES), heads=n, mesh=shared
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

    def _shared_mesh(self, n: int) -> BlendshapeMesh | None:
        """The current head's mesh for ``n`` heads side by side, from the builder thread (waits
        if it is not done yet)."""
        if self._mesh is None:
            return None
        try:
            meshes = self._mesh.result()
        except LipsyncError as exc:
            self.glFailed.emit(str(exc))
            self._mesh = None
            return None
        if meshes.whole.head is not self.head:
            return None
        return meshes.whole if n == 1 else meshes.side_by_side

    def paintGL(self) -> None:
        if self.ctx is None:
            return
        ratio = self.devicePixelRatio()
        viewport = (0, 0, round(self.width() * ratio), round(self.height() * ratio))
        # moderngl sizes a detected default framebuffer from the current GL viewport, which the
        # last draw (a head's part, a warm-up target) may have left smaller than the window.
        self.ctx.viewport = viewport
        fbo = self.ctx.detect_framebuffer(self.defaultFramebufferObject())
        if not self._weights or self.head is None:
            fbo.use()
            self.ctx.viewport = viewport
            fbo.clear(0.12, 0.13, 0.15, 1.0)
            return
        renderer = self._renderer(len(self._weights))
        if renderer is None:
            return
        try:
            self._draw_changed_heads(renderer, fbo, viewport)
        except (LipsyncError, moderngl.Error) as exc:
            self.glFailed.emit(str(exc))
            return
        shown = min(self._slot_generation, default=0)
        if shown > self._shown_generation:
            self._shown_generation = shown
            self.frames_drawn += 1
            self.frameDrawn.emit()

    def _draw_changed_heads(
        self, renderer: HeadRenderer, fbo: moderngl.Framebuffer, viewport: tuple[int, int, int, int]
    ) -> None:
        """Draw the heads whose weights changed into the canvas (``compare_canvas``), then show
        the canvas."""
        assert self.ctx is not None
        gl = self.context()
        assert gl is not None
        size = (viewport[2], viewport[3])
        canvas = self._canvas
        if canvas is None or not canvas.fits(size) or self._canvas_heads != renderer.n_heads:
            self._release_canvas()
            canvas = self._canvas = canvas_for(self.ctx, size, renderer.n_heads)
            self._canvas_heads = renderer.n_heads
            self._redraw_all()
        for slot in self._pending:
            renderer.set_weights(slot, self._weights[slot])
            canvas.draw(renderer, [slot])
            self._slot_generation[slot] = self._pending_generation.pop(slot, self._generation)
            self.head_draws += 1
        self._pending.clear()
        canvas.show(gl, fbo, self._labels)

    def grab_image(self) -> QImage:
        """The current frame [every head at its current weights], drawn again off screen as the
        window draws it (several heads through a ``CompareCanvas``).

        ``grabFramebuffer`` reads the back buffer, which after a swap holds an older frame (Qt
        says so for NoPartialUpdate windows; here it showed one head in Compare mode).
        """
        gl = self.context()
        if self.ctx is None or gl is None or self.head is None or not self._weights:
            return self.grabFramebuffer()
        ratio, size = self.devicePixelRatio(), self._pixels()
        self.makeCurrent()
        colour = self.ctx.renderbuffer(size, 4)
        depth = self.ctx.depth_renderbuffer(size)
        target = self.ctx.framebuffer(color_attachments=[colour], depth_attachment=depth)
        try:
            renderer = self._renderer(len(self._weights))
            if renderer is None:
                return QImage()
            draw_compare(self.ctx, gl, renderer, target, self._weights, self._labels)
            pixels = np.frombuffer(target.read(components=4, alignment=1), np.uint8)
        finally:
            for obj in (target, colour, depth):
                obj.release()
            self.doneCurrent()
        rows = np.ascontiguousarray(pixels.reshape(size[1], size[0], 4)[::-1])
        image = QImage(rows.data, size[0], size[1], 4 * size[0], QImage.Format.Format_RGBA8888).copy()
        image.setDevicePixelRatio(ratio)
        return image

    def _pixels(self) -> tuple[int, int]:
        """The window's size in device pixels."""
        ratio = self.devicePixelRatio()
        return (max(round(self.width() * ratio), 1), max(round(self.height() * ratio), 1))

    def _release_canvas(self) -> None:
        if self._canvas is not None:
            self._canvas.release()
            self._canvas = None

    def _drop_renderers(self) -> None:
        if not self._renderers:
            return
        if self.ctx is not None and self.context() is not None:
            self.makeCurrent()
            for r in self._renderers.values():
                r.release()
            self.doneCurrent()
        self._renderers.clear()

    def shutdown(self) -> None:
        """Free the GL objects and end the mesh builder (a mesh still being built is dropped, not
        waited for); the surface draws no new head after this."""
        self.release_gl()
        if self._mesh_builder is not None:
            self._mesh_builder.shutdown(wait=False, cancel_futures=True)
            self._mesh_builder = None

    def release_gl(self) -> None:
        """Free every GL object while the widget's context still exists."""
        self._drop_renderers()
        if self._canvas is not None and self.ctx is not None and self.context() is not None:
            self.makeCurrent()
            self._release_canvas()
            self.doneCurrent()
        self._canvas = None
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
        self._redraw_all()
        self.update()

    def mouseReleaseEvent(self, event: QMouseEvent) -> None:
        self._drag = None

    def mouseDoubleClickEvent(self, event: QMouseEvent) -> None:
        if self._camera is not None:
            self._camera.reset()
            self._redraw_all()
            self.update()

    def wheelEvent(self, event: QWheelEvent) -> None:
        if self._camera is not None:
            self._camera.zoom_by(float(1.0015 ** event.angleDelta().y()))
            self._redraw_all()
            self.update()
