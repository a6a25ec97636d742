"""The FBX scene of a head animated by a weight track, built as records (see ``records``).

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

import datetime as dt

import numpy as np

from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.io.export.fbx.records import (
    EPOCH_CREATION_TIME,
    FBX_VERSION,
    FILE_ID,
    Node,
    array,
    boolean,
    encode_file,
    f64,
    i32,
    i64,
    object_name,
    prop,
    prop_double,
    prop_enum,
    prop_int,
    prop_time,
    prop_vector,
    raw,
    string,
)
from lipsync_studio.io.export.geometry import moved_vertices, vertex_normals
from lipsync_studio.io.export.head_channels import check_head_channels

KTIME_PER_SECOND = 46186158000
"""FBX time units ("ticks") per second for file versions below 7700."""

CREATOR = "lipsync-studio FBX writer"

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


def ktimes(n_frames: int, fps: float) -> np.ndarray:
    """FBX key times [shape=(n_frames,), int64 ticks] of frames 0 .. n_frames-1 at ``fps``."""
    return np.round(np.arange(n_frames, dtype=np.float64) * (KTIME_PER_SECOND / fps)).astype(np.int64)


def time_mode(fps: float) -> int:
    """The FbxTime::EMode for ``fps``: its named mode, else 14 (custom)."""
    for rate, mode in _TIME_MODES.items():
        if abs(rate - fps) < 1e-6:
            return mode
    return _TIME_MODE_CUSTOM


class Scene:
    """The objects of one FBX document and the connections between them, as they are added.

    Ids are handed out in the order objects are added, so the same scene gives the same bytes.
    """

    def __init__(self) -> None:
        self.objects = Node("Objects", children=[])
        self.connections: list[Node] = []
        self.counts: dict[str, int] = {}
        self._next_id = 1_000_000

    def new_id(self) -> int:
        self._next_id += 1
        return self._next_id

    def add(self, kind: str, name: str, cls: str, sub: str) -> tuple[int, Node]:
        """A new object node of type ``kind`` (``Geometry``, ``Model`` ...); returns (id, node)."""
        oid = self.new_id()
        node = self.objects.block(kind, i64(oid), object_name(name, cls), string(sub))
        self.counts[kind] = self.counts.get(kind, 0) + 1
        return oid, node

    def connect(self, child: int, parent: int, prop_name: str | None = None) -> None:
        """An OO connection (object to object), or OP to the parent's property ``prop_name``."""
        if prop_name is None:
            self.connections.append(Node("C", (string("OO"), i64(child), i64(parent))))
        else:
            self.connections.append(Node("C", (string("OP"), i64(child), i64(parent), string(prop_name))))


def encode_fbx(
    track: WeightTrack,
    head: Head,
    *,
    take_name: str = "Take 001",
    creation_time: dt.datetime | None = None,
) -> bytes:
    """The FBX file for ``head`` animated by ``track``, as bytes.

    Parameters
    ----------
    track : WeightTrack with names equal to ``head.blendshape_names`` (J), weights (T, J)
    head : Head, in centimetres, +y up, facing +z
    take_name : the animation stack's name
    creation_time : written in the header's CreationTimeStamp; default now. The same track,
        head and time give the same bytes.

    Raises
    ------
    ExportError
        if the track's channels are not the head's blendshapes, or it has no frames.
    """
    check_head_channels(track, head, format_name="FBX")
    fps = float(track.fps)
    times = ktimes(track.n_frames, fps)
    stop = int(times[-1])
    scene = Scene()
    neutral_normals = vertex_normals(head.neutral.astype(np.float64), head.triangles)
    geom_id = _add_mesh(scene, head, neutral_normals)
    model_id = _add_model(scene, head, geom_id)
    _add_materials(scene, head, model_id)
    channel_ids = _add_blend_shapes(scene, head, geom_id, neutral_normals)
    _add_animation(scene, track, channel_ids, times, take_name)
    nodes = [
        _header(creation_time or dt.datetime.now()),
        Node("FileId", (raw(FILE_ID),)),
        # Not the creation time: the SDK checks this field against FileId (see records).
        Node("CreationTime", (string(EPOCH_CREATION_TIME),)),
        Node("Creator", (string(CREATOR),)),
        _global_settings(fps, stop),
        _documents(scene, take_name),
        Node("References", children=[]),
        _definitions(scene),
        scene.objects,
        Node("Connections", children=scene.connections),
        _takes(take_name, stop),
    ]
    return encode_file(nodes)


