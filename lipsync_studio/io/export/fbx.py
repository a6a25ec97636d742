"""Binary FBX 7.4 writer: the head mesh, its blendshapes, and the weight track as animation.

FBX has no public specification; the layout here follows what the readers our users have
(Autodesk's SDK in Maya, Unity and Unreal; Blender's io_scene_fbx; assimp) write and accept.

File structure (binary, little-endian, version 7400):

- a 27-byte header: ``Kaydara FBX Binary  \\0``, bytes 0x1A 0x00, the uint32 version;
- node records: uint32 end offset (absolute), uint32 property count, uint32 property-list
  byte length, uint8 name length, the name, the properties, the nested records, and, when the
  node has a nested list (or no properties at all), a 13-byte all-zero null record closing it;
- a 13-byte null record ending the top level, then the footer.

Property type codes: ``Y`` int16, ``C`` bool, ``I`` int32, ``F`` float32, ``D`` float64,
``L`` int64, ``S`` string and ``R`` raw bytes (uint32 length first), and arrays ``i l f d b``
(uint32 count, uint32 encoding 0 = raw or 1 = zlib, uint32 byte length, data).

Scene written:

- ``Geometry`` "Mesh": Vertices (N*3 doubles), PolygonVertexIndex (triangles, the last
  index of each polygon stored as ``-index - 1``), normals (per vertex), UVs if the head has
  them, and per-triangle material indices;
- ``Model`` "Mesh" with one ``Material`` per head material;
- ``Deformer`` "BlendShape", and per blendshape a ``Deformer`` "BlendShapeChannel"
  (DeformPercent, FullWeights [100]) and a ``Geometry`` "Shape" (Indexes of the moved vertices,
  Vertices as deltas, Normals as deltas). A blendshape that moves nothing still gets its
  channel and an empty Shape, so every channel name survives;
- ``AnimationStack`` "Take 001" and ``AnimationLayer`` "BaseLayer", and per channel an
  ``AnimationCurveNode`` "DeformPercent" (property ``d|DeformPercent``) with one
  ``AnimationCurve`` keyed at every frame: KeyTime in FBX ticks (46186158000 per second),
  KeyValueFloat = 100 * weight, linear interpolation;
- ``Connections``: OO child -> parent for objects, OP for curve -> curve node
  (``d|DeformPercent``) and curve node -> channel (``DeformPercent``).

GlobalSettings declares the head's frame: Y up, Z front, X coordinate axis, centimetres
(UnitScaleFactor 1), and the track's frame rate (TimeMode and CustomFrameRate).
"""

from __future__ import annotations

import datetime as _dt
import logging
import struct
import zlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError
from lipsync_studio.io.atomic import atomic_write_bytes
from lipsync_studio.io.export.geometry import moved_vertices, vertex_normals

logger = logging.getLogger(__name__)

FBX_VERSION = 7400
KTIME_PER_SECOND = 46186158000
"""FBX time units ("ticks") per second for file versions below 7700."""

_MAGIC = b"Kaydara FBX Binary  \x00\x1a\x00"
_NULL_RECORD = b"\x00" * 13
_NAME_CLASS_SEP = "\x00\x01"

# Autodesk's SDK checks the FileId against CreationTime and the footer code; these are the
# values of a file created at the FBX epoch that every SDK version accepts.
_FILE_ID = bytes.fromhex("28b32aebb624ccc2bfc8b02aa92bfcf1")
_CREATION_TIME = "1970-01-01 10:00:00:000"
_FOOTER_ID = bytes.fromhex("fabcab09d0c8d466b176fb831cf7267e")
_FOOTER_MAGIC = bytes.fromhex("f85a8c6adef5d97eece90ce3758f290b")

_TIME_MODES = {
    120.0: 1,
    100.0: 2,
    60.0: 3,
    50.0: 4,
    48.0: 5,
    30.0: 6,
    25.0: 10,
    24.0: 11,
    96.0: 15,
    72.0: 16,
}
"""FbxTime::EMode for the whole frame rates it names; others are 14 (custom) + CustomFrameRate."""
_TIME_MODE_CUSTOM = 14

