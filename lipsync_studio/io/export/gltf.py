"""glTF 2.0 binary (GLB) writer, through pygltflib: the head with morph targets and the track.

- One mesh, one primitive per head material, all sharing the POSITION, NORMAL (and TEXCOORD_0)
  accessors and the morph targets. glTF is in metres with +Y up and the front along +Z, so the
  head's centimetres are scaled by 0.01 and its axes kept.
- Morph target j holds POSITION deltas as a sparse accessor over the vertices blendshape j
  moves (see geometry.MOVED_TOLERANCE); a blendshape that moves nothing is an accessor with no
  data, which glTF defines as all zeros. Every POSITION accessor carries min and max.
- ``mesh.extras.targetNames`` names the targets (the convention Blender, three.js and Babylon
  read); ``mesh.weights`` is all 0.
- One animation: a LINEAR sampler whose input is the frame times k / fps and whose output is the
  T x J weights flattened frame by frame, on a channel targeting the node's ``weights``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pygltflib as gl

from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.io.atomic import atomic_write_bytes
from lipsync_studio.io.export.geometry import moved_vertices, vertex_normals
from lipsync_studio.io.export.head_channels import check_head_channels

logger = logging.getLogger(__name__)

CENTIMETRES_TO_METRES = 0.01


class _Buffer:
    """The GLB binary chunk, filled view by view with 4-byte alignment."""

    def __init__(self, gltf: gl.GLTF2) -> None:
        self.gltf = gltf
        self.chunks: list[bytes] = []
        self.length = 0

    def view(self, data: np.ndarray, target: int | None = None) -> int:
        raw = np.ascontiguousarray(data).tobytes()
        pad = (-self.length) % 4
        if pad:
            self.chunks.append(b"\x00" * pad)
            self.length += pad
        self.gltf.bufferViews.append(
            gl.BufferView(buffer=0, byteOffset=self.length, byteLength=len(raw), target=target)
        )
        self.chunks.append(raw)
        self.length += len(raw)
        return len(self.gltf.bufferViews) - 1

    def accessor(
        self,
        data: np.ndarray,
        kind: str,
        component: int,
        *,
        target: int | None = None,
        bounds: bool = False,
    ) -> int:
        a = np.asarray(data)
        view = self.view(a, target)
        acc = gl.Accessor(
            bufferView=view, componentType=component, count=int(a.shape[0]), type=kind
        )
        if bounds:
            acc.min = np.asarray(a.min(axis=0), dtype=np.float64).reshape(-1).tolist()
            acc.max = np.asarray(a.max(axis=0), dtype=np.float64).reshape(-1).tolist()
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def sparse_vec3(self, n: int, indices: np.ndarray, values: np.ndarray) -> int:
        """A float VEC3 accessor of ``n`` elements, zero except ``values`` at ``indices``."""
        if indices.size == 0:
            acc = gl.Accessor(
                componentType=gl.FLOAT,
                count=n,
                type=gl.VEC3,
                byteOffset=None,
                min=[0.0] * 3,
                max=[0.0] * 3,
            )
        else:
            full_min = values.min(axis=0)
            full_max = values.max(axis=0)
            if indices.size < n:
                full_min = np.minimum(full_min, 0.0)
                full_max = np.maximum(full_max, 0.0)
            idx_view = self.view(indices.astype(np.uint32))
            val_view = self.view(values.astype(np.float32))
            acc = gl.Accessor(
                componentType=gl.FLOAT,
                byteOffset=None,
                count=n,
                type=gl.VEC3,
                min=full_min.astype(np.float32).astype(np.float64).tolist(),
                max=full_max.astype(np.float32).astype(np.float64).tolist(),
                sparse=gl.Sparse(
                    count=int(indices.size),
                    indices=gl.AccessorSparseIndices(
                        bufferView=idx_view, componentType=gl.UNSIGNED_INT
                    ),
                    values=gl.AccessorSparseValues(bufferView=val_view),
                ),
            )
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def blob(self) -> bytes:
        return b"".join(self.chunks)


def build_gltf(track: WeightTrack, head: Head) -> gl.GLTF2:
    """The glTF document (with its binary blob set) for ``head`` animated by ``track``."""
    check_head_channels(track, head, format_name="glTF")
    gltf = gl.GLTF2(asset=gl.Asset(version="2.0", generator="lipsync-studio"))
    buf = _Buffer(gltf)
    scale = CENTIMETRES_TO_METRES
    positions = (head.neutral.astype(np.float64) * scale).astype(np.float32)
    normals = vertex_normals(head.neutral, head.triangles).astype(np.float32)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    n = head.n_vertices
    attributes = gl.Attributes(
        POSITION=buf.accessor(positions, gl.VEC3, gl.FLOAT, target=gl.ARRAY_BUFFER, bounds=True),
        NORMAL=buf.accessor(normals, gl.VEC3, gl.FLOAT, target=gl.ARRAY_BUFFER),
    )
    if head.uv is not None:
        # glTF puts the UV origin top-left, the head (like OBJ) bottom-left.
        uv = head.uv.astype(np.float32).copy()
        uv[:, 1] = 1.0 - uv[:, 1]
        attributes.TEXCOORD_0 = buf.accessor(uv, gl.VEC2, gl.FLOAT, target=gl.ARRAY_BUFFER)
    targets = []
    for j, idx in enumerate(moved_vertices(head)):
        values = head.deltas[j][idx].astype(np.float64) * scale
        targets.append({"POSITION": buf.sparse_vec3(n, idx, values)})
    primitives = []
    for m, material in enumerate(head.materials):
        tris = head.triangles[head.face_material == m]
        if tris.shape[0] == 0:
            continue
        gltf.materials.append(
            gl.Material(
                name=material.name,
                pbrMetallicRoughness=gl.PbrMetallicRoughness(
                    baseColorFactor=[*map(float, material.color), 1.0],
                    metallicFactor=0.0,
                    roughnessFactor=0.6,
                ),
                doubleSided=False,
            )
        )
        indices = buf.accessor(
            tris.astype(np.uint32).reshape(-1),
            gl.SCALAR,
            gl.UNSIGNED_INT,
            target=gl.ELEMENT_ARRAY_BUFFER,
        )
        primitives.append(
            gl.Primitive(
                attributes=attributes,
                indices=indices,
                material=len(gltf.materials) - 1,
                targets=targets,
                mode=gl.TRIANGLES,
            )
        )
    gltf.meshes.append(
        gl.Mesh(
            name=head.name or "head",
            primitives=primitives,
            weights=[0.0] * head.n_blendshapes,
            extras={"targetNames": list(head.blendshape_names)},
        )
    )
    gltf.nodes.append(gl.Node(name=head.name or "head", mesh=0))
    gltf.scenes.append(gl.Scene(nodes=[0]))
    gltf.scene = 0
    times = (np.arange(track.n_frames, dtype=np.float64) / track.fps).astype(np.float32)
    weights = np.clip(np.asarray(track.weights, dtype=np.float32), 0.0, 1.0)
    time_acc = buf.accessor(times, gl.SCALAR, gl.FLOAT, bounds=True)
    weight_acc = buf.accessor(weights.reshape(-1), gl.SCALAR, gl.FLOAT)
    gltf.animations.append(
        gl.Animation(
            name="lipsync",
            samplers=[
                gl.AnimationSampler(input=time_acc, output=weight_acc, interpolation="LINEAR")
            ],
            channels=[
                gl.AnimationChannel(
                    sampler=0, target=gl.AnimationChannelTarget(node=0, path="weights")
                )
            ],
        )
    )
    blob = buf.blob()
    gltf.buffers.append(gl.Buffer(byteLength=len(blob)))
    gltf.set_binary_blob(blob)
    return gltf


def encode_glb(track: WeightTrack, head: Head) -> bytes:
    """The GLB file for ``head`` animated by ``track``, as bytes."""
    data = build_gltf(track, head).save_to_bytes()
    return b"".join(data) if isinstance(data, list) else bytes(data)


def write_glb(track: WeightTrack, head: Head, path: str | Path) -> Path:
    """Write ``head`` animated by ``track`` as GLB, atomically."""
    return atomic_write_bytes(path, encode_glb(track, head))
