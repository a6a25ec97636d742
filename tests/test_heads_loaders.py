"""Heads: validation, and every loader route (the kit's folder, OBJ folders, GLB, our own npz)
against the ICT-FaceKit npz."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from shared_data import require_shared

from lipsync_studio.core.head import Head, Material
from lipsync_studio.data.heads import (
    expand_sparse_deltas,
    load_head,
    save_npz_head,
    sparse_deltas,
    triangulate_quads,
)
from lipsync_studio.errors import HeadError
from lipsync_studio.resources import shared_data_dir

ICT_NPZ = shared_data_dir() / "ict_facekit" / "ict_facekit_expressions.npz"
SUBSET = ("jawOpen", "mouthSmile_L", "eyeBlink_R", "browInnerUp_L")


@pytest.fixture(scope="module")
def ict_raw() -> dict[str, np.ndarray]:
    require_shared("ict_facekit", "ict_facekit_expressions.npz")
    with np.load(ICT_NPZ, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _tiny_head(**overrides: object) -> Head:
    args: dict[str, object] = dict(
        name="tiny",
        neutral=np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32),
        triangles=np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], dtype=np.int32),
        blendshape_names=("a", "b"),
        deltas=np.zeros((2, 4, 3), dtype=np.float32),
        landmark_vertices=np.zeros(68, dtype=np.int64),
        face_material=np.zeros(4, dtype=np.int16),
        materials=(Material("skin", "skin", (0.6, 0.4, 0.3)),),
    )
    args.update(overrides)
    return Head(**args)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"deltas": np.zeros((2, 5, 3), dtype=np.float32)}, "deltas must be"),
        ({"blendshape_names": ("a",)}, "deltas must be"),
        ({"deltas": np.full((2, 4, 3), np.nan, dtype=np.float32)}, "non-finite deltas"),
        ({"neutral": np.full((4, 3), np.inf, dtype=np.float32)}, "non-finite"),
        ({"landmark_vertices": np.full(68, 4, dtype=np.int64)}, "landmark vertex indices"),
        ({"landmark_vertices": np.zeros(67, dtype=np.int64)}, "68 landmark"),
        (
            {
                "triangles": np.array([[0, 1, 9]], dtype=np.int32),
                "face_material": np.zeros(1, dtype=np.int16),
            },
            "triangle indices",
        ),
        ({"face_material": np.zeros(3, dtype=np.int16)}, "face_material"),
    ],
)
def test_validation_raises_head_error(overrides: dict[str, object], message: str) -> None:
    with pytest.raises(HeadError, match=message):
        _tiny_head(**overrides)


def test_bad_npz_names_the_file(tmp_path: Path) -> None:
    head = _tiny_head()
    path = save_npz_head(head, tmp_path / "h.npz")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["landmark_vertices"] = np.full(68, 99, dtype=np.int64)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(HeadError, match=r"bad\.npz.*landmark vertex indices"):
        load_head(bad)


def test_unknown_sources_raise(tmp_path: Path) -> None:
    with pytest.raises(HeadError, match="does not exist"):
        load_head(tmp_path / "nope.npz")
    (tmp_path / "head.fbx").write_bytes(b"x")
    with pytest.raises(HeadError, match="unknown head format"):
        load_head(tmp_path / "head.fbx")
    with pytest.raises(HeadError, match="neutral.obj"):
        load_head(tmp_path)
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(HeadError, match="neither"):
        load_head(tmp_path / "other.npz")


def test_sparse_deltas_round_trip(rng: np.random.Generator) -> None:
    d = np.zeros((3, 50, 3), dtype=np.float32)
    d[0, rng.choice(50, 7, replace=False)] = rng.normal(size=(7, 3))
    d[2, :5] = rng.normal(size=(5, 3))
    offsets, verts, values = sparse_deltas(d)
    assert list(np.diff(offsets)) == [7, 0, 5]
    np.testing.assert_array_equal(expand_sparse_deltas(offsets, verts, values, 50), d)
    with pytest.raises(HeadError, match="delta vertex indices"):
        expand_sparse_deltas(offsets, verts + 50, values, 50)


def test_triangulate_quads_keeps_triangles_and_splits_quads() -> None:
    faces = np.array([[0, 1, 2, 3], [4, 5, 6, -1]])
    tris, origin = triangulate_quads(faces)
    assert tris.tolist() == [[0, 1, 2], [0, 2, 3], [4, 5, 6]]
    assert origin.tolist() == [0, 0, 1]


# ---------------------------------------------------------------------------------------------
# ICT-FaceKit and the other loaders
# ---------------------------------------------------------------------------------------------


def test_ict_npz(ict_head: Head, ict_raw: dict[str, np.ndarray]) -> None:
    faces = ict_raw["faces"]
    n_quads = int((faces[:, 3] >= 0).sum())
    kept = np.isin(ict_raw["face_material"], [8, 9, 10], invert=True)  # transparent overlays dropped
    expected_tris = int(kept.sum() + (kept & (faces[:, 3] >= 0)).sum())
    assert n_quads > 0 and ict_head.triangles.shape == (expected_tris, 3)
    assert ict_head.n_vertices == ict_raw["neutral"].shape[0]
    np.testing.assert_array_equal(ict_head.landmark_vertices, ict_raw["landmarks_multipie68"])
    kinds = {m.kind for m in ict_head.materials}
    assert {"skin", "teeth", "gums", "sclera", "iris", "lashes"} <= kinds
    assert ict_head.uv is None and "uv_dropped" in ict_head.extras
    # _L is the character's left, +x: eyeBlink_L moves vertices at x > 0
    d = ict_head.deltas[ict_head.blendshape_names.index("eyeBlink_L")]
    moved = np.linalg.norm(d, axis=1) > 0.2
    assert np.all(ict_head.neutral[moved, 0] > 0)


def _obj_text(v: np.ndarray, tris: np.ndarray, groups: list[tuple[str, np.ndarray]] | None) -> str:
    lines = ["mtllib materials.mtl"] if groups else []
    lines += [f"v {a:.7f} {b:.7f} {c:.7f}" for a, b, c in v]
    if groups is None:
        groups = [("", np.arange(len(tris)))]
    for name, idx in groups:
        if name:
            lines.append(f"usemtl {name}")
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in tris[idx]]
    return "\n".join(lines) + "\n"


def _same_triangles(a: Head, b: Head) -> None:
    def key(h: Head) -> np.ndarray:
        kinds = np.array([m.kind for m in h.materials])[h.face_material]
        rows = np.sort(h.triangles, axis=1)
        order = np.lexsort(rows.T[::-1])
        return np.column_stack([rows[order], np.unique(kinds, return_inverse=True)[1][order]])

    np.testing.assert_array_equal(key(a), key(b))


def _kit_obj_text(v: np.ndarray, raw: dict[str, np.ndarray]) -> str:
    """An OBJ as the kit publishes it: quads and triangles, per-corner UVs, one usemtl per group."""
    faces, faces_uv, mats = raw["faces"], raw["faces_uv"], raw["face_material"]
    lines = ["mtllib materials.mtl"]
    lines += [f"v {a:.7f} {b:.7f} {c:.7f}" for a, b, c in v]
    lines += [f"vt {a:.6f} {b:.6f}" for a, b in raw["uv"]]
    for m, name in enumerate(raw["materials"]):
        lines.append(f"usemtl {name}")
        for face, corner_uv in zip(faces[mats == m], faces_uv[mats == m], strict=True):
            n = 3 if face[3] < 0 else 4
            lines.append("f " + " ".join(f"{face[k] + 1}/{corner_uv[k] + 1}" for k in range(n)))
    return "\n".join(lines) + "\n"


def test_ict_kit_folder_matches_npz(tmp_path: Path, ict_head: Head, ict_raw: dict[str, np.ndarray]) -> None:
    folder = tmp_path / "FaceXModel"
    folder.mkdir()
    text = "".join(f"newmtl {m}\nKd 0.5 0.5 0.5\n" for m in ict_raw["materials"])
    (folder / "materials.mtl").write_text(text)
    (folder / "generic_neutral_mesh.obj").write_text(_kit_obj_text(ict_raw["neutral"], ict_raw))
    for name in SUBSET:
        j = list(ict_raw["expression_names"]).index(name)
        shape = ict_raw["neutral"] + ict_raw["expression_deltas"][j]
        (folder / f"{name}.obj").write_text(_kit_obj_text(shape, ict_raw))
    config = json.loads(str(ict_raw["vertex_indices_json"]))
    config["expressions"] = list(SUBSET)
    (folder / "vertex_indices.json").write_text(json.dumps(config))

    head = load_head(folder)
    assert head.blendshape_names == SUBSET
    np.testing.assert_allclose(head.neutral, ict_head.neutral, atol=1e-5)
    for j, name in enumerate(SUBSET):
        np.testing.assert_allclose(
            head.deltas[j], ict_head.deltas[ict_head.blendshape_names.index(name)], atol=2e-5
        )
    np.testing.assert_array_equal(head.landmark_vertices, ict_head.landmark_vertices)
    _same_triangles(head, ict_head)
    dropped = head.extras["dropped_materials"]
    assert isinstance(dropped, list) and sorted(dropped) == [
        "M_EyeBlend",
        "M_EyeOcclusion",
        "M_LacrimalFluid",
    ]


def test_ict_kit_folder_errors(tmp_path: Path, ict_head: Head, ict_raw: dict[str, np.ndarray]) -> None:
    folder = tmp_path / "kit"
    folder.mkdir()
    small = np.arange(30)
    (folder / "generic_neutral_mesh.obj").write_text(
        _obj_text(ict_head.neutral, ict_head.triangles[small], None)
    )
    with pytest.raises(HeadError, match="vertex_indices.json is missing"):
        load_head(folder)
    config = json.loads(str(ict_raw["vertex_indices_json"]))
    config["expressions"] = ["jawOpen"]
    (folder / "vertex_indices.json").write_text(json.dumps(config))
    with pytest.raises(HeadError, match="jawOpen"):
        load_head(folder)


def test_obj_folder_matches_npz(tmp_path: Path, ict_head: Head) -> None:
    folder = tmp_path / "objs"
    folder.mkdir()
    (folder / "neutral.obj").write_text(_obj_text(ict_head.neutral, ict_head.triangles, None))
    for name in SUBSET:
        shape = ict_head.neutral + ict_head.deltas[ict_head.blendshape_names.index(name)]
        (folder / f"{name}.obj").write_text(_obj_text(shape, ict_head.triangles, None))
    (folder / "landmarks.json").write_text(json.dumps({"landmarks": ict_head.landmark_vertices.tolist()}))
    head = load_head(folder)
    assert head.blendshape_names == tuple(sorted(SUBSET))
    np.testing.assert_allclose(head.neutral, ict_head.neutral, atol=1e-5)
    for j, name in enumerate(head.blendshape_names):
        np.testing.assert_allclose(
            head.deltas[j], ict_head.deltas[ict_head.blendshape_names.index(name)], atol=2e-5
        )
    np.testing.assert_array_equal(head.landmark_vertices, ict_head.landmark_vertices)
    np.testing.assert_array_equal(np.sort(head.triangles, axis=1), np.sort(ict_head.triangles, axis=1))


def test_obj_folder_errors(tmp_path: Path, ict_head: Head) -> None:
    folder = tmp_path / "objs"
    folder.mkdir()
    tris = ict_head.triangles[:200]
    used = np.unique(tris)
    remap = np.zeros(ict_head.n_vertices, dtype=np.int64)
    remap[used] = np.arange(used.size)
    v, t = ict_head.neutral[used], remap[tris]
    (folder / "neutral.obj").write_text(_obj_text(v, t, None))
    (folder / "jawOpen.obj").write_text(_obj_text(v, t, None))
    with pytest.raises(HeadError, match="landmarks.json is missing"):
        load_head(folder)
    (folder / "landmarks.json").write_text(json.dumps({"landmarks": [0] * 68}))
    (folder / "short.obj").write_text(_obj_text(v[:-5], t[np.all(t < len(v) - 5, axis=1)], None))
    with pytest.raises(HeadError, match=r"short\.obj.*vertices but the neutral mesh has"):
        load_head(folder)
    (folder / "short.obj").unlink()
    (folder / "landmarks.json").write_text(json.dumps({"landmarks": [len(v) + 3] * 68}))
    with pytest.raises(HeadError, match="landmark vertex indices"):
        load_head(folder)


def _write_glb(path: Path, head: Head, names: tuple[str, ...], deltas: np.ndarray | None = None) -> None:
    """A GLB with one primitive and a morph target per name (deltas default to the head's)."""
    import pygltflib

    pos = head.neutral.astype(np.float32)
    idx = head.triangles.astype(np.uint32).ravel()
    source = head.deltas if deltas is None else deltas
    targets = [source[head.blendshape_names.index(n)].astype(np.float32) for n in names]
    blobs = [idx.tobytes(), pos.tobytes()] + [t.tobytes() for t in targets]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in blobs])])
    views = [
        pygltflib.BufferView(buffer=0, byteOffset=int(offsets[0]), byteLength=len(blobs[0]), target=34963)
    ] + [
        pygltflib.BufferView(buffer=0, byteOffset=int(offsets[k]), byteLength=len(blobs[k]), target=34962)
        for k in range(1, len(blobs))
    ]
    accessors = [
        pygltflib.Accessor(bufferView=0, componentType=5125, count=int(idx.size), type="SCALAR"),
        pygltflib.Accessor(
            bufferView=1,
            componentType=5126,
            count=len(pos),
            type="VEC3",
            min=pos.min(0).tolist(),
            max=pos.max(0).tolist(),
        ),
    ] + [
        pygltflib.Accessor(
            bufferView=2 + k,
            componentType=5126,
            count=len(pos),
            type="VEC3",
            min=np.nanmin(t, axis=0).tolist(),
            max=np.nanmax(t, axis=0).tolist(),
        )
        for k, t in enumerate(targets)
    ]
    prim = pygltflib.Primitive(
        attributes=pygltflib.Attributes(POSITION=1),
        indices=0,
        targets=[{"POSITION": 2 + k} for k in range(len(targets))],
        material=0,
    )
    gltf = pygltflib.GLTF2(
        scene=0,
        scenes=[pygltflib.Scene(nodes=[0])],
        nodes=[pygltflib.Node(mesh=0)],
        meshes=[pygltflib.Mesh(name="ict", primitives=[prim], extras={"targetNames": list(names)})],
        materials=[pygltflib.Material(name="M_Face")],
        accessors=accessors,
        bufferViews=views,
        buffers=[pygltflib.Buffer(byteLength=int(offsets[-1]))],
    )
    gltf.set_binary_blob(b"".join(blobs))
    gltf.save_binary(str(path))