_KEY_INTERPOLATION_LINEAR = 1 << 2
"""KeyAttrFlags bit for linear interpolation (FbxAnimCurveDef::eInterpolationLinear)."""
_KEY_WEIGHT_THIRD = (3333 << 16) | 3333
"""KeyAttrDataFloat's third slot packs two 16-bit tangent weights in 1/10000; 1/3 is the default."""

_ARRAY_COMPRESS_BYTES = 128
_ZLIB_LEVEL = 1


# ---------------------------------------------------------------------------- property encoding


def _i16(v: int) -> bytes:
    return b"Y" + struct.pack("<h", v)


def _bool(v: bool) -> bytes:
    return b"C" + (b"\x01" if v else b"\x00")


def _i32(v: int) -> bytes:
    return b"I" + struct.pack("<i", v)


def _i64(v: int) -> bytes:
    return b"L" + struct.pack("<q", v)


def _f64(v: float) -> bytes:
    return b"D" + struct.pack("<d", v)


def _str(v: str) -> bytes:
    data = v.encode("utf-8")
    return b"S" + struct.pack("<I", len(data)) + data


def _raw(v: bytes) -> bytes:
    return b"R" + struct.pack("<I", len(v)) + v


_ARRAY_CODES = {
    np.dtype("<i4"): b"i",
    np.dtype("<i8"): b"l",
    np.dtype("<f4"): b"f",
    np.dtype("<f8"): b"d",
}


def _array(values: np.ndarray, dtype: str) -> bytes:
    """An array property of ``dtype`` (``<i4 <i8 <f4 <f8``), zlib-compressed when large."""
    a = np.ascontiguousarray(np.asarray(values).reshape(-1), dtype=np.dtype(dtype))
    data = a.tobytes()
    encoding = 0
    if len(data) > _ARRAY_COMPRESS_BYTES:
        data = zlib.compress(data, _ZLIB_LEVEL)
        encoding = 1
    return _ARRAY_CODES[a.dtype] + struct.pack("<III", a.size, encoding, len(data)) + data


def _name(name: str, cls: str) -> bytes:
    """An object's name property: ``name \\0\\1 class``."""
    return _str(name + _NAME_CLASS_SEP + cls)


# ---------------------------------------------------------------------------- node records


class _Node:
    """One node record: a name, encoded properties, and a nested list (None for none)."""

    __slots__ = ("name", "props", "children", "_size")

    def __init__(self, name: str, props: Iterable[bytes] = (), children: list[_Node] | None = None):
        self.name = name.encode("ascii")
        self.props = list(props)
        self.children = children
        self._size = -1

    def add(self, name: str, *props: bytes) -> _Node:
        """Append a child node without nested list and return it."""
        if self.children is None:
            self.children = []
        node = _Node(name, props)
        self.children.append(node)
        return node

    def block(self, name: str, *props: bytes) -> _Node:
        """Append a child node with a (so far empty) nested list and return it."""
        if self.children is None:
            self.children = []
        node = _Node(name, props, [])
        self.children.append(node)
        return node

    def _has_null_record(self) -> bool:
        return self.children is not None or not self.props

    def size(self) -> int:
        if self._size < 0:
            n = 13 + len(self.name) + sum(len(p) for p in self.props)
            if self.children:
                n += sum(c.size() for c in self.children)
            if self._has_null_record():
                n += len(_NULL_RECORD)
            self._size = n
        return self._size

    def emit(self, offset: int, out: list[bytes]) -> int:
        """Append this record's bytes to ``out``; return the offset after it."""
        end = offset + self.size()
        out.append(
            struct.pack(
                "<IIIB", end, len(self.props), sum(len(p) for p in self.props), len(self.name)
            )
        )
        out.append(self.name)
        out.extend(self.props)
        pos = offset + 13 + len(self.name) + sum(len(p) for p in self.props)
        for child in self.children or ():
            pos = child.emit(pos, out)
        if self._has_null_record():
            out.append(_NULL_RECORD)
            pos += len(_NULL_RECORD)
        if pos != end:
            raise AssertionError(f"FBX record {self.name!r}: wrote to {pos}, expected {end}")
        return pos