def _header(created: dt.datetime) -> Node:
    header = Node("FBXHeaderExtension", children=[])
    header.add("FBXHeaderVersion", i32(1003))
    header.add("FBXVersion", i32(FBX_VERSION))
    header.add("EncryptionType", i32(0))
    stamp = header.block("CreationTimeStamp")
    stamp.add("Version", i32(1000))
    for key, value in (
        ("Year", created.year),
        ("Month", created.month),
        ("Day", created.day),
        ("Hour", created.hour),
        ("Minute", created.minute),
        ("Second", created.second),
        ("Millisecond", created.microsecond // 1000),
    ):
        stamp.add(key, i32(value))
    header.add("Creator", string(CREATOR))
    return header


def _global_settings(fps: float, stop: int) -> Node:
    settings = Node("GlobalSettings", children=[])
    settings.add("Version", i32(1000))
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
        prop_int(gp, name, v)
    prop_double(gp, "UnitScaleFactor", 1.0)
    prop_double(gp, "OriginalUnitScaleFactor", 1.0)
    prop_vector(gp, "AmbientColor", "ColorRGB", "Color", "", (0.0, 0.0, 0.0))
    prop(gp, "DefaultCamera", "KString", "", "", string("Producer Perspective"))
    prop_enum(gp, "TimeMode", time_mode(fps))
    prop_enum(gp, "TimeProtocol", 2)
    prop_enum(gp, "SnapOnFrameMode", 0)
    prop_time(gp, "TimeSpanStart", 0)
    prop_time(gp, "TimeSpanStop", stop)
    prop_double(gp, "CustomFrameRate", fps)
    prop_enum(gp, "CurrentTimeMarker", -1)
    return settings


def _add_mesh(scene: Scene, head: Head, normals: np.ndarray) -> int:
    """The neutral mesh with its normals [shape=(N, 3)], UVs and material indices; its id."""
    tris = head.triangles.astype(np.int64)
    geom_id, geom = scene.add("Geometry", head.name or "head", "Geometry", "Mesh")
    geom.block("Properties70")
    geom.add("GeometryVersion", i32(124))
    geom.add("Vertices", array(head.neutral.astype(np.float64), "<f8"))
    pvi = tris.copy()
    pvi[:, 2] = -pvi[:, 2] - 1
    geom.add("PolygonVertexIndex", array(pvi, "<i4"))
    layer_n = geom.block("LayerElementNormal", i32(0))
    layer_n.add("Version", i32(101))
    layer_n.add("Name", string(""))
    layer_n.add("MappingInformationType", string("ByVertice"))
    layer_n.add("ReferenceInformationType", string("Direct"))
    layer_n.add("Normals", array(normals, "<f8"))
    layer_elements = ["LayerElementNormal"]
    if head.uv is not None:
        layer_uv = geom.block("LayerElementUV", i32(0))
        layer_uv.add("Version", i32(101))
        layer_uv.add("Name", string("UVMap"))
        layer_uv.add("MappingInformationType", string("ByPolygonVertex"))
        layer_uv.add("ReferenceInformationType", string("IndexToDirect"))
        layer_uv.add("UV", array(head.uv.astype(np.float64), "<f8"))
        layer_uv.add("UVIndex", array(tris, "<i4"))
        layer_elements.append("LayerElementUV")
    layer_m = geom.block("LayerElementMaterial", i32(0))
    layer_m.add("Version", i32(101))
    layer_m.add("Name", string(""))
    one_material = len(head.materials) == 1
    layer_m.add("MappingInformationType", string("AllSame" if one_material else "ByPolygon"))
    layer_m.add("ReferenceInformationType", string("IndexToDirect"))
    layer_m.add("Materials", array(np.zeros(1) if one_material else head.face_material, "<i4"))
    layer_elements.append("LayerElementMaterial")
    layer = geom.block("Layer", i32(0))
    layer.add("Version", i32(100))
    for kind in layer_elements:
        le = layer.block("LayerElement")
        le.add("Type", string(kind))
        le.add("TypedIndex", i32(0))
    return geom_id


def _add_model(scene: Scene, head: Head, geom_id: int) -> int:
    """The mesh's Model at the scene root, holding the geometry; its id."""
    model_id, model = scene.add("Model", head.name or "head", "Model", "Mesh")
    model.add("Version", i32(232))
    mp = model.block("Properties70")
    prop_vector(mp, "Lcl Translation", "Lcl Translation", "", "A", (0.0, 0.0, 0.0))
    prop_vector(mp, "Lcl Rotation", "Lcl Rotation", "", "A", (0.0, 0.0, 0.0))
    prop_vector(mp, "Lcl Scaling", "Lcl Scaling", "", "A", (1.0, 1.0, 1.0))
    prop_int(mp, "DefaultAttributeIndex", 0)
    prop_enum(mp, "InheritType", 1)
    model.add("Shading", boolean(True))
    model.add("Culling", string("CullingOff"))
    scene.connect(model_id, 0)
    scene.connect(geom_id, model_id)
    return model_id


def _add_materials(scene: Scene, head: Head, model_id: int) -> None:
    """One Phong material per head material, in the order of ``head.face_material``."""
    for material in head.materials:
        mat_id, mat = scene.add("Material", material.name, "Material", "")
        mat.add("Version", i32(102))
        mat.add("ShadingModel", string("phong"))
        mat.add("MultiLayer", i32(0))
        mat_p = mat.block("Properties70")
        prop_vector(mat_p, "DiffuseColor", "Color", "", "A", material.color)
        prop(mat_p, "DiffuseFactor", "Number", "", "A", f64(1.0))
        prop_vector(mat_p, "SpecularColor", "Color", "", "A", (0.2, 0.2, 0.2))
        prop(mat_p, "Shininess", "Number", "", "A", f64(20.0))
        scene.connect(mat_id, model_id)


def _add_blend_shapes(scene: Scene, head: Head, geom_id: int, normals: np.ndarray) -> list[int]:
    """The BlendShape deformer, a channel and a Shape per blendshape; the channel ids (J)."""
    neutral = head.neutral.astype(np.float64)
    blend_id, blend = scene.add("Deformer", head.name or "head", "Deformer", "BlendShape")
    blend.add("Version", i32(100))
    scene.connect(blend_id, geom_id)
    channel_ids: list[int] = []
    full_weights = array(np.array([100.0]), "<f8")
    for j, (name, idx) in enumerate(zip(head.blendshape_names, moved_vertices(head), strict=True)):
        chan_id, chan = scene.add("Deformer", name, "SubDeformer", "BlendShapeChannel")
        chan.add("Version", i32(100))
        chan.add("DeformPercent", f64(0.0))
        chan.add("FullWeights", full_weights)
        scene.connect(chan_id, blend_id)
        channel_ids.append(chan_id)
        delta = head.deltas[j].astype(np.float64)
        if idx.size:
            moved_n = vertex_normals(neutral + delta, head.triangles)[idx] - normals[idx]
        else:
            moved_n = np.zeros((0, 3))
        shape_id, shape = scene.add("Geometry", name, "Geometry", "Shape")
        shape.add("Version", i32(100))
        shape.add("Indexes", array(idx, "<i4"))
        shape.add("Vertices", array(delta[idx], "<f8"))
        shape.add("Normals", array(moved_n, "<f8"))
        scene.connect(shape_id, chan_id)
    return channel_ids


def _add_animation(
    scene: Scene, track: WeightTrack, channel_ids: list[int], times: np.ndarray, take_name: str
) -> None:
    """One stack and layer; per channel a DeformPercent curve keyed at every frame (``times``)."""
    stop = int(times[-1])
    stack_id, stack = scene.add("AnimationStack", take_name, "AnimStack", "")
    sp = stack.block("Properties70")
    for key in ("LocalStart", "ReferenceStart"):
        prop_time(sp, key, 0)
    for key in ("LocalStop", "ReferenceStop"):
        prop_time(sp, key, stop)
    layer_id, _ = scene.add("AnimationLayer", "BaseLayer", "AnimLayer", "")
    scene.connect(layer_id, stack_id)
    key_time = array(times, "<i8")
    attr_flags = array(np.array([_KEY_INTERPOLATION_LINEAR]), "<i4")
    third = np.array([_KEY_WEIGHT_THIRD], dtype=np.int32).view(np.float32)[0]
    attr_data = array(np.array([0.0, 0.0, third, 0.0], dtype=np.float32), "<f4")
    attr_refcount = array(np.array([len(times)]), "<i4")
    values = np.asarray(track.weights, dtype=np.float64) * 100.0
    for j, chan_id in enumerate(channel_ids):
        cn_id, cn = scene.add("AnimationCurveNode", "DeformPercent", "AnimCurveNode", "")
        cnp = cn.block("Properties70")
        prop(cnp, "d|DeformPercent", "Number", "", "A", f64(float(values[0, j])))
        scene.connect(cn_id, layer_id)
        scene.connect(cn_id, chan_id, "DeformPercent")
        curve_id, curve = scene.add("AnimationCurve", "", "AnimCurve", "")
        curve.add("Default", f64(float(values[0, j])))
        curve.add("KeyVer", i32(4008))
        curve.add("KeyTime", key_time)
        curve.add("KeyValueFloat", array(values[:, j], "<f4"))
        curve.add("KeyAttrFlags", attr_flags)
        curve.add("KeyAttrDataFloat", attr_data)
        curve.add("KeyAttrRefCount", attr_refcount)
        scene.connect(curve_id, cn_id, "d|DeformPercent")


def _definitions(scene: Scene) -> Node:
    definitions = Node("Definitions", children=[])
    definitions.add("Version", i32(100))
    definitions.add("Count", i32(1 + sum(scene.counts.values())))
    gs_type = definitions.block("ObjectType", string("GlobalSettings"))
    gs_type.add("Count", i32(1))
    for kind, count in scene.counts.items():
        ot = definitions.block("ObjectType", string(kind))
        ot.add("Count", i32(count))
    return definitions


def _documents(scene: Scene, take_name: str) -> Node:
    documents = Node("Documents", children=[])
    documents.add("Count", i32(1))
    doc = documents.block("Document", i64(scene.new_id()), string("Scene"), string("Scene"))
    dp = doc.block("Properties70")
    prop(dp, "SourceObject", "object", "", "")
    prop(dp, "ActiveAnimStackName", "KString", "", "", string(take_name))
    doc.add("RootNode", i64(0))
    return documents


def _takes(take_name: str, stop: int) -> Node:
    takes = Node("Takes", children=[])
    takes.add("Current", string(take_name))
    take = takes.block("Take", string(take_name))
    take.add("FileName", string(take_name.replace(" ", "_") + ".tak"))
    take.add("LocalTime", i64(0), i64(stop))
    take.add("ReferenceTime", i64(0), i64(stop))
    return takes
