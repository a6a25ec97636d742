"""The head renderer: draws one head, or several side by side, into any framebuffer.

Everything is uploaded once (mesh, occlusion, and for the GPU path all deltas); per frame only
the weight vector of each head changes. The same object serves the off-screen renderer and
the GUI, which hands it ``ctx.detect_framebuffer(widget.defaultFramebufferObject())``.
"""

from __future__ import annotations

import logging
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources

import moderngl
import numpy as np
import scipy.spatial

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.errors import ParameterError, RenderError
from lipsync_studio.render.camera import OrbitCamera
from lipsync_studio.render.labels import LabelTextures
from lipsync_studio.render.mesh_buffers import BlendshapeMesh

log = logging.getLogger(__name__)

BLEND_MODES: tuple[str, ...] = ("cpu", "gpu")
"""Where blendshapes are blended: numpy (the default, see render/bench.py) or the vertex shader."""

MAX_GPU_ACTIVE = 256
"""Size of the active-shape uniform arrays in ``head_gpu_blend.vert``."""

MAX_HEADS = 4


@dataclass(frozen=True)
class Shading:
    """Blinn-Phong parameters of one material kind."""

    specular: float
    shininess: float
    wrap: float
    exposure: float = 1.0
    """Light reaching the surface: below 1 inside the mouth, where the lips shade it."""


SHADING: dict[str, Shading] = {
    "skin": Shading(0.10, 20.0, 0.35),
    "lips": Shading(0.22, 36.0, 0.30),
    "teeth": Shading(0.30, 60.0, 0.15, 0.85),
    "gums": Shading(0.25, 40.0, 0.25, 0.5),
    "tongue": Shading(0.28, 40.0, 0.25, 0.5),
    "mouth": Shading(0.05, 10.0, 0.30, 0.4),
    "sclera": Shading(0.35, 80.0, 0.20),
    "iris": Shading(0.45, 90.0, 0.10),
    "pupil": Shading(0.55, 110.0, 0.0),
    "lashes": Shading(0.02, 8.0, 0.50),
    "brows": Shading(0.02, 8.0, 0.50),
}
"""Shading by material kind; a kind not listed is shaded as skin."""


def shader_source(name: str) -> str:
    """Text of ``render/shaders/<name>``."""
    return resources.files("lipsync_studio.render").joinpath("shaders", name).read_text("utf-8")


def vertex_shader_source(name: str) -> str:
    """A head vertex shader with the shared lighting code (GLSL has no #include) in front."""
    return "#version 330 core\n" + shader_source("lighting.glsl") + shader_source(name)