def _encode_file(nodes: list[_Node], version: int = FBX_VERSION) -> bytes:
    out: list[bytes] = [_MAGIC, struct.pack("<I", version)]
    pos = len(_MAGIC) + 4
    for node in nodes:
        pos = node.emit(pos, out)
    out.append(_NULL_RECORD)
    pos += len(_NULL_RECORD)
    out.append(_FOOTER_ID)
    out.append(b"\x00" * 4)
    pos += len(_FOOTER_ID) + 4
    # The footer pads to a 16-byte boundary, a whole 16 bytes when already aligned.
    pad = (16 - pos % 16) or 16
    out.append(b"\x00" * pad)
    out.append(struct.pack("<I", version))
    out.append(b"\x00" * 120)
    out.append(_FOOTER_MAGIC)
    return b"".join(out)


# ---------------------------------------------------------------------------- Properties70


def _p(parent: _Node, name: str, ptype: str, label: str, flags: str, *values: bytes) -> None:
    parent.add("P", _str(name), _str(ptype), _str(label), _str(flags), *values)


def _p_int(parent: _Node, name: str, v: int) -> None:
    _p(parent, name, "int", "Integer", "", _i32(v))


def _p_enum(parent: _Node, name: str, v: int) -> None:
    _p(parent, name, "enum", "", "", _i32(v))


def _p_double(parent: _Node, name: str, v: float) -> None:
    _p(parent, name, "double", "Number", "", _f64(v))


def _p_time(parent: _Node, name: str, ticks: int) -> None:
    _p(parent, name, "KTime", "Time", "", _i64(ticks))


def _p_vec(
    parent: _Node, name: str, ptype: str, label: str, flags: str, v: Iterable[float]
) -> None:
    _p(parent, name, ptype, label, flags, *(_f64(float(x)) for x in v))


def ktimes(n_frames: int, fps: float) -> np.ndarray:
    """FBX key times (int64 ticks) of frames 0 .. n_frames-1 at ``fps``."""
    return np.round(np.arange(n_frames, dtype=np.float64) * (KTIME_PER_SECOND / fps)).astype(
        np.int64
    )


def time_mode(fps: float) -> int:
    """The FbxTime::EMode for ``fps``: its named mode, else 14 (custom)."""
    for rate, mode in _TIME_MODES.items():
        if abs(rate - fps) < 1e-6:
            return mode
    return _TIME_MODE_CUSTOM


# ---------------------------------------------------------------------------- scene


class _Ids:
    def __init__(self) -> None:
        self._next = 1_000_000

    def __call__(self) -> int:
        self._next += 1
        return self._next


