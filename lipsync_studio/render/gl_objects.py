"""The GL side of a head renderer: its programs, vertex arrays and buffers, and for the GPU blend
path the delta textures and active-shape uniforms. :mod:`.mesh_buffers` holds the CPU side.

Everything is uploaded once; per frame only the CPU path's blended positions and normals, or
the GPU path's active weights, change.
"""

from __future__ import annotations

import moderngl
import numpy as np

from lipsync_studio.errors import RenderError
from lipsync_studio.render.mesh_buffers import BlendshapeMesh
from lipsync_studio.render.shading import (
    fragment_shader_source,
    mesh_shading,
    shader_source,
    vertex_shader_source,
)

BLEND_MODES: tuple[str, ...] = ("cpu", "gpu")
"""Where blendshapes are blended: numpy (the default, see bench/render.py) or the vertex shader."""

MAX_GPU_ACTIVE = 256
"""Size of the active-shape uniform arrays in ``head_gpu_blend.vert``."""

_ACTIVE_WEIGHT = 1e-6
"""Weights at or below this are left out of the GPU path's active shapes."""


class HeadGLObjects:
    """Every GL object one renderer draws with, made in ``ctx`` (which must be current).

    Parameters
    ----------
    ctx : moderngl.Context
    mesh : BlendshapeMesh of the head to draw
    heads : int, copies drawn side by side: the CPU path gives each its own vertex buffers, the
        GPU path shares one vertex array and sets each copy's weights as uniforms
    blend : str, ``"cpu"`` or ``"gpu"`` (see ``BLEND_MODES``; checked by the renderer)

    Attributes
    ----------
    program : moderngl.Program, the head shader of every surface but the eyes
    eye_program : moderngl.Program, the eyes' shader (the procedural iris)
    vaos : list of dict [len=heads], per copy the vertex array of each program, keyed by the
        program (the same arrays for every copy on the GPU path)
    background, label : moderngl.Program, the gradient and the label quad, with
        ``background_vao`` and ``label_vao`` (no vertex data: the shaders make the vertices)

    Raises
    ------
    moderngl.Error
        when the driver refuses a program or buffer (the renderer says which head).
    RenderError
        when the GPU path's deltas do not fit in one texture.
    """

    def __init__(self, ctx: moderngl.Context, mesh: BlendshapeMesh, *, heads: int, blend: str) -> None:
        head = mesh.head
        self.ctx = ctx
        self.blend_mode = blend
        self.background = ctx.program(
            vertex_shader=shader_source("background.vert"), fragment_shader=shader_source("background.frag")
        )
        self.background_vao = ctx.vertex_array(self.background, [])
        self.label = ctx.program(
            vertex_shader=shader_source("label.vert"), fragment_shader=shader_source("label.frag")
        )
        self.label_vao = ctx.vertex_array(self.label, [])
        vertex = "head.vert" if blend == "cpu" else "head_gpu_blend.vert"
        self.program = ctx.program(
            vertex_shader=vertex_shader_source(vertex), fragment_shader=fragment_shader_source("head.frag")
        )
        self.eye_program = ctx.program(
            vertex_shader=vertex_shader_source(vertex, eyes=True),
            fragment_shader=fragment_shader_source("eye.frag"),
        )
        self._index = ctx.buffer(mesh.indices.tobytes())
        # Static per-vertex inputs: read as attributes, which llvmpipe fetches with the vertex,
        # rather than from a texture at gl_VertexID.
        self._occlusion = ctx.buffer(mesh.occlusion.tobytes())
        self._vertex_data = ctx.buffer(np.ascontiguousarray(mesh_shading(mesh).data, np.float32).tobytes())
        self._buffers: list[moderngl.Buffer] = []
        self._delta_textures: list[moderngl.Texture] = []
        self.vaos: list[dict[moderngl.Program, moderngl.VertexArray]] = []
        if blend == "cpu":
            n_bytes = head.n_vertices * 12
            for _ in range(heads):
                positions = ctx.buffer(reserve=n_bytes, dynamic=True)
                normals = ctx.buffer(reserve=n_bytes, dynamic=True)
                self._buffers += [positions, normals]
                self.vaos.append(self._vertex_arrays(positions, normals))
        else:
            self._upload_deltas(mesh)
            positions = ctx.buffer(mesh.blend(np.zeros(head.n_blendshapes)).tobytes())
            normals = ctx.buffer(mesh.normals(head.neutral).tobytes())
            self._buffers += [positions, normals]
            self.vaos = [self._vertex_arrays(positions, normals)] * heads

    def _vertex_arrays(
        self, positions: moderngl.Buffer, normals: moderngl.Buffer
    ) -> dict[moderngl.Program, moderngl.VertexArray]:
        return {
            program: self.ctx.vertex_array(
                program,
                [
                    (positions, "3f", "in_position"),
                    (normals, "3f", "in_normal"),
                    (self._occlusion, "1f", "in_occlusion"),
                    (self._vertex_data, "4f", "in_vertex_data"),
                ],
                index_buffer=self._index,
                index_element_size=4,
            )
            for program in (self.program, self.eye_program)
        }

    def _upload_deltas(self, mesh: BlendshapeMesh) -> None:
        """Upload position deltas and the normal deltas they cause, as RGB32F textures."""
        head = mesh.head
        n, j = head.n_vertices, head.n_blendshapes
        base_normals = mesh.normals(head.neutral)
        # Normals are not linear in the weights; blending per-shape normal offsets and
        # renormalising in the fragment shader is the usual approximation.
        normal_deltas = (
            np.stack([mesh.normals(head.neutral + head.deltas[k]) - base_normals for k in range(j)])
            if j
            else np.zeros((0, n, 3), np.float32)
        )
        width = min(int(self.ctx.info.get("GL_MAX_TEXTURE_SIZE", 8192)), 8192)
        texels = max(j * n, 1)
        rows = -(-texels // width)
        if rows > width:
            raise RenderError(
                f"{head.name}: {j} blendshapes of {n} vertices do not fit in one texture; use blend='cpu'"
            )
        for data in (head.deltas, normal_deltas):
            padded = np.zeros((rows * width, 3), dtype=np.float32)
            padded[: j * n] = np.asarray(data, dtype=np.float32).reshape(-1, 3)
            texture = self.ctx.texture((width, rows), 3, padded.tobytes(), dtype="f4")
            texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._delta_textures.append(texture)
        for program in (self.program, self.eye_program):
            program["u_position_deltas"] = 0
            program["u_normal_deltas"] = 1
            program["u_n_vertices"] = n

    def write_mesh(self, slot: int, positions: np.ndarray, normals: np.ndarray) -> None:
        """CPU path: the blended positions and normals (N, 3) float32 of copy ``slot``."""
        self._buffers[2 * slot].write(positions.tobytes())
        self._buffers[2 * slot + 1].write(normals.tobytes())

    def use_weights(self, weights: np.ndarray | None) -> None:
        """GPU path: blend by ``weights`` (J,) in the next draws of both programs (None: the
        neutral face)."""
        shapes = np.zeros(MAX_GPU_ACTIVE, dtype=np.int32)
        values = np.zeros(MAX_GPU_ACTIVE, dtype=np.float32)
        if weights is not None:
            active = np.flatnonzero(np.abs(weights) > _ACTIVE_WEIGHT)
            shapes[: active.size] = active
            values[: active.size] = weights[active]
        else:
            active = np.zeros(0, np.int64)
        for program in (self.program, self.eye_program):
            program["u_active"] = int(active.size)
            write_uniform(program, "u_shape", shapes)
            write_uniform(program, "u_weight", values)
        self._delta_textures[0].use(0)
        self._delta_textures[1].use(1)

    def release(self) -> None:
        """Free every object made here (with the context current)."""
        for vao in {vao for arrays in self.vaos for vao in arrays.values()}:
            vao.release()
        for buffer in self._buffers:
            buffer.release()
        for texture in self._delta_textures:
            texture.release()
        for data in (self._index, self._occlusion, self._vertex_data):
            data.release()
        for obj in (
            self.background_vao,
            self.label_vao,
            self.background,
            self.label,
            self.program,
            self.eye_program,
        ):
            obj.release()


def write_uniform(program: moderngl.Program, name: str, value: np.ndarray) -> None:
    """Upload a matrix or array uniform from numpy (row-major matrices arrive transposed)."""
    uniform = program[name]
    assert isinstance(uniform, moderngl.Uniform), name
    uniform.write(np.ascontiguousarray(value).tobytes())