def face_box(head: Head) -> tuple[np.ndarray, np.ndarray]:
    """The box to frame: the 68 landmarks (brows to chin) with a margin, clipped to the mesh.

    Returns
    -------
    (lower, upper) : each np.ndarray [shape=(3,)]
    """
    landmarks = head.neutral[head.landmark_vertices].astype(np.float64)
    lo, hi = landmarks.min(axis=0), landmarks.max(axis=0)
    centre, half = (lo + hi) / 2.0, (hi - lo) / 2.0
    # Room for the forehead above the brows and a little air around the jaw.
    half = half * np.array([1.12, 1.0, 1.0])
    lower = centre - half
    upper = centre + half
    upper[1] += 0.22 * (hi[1] - lo[1])
    lower[1] -= 0.08 * (hi[1] - lo[1])
    mesh_lo, mesh_hi = head.neutral.min(axis=0), head.neutral.max(axis=0)
    return np.maximum(lower, mesh_lo), np.minimum(upper, mesh_hi)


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
    drawn_region : (x, y, width, height), pixels of the last frame the heads may cover (bottom-left
        origin); outside it lies only background, which the edge filter can skip
    """

    def __init__(self, ctx: moderngl.Context, head: Head, *, config: RenderConfig | None = None,
                 heads: int = 1, blend: str = "cpu", mesh: BlendshapeMesh | None = None) -> None:
        if not 1 <= heads <= MAX_HEADS:
            raise ParameterError(f"heads must be 1..{MAX_HEADS}, got {heads}")
        if blend not in BLEND_MODES:
            raise ParameterError(f"blend must be one of {', '.join(BLEND_MODES)}, got {blend!r}")
        if blend == "gpu" and head.n_blendshapes > MAX_GPU_ACTIVE:
            raise ParameterError(f"{head.name}: {head.n_blendshapes} blendshapes exceed the GPU "
                                 f"path's {MAX_GPU_ACTIVE}; use blend='cpu'")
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
        # What a head can cover on screen: the projection of the neutral's convex hull (the
        # vertices no shape moves lie inside it) and of the vertices some shape moves, as blended
        # (CPU path). The GPU path has no blended positions on the CPU; it widens the hull by
        # how far the active shapes can move a vertex (largest delta of each, times |b_j|).
        # Only vertices of drawn triangles count (heads carry hidden shells and loose vertices).
        self._movable, self._reach, self._outline = _motion_bounds(self.mesh)
        self._moved: list[np.ndarray | None] = [None] * heads
        self.drawn_region: tuple[int, int, int, int] = (0, 0, 0, 0)
        self._background_cache: tuple[tuple[object, ...], moderngl.Framebuffer] | None = None
        try:
            self._build()
        except moderngl.Error as exc:
            raise RenderError(f"could not set up drawing for head {head.name!r}: {exc}") from exc
        self.labels = LabelTextures(ctx)

    def _build(self) -> None:
        ctx, mesh, head = self.ctx, self.mesh, self.head
        self._background = ctx.program(vertex_shader=shader_source("background.vert"),
                                       fragment_shader=shader_source("background.frag"))
        self._background_vao = ctx.vertex_array(self._background, [])
        self._label = ctx.program(vertex_shader=shader_source("label.vert"),
                                  fragment_shader=shader_source("label.frag"))
        self._label_vao = ctx.vertex_array(self._label, [])
        fragment = shader_source("head.frag")
        self._index = ctx.buffer(mesh.indices.tobytes())
        self._occlusion = ctx.buffer(mesh.occlusion.tobytes())
        self._buffers: list[moderngl.Buffer] = []
        self._vaos: list[moderngl.VertexArray] = []
        if self.blend_mode == "cpu":
            self._program = ctx.program(vertex_shader=vertex_shader_source("head.vert"),
                                        fragment_shader=fragment)
            n_bytes = head.n_vertices * 12
            for _ in range(self.n_heads):
                positions = ctx.buffer(reserve=n_bytes, dynamic=True)
                normals = ctx.buffer(reserve=n_bytes, dynamic=True)
                self._buffers += [positions, normals]
                self._vaos.append(ctx.vertex_array(self._program, [
                    (positions, "3f", "in_position"), (normals, "3f", "in_normal"),
                    (self._occlusion, "1f", "in_occlusion")], index_buffer=self._index,
                    index_element_size=4))
        else:
            self._program = ctx.program(vertex_shader=vertex_shader_source("head_gpu_blend.vert"),
                                        fragment_shader=fragment)
            self._build_gpu_deltas()
            positions = ctx.buffer(mesh.blend(np.zeros(head.n_blendshapes)).tobytes())
            normals = ctx.buffer(mesh.normals(head.neutral).tobytes())
            self._buffers += [positions, normals]
            vao = ctx.vertex_array(self._program, [
                (positions, "3f", "in_position"), (normals, "3f", "in_normal"),
                (self._occlusion, "1f", "in_occlusion")], index_buffer=self._index,
                index_element_size=4)
            self._vaos = [vao] * self.n_heads

    def _build_gpu_deltas(self) -> None:
        """Upload position deltas and the normal deltas they cause, as RGB32F textures."""
        head, mesh = self.head, self.mesh
        n, j = head.n_vertices, head.n_blendshapes
        base_normals = mesh.normals(head.neutral)
        # Normals are not linear in the weights; blending per-shape normal offsets and
        # renormalising in the fragment shader is the usual approximation.
        normal_deltas = np.stack([mesh.normals(head.neutral + head.deltas[k]) - base_normals
                                  for k in range(j)]) if j else np.zeros((0, n, 3), np.float32)
        width = min(int(self.ctx.info.get("GL_MAX_TEXTURE_SIZE", 8192)), 8192)
        texels = max(j * n, 1)
        rows = -(-texels // width)
        if rows > width:
            raise RenderError(f"{head.name}: {j} blendshapes of {n} vertices do not fit in one "
                              "texture; use blend='cpu'")
        self._delta_textures = []
        for data in (head.deltas, normal_deltas):
            padded = np.zeros((rows * width, 3), dtype=np.float32)
            padded[: j * n] = np.asarray(data, dtype=np.float32).reshape(-1, 3)
            texture = self.ctx.texture((width, rows), 3, padded.tobytes(), dtype="f4")
            texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._delta_textures.append(texture)
        self._program["u_position_deltas"] = 0
        self._program["u_normal_deltas"] = 1
        self._program["u_n_vertices"] = n

    def set_weights(self, slot: int, weights: np.ndarray) -> None:
        """Weights (J,) of head ``slot``; recomputes and uploads the mesh only if they changed."""
        w = np.asarray(weights, dtype=np.float32).reshape(-1)
        if w.shape[0] != self.head.n_blendshapes:
            raise ParameterError(f"head {self.head.name!r} has {self.head.n_blendshapes} "
                                 f"blendshapes, got {w.shape[0]} weights for head {slot}")
        last = self._last_weights[slot]
        if last is not None and np.array_equal(last, w):
            return
        self._last_weights[slot] = w.copy()
        if self.blend_mode == "cpu":
            # The vertex shader normalises, so the CPU skips it.
            positions, normals = self.mesh.deform(w, unit=False)
            self._moved[slot] = positions[self._movable]
            self._buffers[2 * slot].write(positions.tobytes())
            self._buffers[2 * slot + 1].write(normals.tobytes())

    def _upload_gpu_weights(self, slot: int) -> None:
        w = self._last_weights[slot]
        shapes = np.zeros(MAX_GPU_ACTIVE, dtype=np.int32)
        values = np.zeros(MAX_GPU_ACTIVE, dtype=np.float32)
        active = np.flatnonzero(np.abs(w) > 1e-6) if w is not None else np.zeros(0, np.int64)
        shapes[: active.size] = active
        if w is not None:
            values[: active.size] = w[active]
        self._program["u_active"] = int(active.size)
        _write(self._program, "u_shape", shapes)
        _write(self._program, "u_weight", values)

    def draw(self, framebuffer: moderngl.Framebuffer, weights: Sequence[np.ndarray] | None = None,
             *, labels: Sequence[str] | None = None,
             viewport: tuple[int, int, int, int] | None = None,
             slots: Sequence[int] | None = None) -> None:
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
                raise ParameterError(f"renderer draws {self.n_heads} heads, got {len(weights)} "
                                     "weight vectors")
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
        regions = []
        for slot in range(self.n_heads):
            sub = _split(x, y, width, height, self.n_heads, slot)
            ctx.viewport = sub
            self._draw_head(slot, sub[2] / max(sub[3], 1))
            regions.append(self._head_region(slot, sub))
        self.drawn_region = _union(regions)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        if labels is not None:
            for slot, text in enumerate(labels):
                if text:
                    self._draw_label(text, _split(x, y, width, height, self.n_heads, slot))
        ctx.scissor = None

    def _draw_slots(self, framebuffer: moderngl.Framebuffer, viewport: tuple[int, int, int, int],
                    slots: Sequence[int], labels: Sequence[str] | None) -> None:
        """Redraw only ``slots``: each one's part of the viewport is cleared and drawn whole."""
        ctx = self.ctx
        framebuffer.use()
        regions = []
        for slot in slots:
            if not 0 <= slot < self.n_heads:
                raise ParameterError(f"slot {slot} is not one of this renderer's {self.n_heads} heads")
            sub = _split(*viewport, self.n_heads, slot)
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
            regions.append(self._head_region(slot, sub))
            ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
            if labels is not None and labels[slot]:
                self._draw_label(labels[slot], sub)
        self.drawn_region = _union(regions)
        ctx.scissor = None

    def _draw_background(self, framebuffer: moderngl.Framebuffer,
                         viewport: tuple[int, int, int, int]) -> None:
        """The gradient: drawn once into a texture and copied, when the frame allows a copy.

        On llvmpipe the full-screen gradient shader costs ~2 ms a frame at 800x600, a copy
        ~0.2 ms. A copy needs a single-sample target filled from its origin; otherwise (an MSAA
        target, a viewport inside the framebuffer) the gradient is drawn.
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
        self._background["u_top"] = self.config.background_top
        self._background["u_bottom"] = self.config.background_bottom
        self._background_vao.render(moderngl.TRIANGLES, vertices=3)

    def _release_background_cache(self) -> None:
        if self._background_cache is not None:
            cached = self._background_cache[1]
            for attachment in cached.color_attachments:
                attachment.release()
            cached.release()
            self._background_cache = None

    def _head_region(self, slot: int, viewport: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        """Pixels of ``viewport`` that head ``slot`` can cover (x, y, width, height)."""
        x, y, width, height = viewport
        w, moved = self._last_weights[slot], self._moved[slot]
        grow = float(np.abs(w) @ self._reach) if moved is None and w is not None else 0.0
        view, projection = self.camera.matrices(width / max(height, 1))
        to_clip = (projection @ view).astype(np.float32)
        lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
        nearest = np.inf
        for points in (self._outline, moved):
            if points is None or len(points) == 0:
                continue
            # Only x, y and w of clip space: three matrix-vector products, not a full transform.
            clip_w = points @ to_clip[3, :3] + to_clip[3, 3]
            nearest = min(nearest, float(clip_w.min()))
            if nearest <= 1e-6:
                return viewport  # the head reaches the eye: no useful bound
            for axis in (0, 1):
                ndc = (points @ to_clip[axis, :3] + to_clip[axis, 3]) / clip_w
                lo[axis] = min(lo[axis], float(ndc.min()))
                hi[axis] = max(hi[axis], float(ndc.max()))
        nearest -= grow
        if not np.isfinite(nearest) or nearest <= 1e-6:
            return viewport
        # The growth seen at the nearest depth, and two pixels for rounding and the filter's taps.
        margin = grow * float(projection[1, 1]) * 0.5 * height / nearest + 2.0
        x0 = max(int(np.floor(x + (lo[0] + 1.0) * 0.5 * width - margin)), x)
        x1 = min(int(np.ceil(x + (hi[0] + 1.0) * 0.5 * width + margin)), x + width)
        y0 = max(int(np.floor(y + (lo[1] + 1.0) * 0.5 * height - margin)), y)
        y1 = min(int(np.ceil(y + (hi[1] + 1.0) * 0.5 * height + margin)), y + height)
        return (x0, y0, max(x1 - x0, 0), max(y1 - y0, 0))

    def _draw_head(self, slot: int, aspect: float) -> None:
        view, projection = self.camera.matrices(aspect)
        program = self._program
        _write(program, "u_view", view.T)
        _write(program, "u_projection", projection.T)
        if self.blend_mode == "gpu":
            self._upload_gpu_weights(slot)
            self._delta_textures[0].use(0)
            self._delta_textures[1].use(1)
        vao = self._vaos[slot]
        for r in self.mesh.ranges:
            material = self.head.materials[r.material]
            shading = SHADING.get(material.kind, SHADING["skin"])
            program["u_albedo"] = tuple(float(c) for c in material.color)
            program["u_specular"] = shading.specular
            program["u_shininess"] = shading.shininess
            program["u_wrap"] = shading.wrap
            program["u_exposure"] = shading.exposure
            if r.two_sided:
                self.ctx.disable(moderngl.CULL_FACE)
            else:
                self.ctx.enable(moderngl.CULL_FACE)
            vao.render(moderngl.TRIANGLES, vertices=r.count, first=r.first)

    def _draw_label(self, text: str, viewport: tuple[int, int, int, int]) -> None:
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
        self._label["u_text"] = 0
        self._label["u_rect"] = (-1.0, -1.0, 1.0, 1.0)
        self._label_vao.render(moderngl.TRIANGLE_STRIP, vertices=4)
        self.ctx.disable(moderngl.BLEND)
        self.ctx.viewport = viewport

    def release(self) -> None:
        """Free every GL object this renderer made (call with its context current)."""
        self.labels.release()
        for vao in set(self._vaos):
            vao.release()
        for buffer in self._buffers:
            buffer.release()
        for texture in getattr(self, "_delta_textures", []):
            texture.release()
        self._release_background_cache()
        self._index.release()
        self._occlusion.release()
        for obj in (self._background_vao, self._label_vao, self._background, self._label,
                    self._program):
            obj.release()


def _write(program: moderngl.Program, name: str, value: np.ndarray) -> None:
    """Upload a matrix or array uniform from numpy (row-major matrices arrive transposed)."""
    uniform = program[name]
    assert isinstance(uniform, moderngl.Uniform), name
    uniform.write(np.ascontiguousarray(value).tobytes())


def prepare_mesh(head: Head) -> BlendshapeMesh:
    """The CPU-side mesh of ``head`` with its screen bounds computed: all of a renderer's set-up
    that needs no GL, for a thread to do ahead (pass the result as ``HeadRenderer(mesh=...)``)."""
    mesh = BlendshapeMesh(head)
    _motion_bounds(mesh)
    return mesh


_BOUNDS: weakref.WeakKeyDictionary[BlendshapeMesh, tuple[np.ndarray, np.ndarray, np.ndarray]] = (
    weakref.WeakKeyDictionary())


def _motion_bounds(mesh: BlendshapeMesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What bounds a head on screen, computed once per mesh (renderers sharing it share this).

    Returns (movable, reach, outline): indices (M,) of drawn vertices some shape moves; the
    largest displacement (J,) each shape gives a drawn vertex; the neutral's hull points (H, 3).
    """
    cached = _BOUNDS.get(mesh)
    if cached is not None:
        return cached
    head = mesh.head
    drawn = np.zeros(head.n_vertices, dtype=bool)
    drawn[mesh.indices.ravel()] = True
    deltas = np.asarray(head.deltas, dtype=np.float32)
    movable = np.abs(deltas).max(axis=(0, 2)) > 0.0 if head.n_blendshapes else ~drawn
    reach = (np.linalg.norm(deltas[:, drawn], axis=2).max(axis=1)
             if head.n_blendshapes else np.zeros(0, np.float32))
    bounds = (np.flatnonzero(movable & drawn), reach, _hull_points(head.neutral[drawn]))
    _BOUNDS[mesh] = bounds
    return bounds


