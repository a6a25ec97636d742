"""The head renderer: draws one head, or several side by side, into any framebuffer.

Everything is uploaded once (mesh, occlusion, and for the GPU path all deltas); per frame only
the weight vector of each head changes. The same object serves the off-screen renderer and
the GUI, which hands it the framebuffer of its ``QOpenGLWindow`` (``ui/head_surface.py``).

Its parts: :mod:`.gl_objects` (programs, buffers, the GPU path's textures), :mod:`.shading`
(shader sources, shading per material kind), :mod:`.screen_bounds` (the face box the camera
frames, the pixels a head can cover) and :mod:`.labels`; this module draws with them.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Sequence
from typing import NamedTuple

import moderngl
import numpy as np

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.errors import ParameterError, RenderError
from lipsync_studio.render.camera import OrbitCamera
from lipsync_studio.render.gl_objects import BLEND_MODES, MAX_GPU_ACTIVE, HeadGLObjects, write_uniform
from lipsync_studio.render.labels import LabelTextures
from lipsync_studio.render.mesh_buffers import BlendshapeMesh, DrawRange
from lipsync_studio.render.screen_bounds import Region, face_box, head_region, motion_bounds, union
from lipsync_studio.render.shading import (
    EYE_KINDS,
    MODE_EYE,
    MODE_UNIFORM,
    MODE_VERTEX_ALBEDO,
    SURFACE_KINDS,
    mesh_shading,
    shading_of,
)

log = logging.getLogger(__name__)

MAX_HEADS = 4


class _RangeDraw(NamedTuple):
    """One draw call of a frame: a run of the index buffer, its program and material uniforms."""

    program: moderngl.Program
    first: int
    vertices: int
    two_sided: bool
    uniforms: tuple[tuple[moderngl.Uniform, bytes], ...]


class HeadRenderer:
    """Draws ``heads`` copies of one Head side by side, each with its own weights and label.

    Parameters
    ----------
    ctx : moderngl.Context, current context (standalone EGL or the widget's)
    head : Head
    config : RenderConfig, background colours and field of view (size and samples: the target's)
    heads : int, how many copies side by side (1..4)
    blend : str, ``"cpu"`` or ``"gpu"`` (see ``BLEND_MODES``)
    mesh : BlendshapeMesh of ``head`` to share with another renderer (built here when None; it
        holds no per-renderer state, and building it is most of a renderer's set-up time)

    Attributes
    ----------
    camera : OrbitCamera, shared by every copy; framed on the face
    drawn_region : (x, y, width, height), see the property
    """

    def __init__(
        self,
        ctx: moderngl.Context,
        head: Head,
        *,
        config: RenderConfig | None = None,
        heads: int = 1,
        blend: str = "cpu",
        mesh: BlendshapeMesh | None = None,
    ) -> None:
        if not 1 <= heads <= MAX_HEADS:
            raise ParameterError(f"heads must be 1..{MAX_HEADS}, got {heads}")
        if blend not in BLEND_MODES:
            raise ParameterError(f"blend must be one of {', '.join(BLEND_MODES)}, got {blend!r}")
        if blend == "gpu" and head.n_blendshapes > MAX_GPU_ACTIVE:
            raise ParameterError(
                f"{head.name}: {head.n_blendshapes} blendshapes exceed the GPU "
                f"path's {MAX_GPU_ACTIVE}; use blend='cpu'"
            )
        self.ctx = ctx
        self.head = head
        self.config = config or RenderConfig()
        self.n_heads = heads
        self.blend_mode = blend
        if mesh is not None and mesh.head is not head:
            raise ParameterError("the shared mesh was built for another head")
        self.mesh = mesh if mesh is not None else BlendshapeMesh(head)
        lower, upper = face_box(head)
        self.camera = OrbitCamera.framing(lower, upper, fov_degrees=self.config.fov_degrees)
        self._last_weights: list[np.ndarray | None] = [None] * heads
        self._bounds = motion_bounds(self.mesh)
        # Blended positions of the movable vertices (CPU path), for the drawn region.
        self._moved: list[np.ndarray | None] = [None] * heads
        # What the last frame drew where, for drawn_region: worked out only when asked (the edge
        # filter asks, the GUI does not), from the camera and meshes as they were drawn.
        self._drawn: list[tuple[OrbitCamera, Region, np.ndarray | None, np.ndarray | None]] = []
        self._background_cache: tuple[tuple[object, ...], moderngl.Framebuffer] | None = None
        try:
            self._gl = HeadGLObjects(ctx, self.mesh, heads=heads, blend=blend)
        except moderngl.Error as exc:
            raise RenderError(f"could not set up drawing for head {head.name!r}: {exc}") from exc
        self.labels = LabelTextures(ctx)
        self._vertex_shading = mesh_shading(self.mesh)
        self._range_draws = {r: self._range_draw(r) for r in self.mesh.ranges}
        eyes, eye_program = self._vertex_shading, self._gl.eye_program
        if eyes.procedural_eyes:
            for name, color in zip(
                ("u_sclera_color", "u_iris_color", "u_pupil_color"), eyes.eye_colors, strict=True
            ):
                eye_program[name] = color
            eye_program["u_pupil_radius"] = eyes.pupil_radius

    def _mode(self, kind: str) -> int:
        if kind in SURFACE_KINDS:
            return MODE_VERTEX_ALBEDO
        if kind in EYE_KINDS and self._vertex_shading.procedural_eyes:
            return MODE_EYE
        return MODE_UNIFORM

    def _range_draw(self, r: DrawRange) -> _RangeDraw:
        """What drawing range ``r`` takes: its program and its material's uniforms, packed once."""
        material = self.head.materials[r.material]
        mode = self._mode(material.kind)
        program = self._gl.eye_program if mode == MODE_EYE else self._gl.program
        shading = shading_of(material.kind)
        values: dict[str, tuple[float, ...]] = {
            "u_uniform_albedo": (float(mode == MODE_UNIFORM),),
            "u_albedo": tuple(float(c) for c in material.color),
            "u_specular": (shading.specular,),
            "u_shininess": (shading.shininess,),
            "u_wrap": (shading.wrap,),
            "u_exposure": (shading.exposure,),
        }
        uniforms = []
        for name, value in values.items():
            uniform = program.get(name, None)
            # a uniform the program does not use is compiled out (the eyes' albedo)
            if isinstance(uniform, moderngl.Uniform):
                uniforms.append((uniform, np.asarray(value, np.float32).tobytes()))
        return _RangeDraw(program, r.first, r.count, r.two_sided, tuple(uniforms))

    def set_weights(self, slot: int, weights: np.ndarray) -> None:
        """Weights (J,) of head ``slot``; recomputes and uploads the mesh only if they changed."""
        w = np.asarray(weights, dtype=np.float32).reshape(-1)
        if w.shape[0] != self.head.n_blendshapes:
            raise ParameterError(
                f"head {self.head.name!r} has {self.head.n_blendshapes} "
                f"blendshapes, got {w.shape[0]} weights for head {slot}"
            )
        last = self._last_weights[slot]
        if last is not None and np.array_equal(last, w):
            return
        self._last_weights[slot] = w.copy()
        if self.blend_mode == "cpu":
            # The vertex shader normalises, so the CPU skips it.
            positions, normals = self.mesh.deform(w, unit=False)
            self._moved[slot] = positions[self._bounds.movable]
            self._gl.write_mesh(slot, positions, normals)

    def draw(
        self,
        framebuffer: moderngl.Framebuffer,
        weights: Sequence[np.ndarray] | None = None,
        *,
        labels: Sequence[str] | None = None,
        viewport: Region | None = None,
        slots: Sequence[int] | None = None,
    ) -> None:
        """Draw the background and every head into ``framebuffer``.

        Parameters
        ----------
        framebuffer : moderngl.Framebuffer, e.g. an off-screen target or the widget's default one
        weights : list of np.ndarray [shape=(J,)], one per head; None keeps the last ones
        labels : list of str, one per head (empty strings draw nothing); None for no labels
        viewport : (x, y, width, height) in pixels, bottom-left origin; all of it if None
        slots : heads to redraw, each in its own part of ``viewport`` with its background and
            label, leaving the rest of a persistent framebuffer as it was; None draws them all
        """
        ctx = self.ctx
        if weights is not None:
            if len(weights) != self.n_heads:
                raise ParameterError(
                    f"renderer draws {self.n_heads} heads, got {len(weights)} weight vectors"
                )
            for slot, w in enumerate(weights):
                self.set_weights(slot, w)
        if labels is not None and len(labels) != self.n_heads:
            raise ParameterError(f"renderer draws {self.n_heads} heads, got {len(labels)} labels")
        x, y, width, height = viewport if viewport is not None else (0, 0, *framebuffer.size)
        if slots is not None:
            self._draw_slots(framebuffer, (x, y, width, height), slots, labels)
            return
        framebuffer.use()
        ctx.viewport = (x, y, width, height)
        ctx.scissor = (x, y, width, height)
        framebuffer.clear(0.0, 0.0, 0.0, 1.0, depth=1.0, viewport=(x, y, width, height))
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
        self._draw_background(framebuffer, (x, y, width, height))
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        ctx.front_face = "ccw"
        ctx.cull_face = "back"
        drawn = []
        for slot in range(self.n_heads):
            sub = slot_viewport((x, y, width, height), self.n_heads, slot)
            ctx.viewport = sub
            self._draw_head(slot, sub[2] / max(sub[3], 1))
            drawn.append(self._drawn_head(slot, sub))
        self._drawn = drawn
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        if labels is not None:
            for slot, text in enumerate(labels):
                if text:
                    self._draw_label(text, slot_viewport((x, y, width, height), self.n_heads, slot))
        ctx.scissor = None

    def _draw_slots(
        self,
        framebuffer: moderngl.Framebuffer,
        viewport: Region,
        slots: Sequence[int],
        labels: Sequence[str] | None,
    ) -> None:
        """Redraw only ``slots``: each one's part of the viewport is cleared and drawn whole."""
        ctx = self.ctx
        framebuffer.use()
        drawn = []
        for slot in slots:
            if not 0 <= slot < self.n_heads:
                raise ParameterError(f"slot {slot} is not one of this renderer's {self.n_heads} heads")
            sub = slot_viewport(viewport, self.n_heads, slot)
            ctx.scissor = sub
            framebuffer.clear(0.0, 0.0, 0.0, 1.0, depth=1.0, viewport=sub)
            ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE | moderngl.BLEND)
            # The gradient and its vignette span the whole viewport, as when all are drawn.
            ctx.viewport = viewport
            self._draw_gradient()
            ctx.viewport = sub
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.depth_func = "<"
            ctx.front_face = "ccw"
            ctx.cull_face = "back"
            self._draw_head(slot, sub[2] / max(sub[3], 1))
            drawn.append(self._drawn_head(slot, sub))
            ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
            if labels is not None and labels[slot]:
                self._draw_label(labels[slot], sub)
        self._drawn = drawn
        ctx.scissor = None

    def _draw_background(self, framebuffer: moderngl.Framebuffer, viewport: Region) -> None:
        """The gradient: drawn once into a texture and copied, when the frame allows a copy.

        On llvmpipe a copy is about a tenth of the full-screen gradient shader's cost
        (docs/measurements.md). A copy needs a single-sample target filled from its origin;
        otherwise (an MSAA target, a viewport inside the framebuffer) the gradient is drawn.
        """
        cfg, ctx = self.config, self.ctx
        size = (int(framebuffer.size[0]), int(framebuffer.size[1]))
        whole = viewport == (0, 0, *size)
        if not (whole and framebuffer.samples == 0):
            self._draw_gradient()
            return
        key = (size, cfg.background_top, cfg.background_bottom)
        if self._background_cache is None or self._background_cache[0] != key:
            self._release_background_cache()
            cached = ctx.framebuffer(color_attachments=[ctx.texture(size, 4)])
            cached.use()
            self._draw_gradient()
            self._background_cache = (key, cached)
        ctx.copy_framebuffer(framebuffer, self._background_cache[1])
        framebuffer.use()
        ctx.viewport = viewport

    def _draw_gradient(self) -> None:
        """The background shader over the current viewport (and scissor)."""
        self._gl.background["u_top"] = self.config.background_top
        self._gl.background["u_bottom"] = self.config.background_bottom
        self._gl.background_vao.render(moderngl.TRIANGLES, vertices=3)

    def _release_background_cache(self) -> None:
        if self._background_cache is not None:
            cached = self._background_cache[1]
            for attachment in cached.color_attachments:
                attachment.release()
            cached.release()
            self._background_cache = None

    def _drawn_head(
        self, slot: int, viewport: Region
    ) -> tuple[OrbitCamera, Region, np.ndarray | None, np.ndarray | None]:
        # set_weights replaces these arrays, never writes into them, and the camera is copied:
        # the region can be worked out after the next set_weights or orbit.
        return (copy.copy(self.camera), viewport, self._last_weights[slot], self._moved[slot])

    @property
    def drawn_region(self) -> Region:
        """(x, y, width, height), pixels of the last frame the heads may cover (bottom-left
        origin); outside it lies only background, which the edge filter can skip."""
        return union(
            [
                head_region(camera, viewport, self._bounds, weights=weights, moved=moved)
                for camera, viewport, weights, moved in self._drawn
            ]
        )

    def _draw_head(self, slot: int, aspect: float) -> None:
        view, projection = self.camera.matrices(aspect)
        for program in (self._gl.program, self._gl.eye_program):
            write_uniform(program, "u_view", view.T)
            write_uniform(program, "u_projection", projection.T)
        if self.blend_mode == "gpu":
            self._gl.use_weights(self._last_weights[slot])
        vaos = self._gl.vaos[slot]
        for r in self.mesh.ranges:
            draw = self._range_draws[r]
            for uniform, value in draw.uniforms:
                uniform.write(value)
            if draw.two_sided:
                self.ctx.disable(moderngl.CULL_FACE)
            else:
                self.ctx.enable(moderngl.CULL_FACE)
            vaos[draw.program].render(moderngl.TRIANGLES, vertices=draw.vertices, first=draw.first)

    def _draw_label(self, text: str, viewport: Region) -> None:
        x, y, width, height = viewport
        box = int(np.clip(height * 0.06, 18, 64))
        texture = self.labels.get(text, box)
        tw, th = texture.size
        tw = min(tw, width)
        # Top centre of this head's viewport, a little below the edge.
        margin = int(box * 0.5)
        px0 = x + (width - tw) // 2
        py1 = y + height - margin
        self.ctx.viewport = (px0, py1 - th, tw, th)
        self.ctx.enable(moderngl.BLEND)
        self.ctx.blend_func = moderngl.ONE, moderngl.ONE_MINUS_SRC_ALPHA
        texture.use(0)
        self._gl.label["u_text"] = 0
        self._gl.label["u_rect"] = (-1.0, -1.0, 1.0, 1.0)
        self._gl.label_vao.render(moderngl.TRIANGLE_STRIP, vertices=4)
        self.ctx.disable(moderngl.BLEND)
        self.ctx.viewport = viewport

    def release(self) -> None:
        """Free every GL object this renderer made (call with its context current)."""
        self.labels.release()
        self._release_background_cache()
        self._gl.release()


def prepare_mesh(head: Head) -> BlendshapeMesh:
    """The CPU-side mesh of ``head`` with its screen bounds computed: all of a renderer's set-up
    that needs no GL, for a thread to do ahead (pass the result as ``HeadRenderer(mesh=...)``)."""
    mesh = BlendshapeMesh(head)
    motion_bounds(mesh)
    mesh_shading(mesh)
    return mesh


def slot_viewport(viewport: Region, n: int, slot: int) -> Region:
    """(x, y, width, height) of head ``slot`` of ``n`` side by side in ``viewport``; the last one
    takes any rounding slack."""
    x, y, width, height = viewport
    left = x + (width * slot) // n
    right = x + (width * (slot + 1)) // n
    return (left, y, right - left, height)