def test_glb_matches_npz(tmp_path: Path, ict_head: Head) -> None:
    path = tmp_path / "ict.glb"
    _write_glb(path, ict_head, SUBSET)
    with pytest.raises(HeadError, match=r"ict\.landmarks\.json is missing"):
        load_head(path)
    (tmp_path / "ict.landmarks.json").write_text(
        json.dumps({"landmarks": ict_head.landmark_vertices.tolist()})
    )
    head = load_head(path)
    assert head.blendshape_names == SUBSET
    np.testing.assert_array_equal(head.neutral, ict_head.neutral)
    np.testing.assert_array_equal(head.triangles, ict_head.triangles)
    for j, name in enumerate(SUBSET):
        np.testing.assert_array_equal(head.deltas[j], ict_head.deltas[ict_head.blendshape_names.index(name)])
    np.testing.assert_array_equal(head.landmark_vertices, ict_head.landmark_vertices)


def test_glb_non_finite_target(tmp_path: Path, ict_head: Head) -> None:
    deltas = ict_head.deltas.copy()
    deltas[ict_head.blendshape_names.index("jawOpen"), 10] = np.nan
    path = tmp_path / "bad.glb"
    _write_glb(path, ict_head, ("jawOpen",), deltas)
    (tmp_path / "bad.landmarks.json").write_text(
        json.dumps({"landmarks": ict_head.landmark_vertices.tolist()})
    )
    with pytest.raises(HeadError, match=r"bad\.glb.*non-finite deltas in blendshapes jawOpen"):
        load_head(path)


def test_own_npz_round_trip(tmp_path: Path, ict_head: Head) -> None:
    path = save_npz_head(ict_head, tmp_path / "ict_own.npz")
    head = load_head(path)
    np.testing.assert_array_equal(head.neutral, ict_head.neutral)
    np.testing.assert_array_equal(head.triangles, ict_head.triangles)
    assert head.blendshape_names == ict_head.blendshape_names
    small = np.abs(ict_head.deltas).max(axis=2) <= 1e-5
    np.testing.assert_array_equal(head.deltas[~small], ict_head.deltas[~small])
    assert np.abs(head.deltas[small]).max() == 0.0
    assert [m.kind for m in head.materials] == [m.kind for m in ict_head.materials]