def _hull_points(vertices: np.ndarray) -> np.ndarray:
    """The vertices (H, 3) float32 on the convex hull of ``vertices`` (N, 3): what can be outermost
    on screen from any view. All of them for a flat or tiny mesh, which has no 3-D hull."""
    v = np.asarray(vertices, dtype=np.float32)
    try:
        return np.ascontiguousarray(v[scipy.spatial.ConvexHull(v).vertices])
    except scipy.spatial.QhullError:
        return v


def _union(regions: Sequence[tuple[int, int, int, int]]) -> tuple[int, int, int, int]:
    """The smallest (x, y, width, height) holding every non-empty region."""
    boxes = [r for r in regions if r[2] > 0 and r[3] > 0]
    if not boxes:
        return (0, 0, 0, 0)
    x0 = min(r[0] for r in boxes)
    y0 = min(r[1] for r in boxes)
    x1 = max(r[0] + r[2] for r in boxes)
    y1 = max(r[1] + r[3] for r in boxes)
    return (x0, y0, x1 - x0, y1 - y0)


def _split(x: int, y: int, width: int, height: int, n: int, slot: int) -> tuple[int, int, int, int]:
    """Viewport of head ``slot`` of ``n`` side by side; the last one takes any rounding slack."""
    left = x + (width * slot) // n
    right = x + (width * (slot + 1)) // n
    return (left, y, right - left, height)