def encode_fbx(track: WeightTrack, head: Head, *, take_name: str = "Take 001") -> bytes:
    """The FBX file for ``head`` animated by ``track``, as bytes.

    Parameters
    ----------
    track : WeightTrack with names equal to ``head.blendshape_names`` (J), weights (T, J)
    head : Head, in centimetres, +y up, facing +z
    take_name : the animation stack's name

    Raises
    ------
    ExportError
        if the track's channels are not the head's blendshapes.
    """
    if tuple(track.names) != tuple(head.blendshape_names):
        raise ExportError(
            f"FBX export: the track's {len(track.names)} channels are not the blendshapes of head "
            f"{head.name!r}; retarget the track onto the head first"
        )
    n_frames = track.n_frames
    if n_frames == 0:
        raise ExportError("FBX export: the track has no frames")
    ids = _Ids()
    fps = float(track.fps)
    times = ktimes(n_frames, fps)
    stop = int(times[-1])
    connections: list[_Node] = []

    def oo(child: int, parent: int) -> None:
        connections.append(_Node("C", (_str("OO"), _i64(child), _i64(parent))))

    def op(child: int, parent: int, prop: str) -> None:
        connections.append(_Node("C", (_str("OP"), _i64(child), _i64(parent), _str(prop))))

    now = _dt.datetime.now()
    header = _Node("FBXHeaderExtension", children=[])
    header.add("FBXHeaderVersion", _i32(1003))
    header.add("FBXVersion", _i32(FBX_VERSION))
    header.add("EncryptionType", _i32(0))
    stamp = header.block("CreationTimeStamp")
    stamp.add("Version", _i32(1000))
    for key, value in (
        ("Year", now.year),
        ("Month", now.month),
        ("Day", now.day),
        ("Hour", now.hour),
        ("Minute", now.minute),
        ("Second", now.second),
        ("Millisecond", now.microsecond // 1000),
    ):
        stamp.add(key, _i32(value))
    header.add("Creator", _str("lipsync-studio FBX writer"))

    settings = _Node("GlobalSettings", children=[])
    settings.add("Version", _i32(1000))
    gp = settings.block("Properties70")
    for name, v in (
        ("UpAxis", 1),
        ("UpAxisSign", 1),
        ("FrontAxis", 2),
        ("FrontAxisSign", 1),
        ("CoordAxis", 0),
        ("CoordAxisSign", 1),
        ("OriginalUpAxis", 1),
        ("OriginalUpAxisSign", 1),
    ):
        _p_int(gp, name, v)
    _p_double(gp, "UnitScaleFactor", 1.0)
    _p_double(gp, "OriginalUnitScaleFactor", 1.0)
    _p_vec(gp, "AmbientColor", "ColorRGB", "Color", "", (0.0, 0.0, 0.0))
    _p(gp, "DefaultCamera", "KString", "", "", _str("Producer Perspective"))
    _p_enum(gp, "TimeMode", time_mode(fps))
    _p_enum(gp, "TimeProtocol", 2)
    _p_enum(gp, "SnapOnFrameMode", 0)
    _p_time(gp, "TimeSpanStart", 0)
    _p_time(gp, "TimeSpanStop", stop)
    _p_double(gp, "CustomFrameRate", fps)
    _p_enum(gp, "CurrentTimeMarker", -1)

    objects = _Node("Objects", children=[])
    counts: dict[str, int] = {}

    def obj(kind: str, name: str, cls: str, sub: str) -> tuple[int, _Node]:
        oid = ids()
        node = _Node(kind, (_i64(oid), _name(name, cls), _str(sub)), [])
        objects.children.append(node)  # type: ignore[union-attr]
        counts[kind] = counts.get(kind, 0) + 1
        return oid, node

    # --- mesh geometry
    neutral = head.neutral.astype(np.float64)
    tris = head.triangles.astype(np.int64)
    normals = vertex_normals(neutral, tris)
    geom_id, geom = obj("Geometry", head.name or "head", "Geometry", "Mesh")
    geom.block("Properties70")
    geom.add("GeometryVersion", _i32(124))
    geom.add("Vertices", _array(neutral, "<f8"))
    pvi = tris.copy()
    pvi[:, 2] = -pvi[:, 2] - 1
    geom.add("PolygonVertexIndex", _array(pvi, "<i4"))
    layer_n = geom.block("LayerElementNormal", _i32(0))
    layer_n.add("Version", _i32(101))
    layer_n.add("Name", _str(""))
    layer_n.add("MappingInformationType", _str("ByVertice"))
    layer_n.add("ReferenceInformationType", _str("Direct"))
    layer_n.add("Normals", _array(normals, "<f8"))
    layer_elements = ["LayerElementNormal"]
    if head.uv is not None:
        layer_uv = geom.block("LayerElementUV", _i32(0))
        layer_uv.add("Version", _i32(101))
        layer_uv.add("Name", _str("UVMap"))
        layer_uv.add("MappingInformationType", _str("ByPolygonVertex"))
        layer_uv.add("ReferenceInformationType", _str("IndexToDirect"))
        layer_uv.add("UV", _array(head.uv.astype(np.float64), "<f8"))
        layer_uv.add("UVIndex", _array(tris, "<i4"))
        layer_elements.append("LayerElementUV")
    layer_m = geom.block("LayerElementMaterial", _i32(0))
    layer_m.add("Version", _i32(101))
    layer_m.add("Name", _str(""))
    if len(head.materials) == 1:
        layer_m.add("MappingInformationType", _str("AllSame"))
        layer_m.add("ReferenceInformationType", _str("IndexToDirect"))
        layer_m.add("Materials", _array(np.zeros(1), "<i4"))
    else:
        layer_m.add("MappingInformationType", _str("ByPolygon"))
        layer_m.add("ReferenceInformationType", _str("IndexToDirect"))
        layer_m.add("Materials", _array(head.face_material, "<i4"))
    layer_elements.append("LayerElementMaterial")
    layer = geom.block("Layer", _i32(0))
    layer.add("Version", _i32(100))
    for kind in layer_elements:
        le = layer.block("LayerElement")
        le.add("Type", _str(kind))
        le.add("TypedIndex", _i32(0))

    # --- model and materials
    model_id, model = obj("Model", head.name or "head", "Model", "Mesh")
    model.add("Version", _i32(232))
    mp = model.block("Properties70")
    _p_vec(mp, "Lcl Translation", "Lcl Translation", "", "A", (0.0, 0.0, 0.0))
    _p_vec(mp, "Lcl Rotation", "Lcl Rotation", "", "A", (0.0, 0.0, 0.0))
    _p_vec(mp, "Lcl Scaling", "Lcl Scaling", "", "A", (1.0, 1.0, 1.0))
    _p_int(mp, "DefaultAttributeIndex", 0)
    _p_enum(mp, "InheritType", 1)
    model.add("Shading", _bool(True))
    model.add("Culling", _str("CullingOff"))
    oo(model_id, 0)
    oo(geom_id, model_id)
    for material in head.materials:
        mat_id, mat = obj("Material", material.name, "Material", "")
        mat.add("Version", _i32(102))
        mat.add("ShadingModel", _str("phong"))
        mat.add("MultiLayer", _i32(0))
        mat_p = mat.block("Properties70")
        _p_vec(mat_p, "DiffuseColor", "Color", "", "A", material.color)
        _p(mat_p, "DiffuseFactor", "Number", "", "A", _f64(1.0))
        _p_vec(mat_p, "SpecularColor", "Color", "", "A", (0.2, 0.2, 0.2))
        _p(mat_p, "Shininess", "Number", "", "A", _f64(20.0))
        oo(mat_id, model_id)

    # --- blendshapes
    blend_id, blend = obj("Deformer", head.name or "head", "Deformer", "BlendShape")
    blend.add("Version", _i32(100))
    oo(blend_id, geom_id)
    channel_ids: list[int] = []
    full_weights = _array(np.array([100.0]), "<f8")
    for j, (name, idx) in enumerate(zip(head.blendshape_names, moved_vertices(head), strict=True)):
        chan_id, chan = obj("Deformer", name, "SubDeformer", "BlendShapeChannel")
        chan.add("Version", _i32(100))
        chan.add("DeformPercent", _f64(0.0))
        chan.add("FullWeights", full_weights)
        oo(chan_id, blend_id)
        channel_ids.append(chan_id)
        delta = head.deltas[j].astype(np.float64)
        if idx.size:
            moved_n = vertex_normals(neutral + delta, tris)[idx] - normals[idx]
        else:
            moved_n = np.zeros((0, 3))
        shape_id, shape = obj("Geometry", name, "Geometry", "Shape")
        shape.add("Version", _i32(100))
        shape.add("Indexes", _array(idx, "<i4"))
        shape.add("Vertices", _array(delta[idx], "<f8"))
        shape.add("Normals", _array(moved_n, "<f8"))
        oo(shape_id, chan_id)

    # --- animation
    stack_id, stack = obj("AnimationStack", take_name, "AnimStack", "")
    sp = stack.block("Properties70")
    for key in ("LocalStart", "ReferenceStart"):
        _p_time(sp, key, 0)
    for key in ("LocalStop", "ReferenceStop"):
        _p_time(sp, key, stop)
    layer_id, _ = obj("AnimationLayer", "BaseLayer", "AnimLayer", "")
    oo(layer_id, stack_id)
    key_time = _array(times, "<i8")
    attr_flags = _array(np.array([_KEY_INTERPOLATION_LINEAR]), "<i4")
    third = np.array([_KEY_WEIGHT_THIRD], dtype=np.int32).view(np.float32)[0]
    attr_data = _array(np.array([0.0, 0.0, third, 0.0], dtype=np.float32), "<f4")
    attr_refcount = _array(np.array([n_frames]), "<i4")
    values = np.asarray(track.weights, dtype=np.float64) * 100.0
    for j, chan_id in enumerate(channel_ids):
        cn_id, cn = obj("AnimationCurveNode", "DeformPercent", "AnimCurveNode", "")
        cnp = cn.block("Properties70")
        _p(cnp, "d|DeformPercent", "Number", "", "A", _f64(float(values[0, j])))
        oo(cn_id, layer_id)
        op(cn_id, chan_id, "DeformPercent")
        curve_id, curve = obj("AnimationCurve", "", "AnimCurve", "")
        curve.add("Default", _f64(float(values[0, j])))
        curve.add("KeyVer", _i32(4008))
        curve.add("KeyTime", key_time)
        curve.add("KeyValueFloat", _array(values[:, j], "<f4"))
        curve.add("KeyAttrFlags", attr_flags)
        curve.add("KeyAttrDataFloat", attr_data)
        curve.add("KeyAttrRefCount", attr_refcount)
        op(curve_id, cn_id, "d|DeformPercent")

    definitions = _Node("Definitions", children=[])
    definitions.add("Version", _i32(100))
    definitions.add("Count", _i32(1 + sum(counts.values())))
    gs_type = definitions.block("ObjectType", _str("GlobalSettings"))
    gs_type.add("Count", _i32(1))
    for kind, count in counts.items():
        ot = definitions.block("ObjectType", _str(kind))
        ot.add("Count", _i32(count))

    documents = _Node("Documents", children=[])
    documents.add("Count", _i32(1))
    doc = documents.block("Document", _i64(ids()), _str("Scene"), _str("Scene"))
    dp = doc.block("Properties70")
    _p(dp, "SourceObject", "object", "", "")
    _p(dp, "ActiveAnimStackName", "KString", "", "", _str(take_name))
    doc.add("RootNode", _i64(0))

    takes = _Node("Takes", children=[])
    takes.add("Current", _str(take_name))
    take = takes.block("Take", _str(take_name))
    take.add("FileName", _str(take_name.replace(" ", "_") + ".tak"))
    take.add("LocalTime", _i64(0), _i64(stop))
    take.add("ReferenceTime", _i64(0), _i64(stop))

    nodes = [
        header,
        _Node("FileId", (_raw(_FILE_ID),)),
        _Node("CreationTime", (_str(_CREATION_TIME),)),
        _Node("Creator", (_str("lipsync-studio FBX writer"),)),
        settings,
        documents,
        _Node("References", children=[]),
        definitions,
        objects,
        _Node("Connections", children=connections),
        takes,
    ]
    return _encode_file(nodes)


def write_fbx(track: WeightTrack, head: Head, path: str | Path) -> Path:
    """Write ``head`` animated by ``track`` as binary FBX 7.4, atomically."""
    return atomic_write_bytes(path, encode_fbx(track, head))
