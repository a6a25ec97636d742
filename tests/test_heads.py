"""Heads: validation, every loader route against the ICT-FaceKit npz, and the default head."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from shared_data import require_shared

from lipsync_studio.core.head import Head, Material
from lipsync_studio.data.heads import (
    KIND_COLORS,
    derive_untextured_materials,
    expand_sparse_deltas,
    load_head,
    save_npz_head,
    sparse_deltas,
    triangulate_quads,
)
from lipsync_studio.errors import HeadError
from lipsync_studio.resources import default_head_path, shared_data_dir

ICT_NPZ = shared_data_dir() / "ict_facekit" / "ict_facekit_expressions.npz"
GRID_UTTS = shared_data_dir() / "grid_s1" / "utts"
SUBSET = ("jawOpen", "mouthSmile_L", "eyeBlink_R", "browInnerUp_L")


@pytest.fixture(scope="module")
def ict_raw() -> dict[str, np.ndarray]:
    require_shared("ict_facekit", "ict_facekit_expressions.npz")
    with np.load(ICT_NPZ, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def default() -> Head:
    return load_head()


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


# ICT-FaceKit materials derived from geometry (iris, pupil, lips)
# ---------------------------------------------------------------------------------------------


def _kinds(head: Head) -> np.ndarray:
    return np.array([m.kind for m in head.materials])[head.face_material]


def test_ict_iris_and_pupil_sit_at_the_front_of_each_eyeball(ict_head: Head) -> None:
    derived = ict_head.extras["derived_materials"]
    assert isinstance(derived, dict)
    eyes = derived["eyes"]
    assert isinstance(eyes, list) and len(eyes) == 2
    kinds = _kinds(ict_head)
    centroids = ict_head.neutral[ict_head.triangles].mean(axis=1)
    eye_faces = np.isin(kinds, ["sclera", "iris", "pupil"])
    sides = []
    for eye in eyes:
        centre = np.asarray(eye["centre"])
        radius = float(eye["radius"])
        # the two eyeballs are found apart, at plausible eye positions and sizes (cm)
        assert 1.0 < radius < 2.0 and 2.0 < abs(centre[0]) < 4.5
        mine = eye_faces & (np.linalg.norm(centroids - centre, axis=1) < 1.5 * radius)
        direction = centroids - centre
        cos = direction[:, 2] / np.linalg.norm(direction, axis=1)
        iris, pupil, sclera = mine & (kinds == "iris"), mine & (kinds == "pupil"), mine & (kinds == "sclera")
        # angles from the outer shell's centre; the inner shell's lies 0.1 cm deeper
        assert np.all(cos[iris] > np.cos(np.radians(30.0))) and np.all(cos[pupil] > np.cos(np.radians(12.0)))
        assert np.all(cos[sclera] < np.cos(np.radians(22.0)))
        # the frontmost point of the eyeball is pupil, and the pupil is centred on the eyeball
        assert kinds[np.flatnonzero(mine)[np.argmax(centroids[mine, 2])]] == "pupil"
        np.testing.assert_allclose(centroids[pupil, :2].mean(axis=0), centre[:2], atol=0.1)
        assert 0 < pupil.sum() < iris.sum() < sclera.sum()
        counts = eye["triangles"]
        assert isinstance(counts, dict)
        assert (counts["iris"], counts["pupil"]) == (int(iris.sum()), int(pupil.sum()))
        sides.append(np.sign(centre[0]))
    assert sorted(sides) == [-1.0, 1.0]
    # only the derived caps are iris: the kit's whole-sphere iris shells were split up
    assert not np.any((kinds == "iris") & ~eye_faces)


def test_ict_lips_lie_inside_the_outer_lip_contour(ict_head: Head) -> None:
    kinds = _kinds(ict_head)
    lips = kinds == "lips"
    lm = ict_head.neutral[ict_head.landmark_vertices]
    centroids = ict_head.neutral[ict_head.triangles[lips]].mean(axis=1)
    assert 200 < lips.sum() < 3000
    # within the mouth corners (48, 54) and between the top of the upper lip and the bottom of the
    # lower lip, in front of every tooth
    assert np.all((centroids[:, 0] > lm[48, 0]) & (centroids[:, 0] < lm[54, 0]))
    assert np.all((centroids[:, 1] > lm[48:60, 1].min()) & (centroids[:, 1] < lm[48:60, 1].max()))
    teeth_front = ict_head.neutral[np.unique(ict_head.triangles[kinds == "teeth"]), 2].max()
    assert np.all(centroids[:, 2] > teeth_front)
    # the middle of both lips (inner-lip landmarks 62, 66) is lips; the nose tip (30) and chin (8) are not
    for landmark, kind in ((62, "lips"), (66, "lips"), (30, "skin"), (8, "skin")):
        touching = np.any(ict_head.triangles == ict_head.landmark_vertices[landmark], axis=1)
        assert set(kinds[touching]) == {kind}, landmark
    derived = ict_head.extras["derived_materials"]
    assert isinstance(derived, dict) and isinstance(derived["lips"], dict)
    assert derived["lips"]["triangles"] == int(lips.sum())
    lip_material = next(m for m in ict_head.materials if m.kind == "lips")
    assert lip_material.color == KIND_COLORS["lips"]


def test_derivation_leaves_existing_parts_alone(ict_head: Head) -> None:
    face_material, materials, derived = derive_untextured_materials(
        ict_head.neutral,
        ict_head.triangles,
        ict_head.face_material,
        ict_head.materials,
        ict_head.landmark_vertices,
    )
    assert derived["eyes"] == [] and derived["lips"] is None
    np.testing.assert_array_equal(face_material, ict_head.face_material)
    assert materials == ict_head.materials
    with pytest.raises(HeadError, match="pupil_half_angle"):
        derive_untextured_materials(
            ict_head.neutral,
            ict_head.triangles,
            ict_head.face_material,
            ict_head.materials,
            ict_head.landmark_vertices,
            iris_half_angle=5.0,
            pupil_half_angle=9.0,
        )


# ---------------------------------------------------------------------------------------------
# the default head
# ---------------------------------------------------------------------------------------------

ALL_39 = (
    "jawOpen jawForward jawLeft jawRight mouthClose mouthFunnel mouthPucker mouthLeft mouthRight "
    "mouthSmile_L mouthSmile_R mouthFrown_L mouthFrown_R mouthDimple_L mouthDimple_R mouthStretch_L "
    "mouthStretch_R mouthRollLower mouthRollUpper mouthShrugLower mouthShrugUpper mouthPress_L "
    "mouthPress_R mouthLowerDown_L mouthLowerDown_R mouthUpperUp_L mouthUpperUp_R cheekPuff "
    "cheekSquint_L cheekSquint_R noseSneer_L noseSneer_R browDown_L browDown_R browInnerUp "
    "browOuterUp_L browOuterUp_R eyeBlink_L eyeBlink_R"
).split()


def _delta(head: Head, name: str) -> np.ndarray:
    return head.deltas[head.blendshape_names.index(name)]


def test_default_head_file(default: Head) -> None:
    path = default_head_path()
    assert path.stat().st_size < 2.5e6
    assert default.n_vertices >= 5000
    assert sorted(default.blendshape_names) == sorted(ALL_39)
    kinds = {m.kind for m in default.materials}
    assert {"skin", "lips", "teeth", "gums", "tongue", "mouth", "sclera", "iris", "pupil", "brows"} <= kinds
    used = {default.materials[i].kind for i in np.unique(default.face_material)}
    assert {"skin", "lips", "teeth", "gums", "tongue", "mouth", "sclera", "iris", "pupil", "brows"} <= used


def _moved_centroid(head: Head, name: str) -> tuple[np.ndarray, float]:
    d = np.linalg.norm(_delta(head, name), axis=1)
    return (head.neutral * d[:, None]).sum(axis=0) / d.sum(), float(d.max())


# (x sign, y range of the displacement-weighted centroid) for each shape; the default head's
# mouth slit is at y = -3.2, eyes at y = 3.45, brows near y = 6.
REGIONS: dict[str, tuple[int, float, float]] = {
    **{n: (0, -8.0, -1.5) for n in ("jawOpen", "jawForward", "jawLeft", "jawRight")},
    **{
        n: (0, -5.0, -1.5)
        for n in (
            "mouthClose",
            "mouthFunnel",
            "mouthPucker",
            "mouthLeft",
            "mouthRight",
            "mouthRollLower",
            "mouthRollUpper",
            "mouthShrugUpper",
        )
    },
    "mouthShrugLower": (0, -6.5, -3.0),
    "cheekPuff": (0, -4.0, 0.0),
    "browInnerUp": (0, 4.5, 7.5),
}
for _stem, _lo, _hi in (
    ("mouthSmile", -4.5, -1.0),
    ("mouthFrown", -5.0, -2.0),
    ("mouthDimple", -5.0, -2.0),
    ("mouthStretch", -5.0, -2.0),
    ("mouthPress", -5.0, -1.5),
    ("mouthLowerDown", -5.5, -3.1),
    ("mouthUpperUp", -3.2, -1.0),
    ("cheekSquint", 0.8, 3.0),
    ("noseSneer", -1.5, 1.5),
    ("browDown", 4.5, 7.5),
    ("browOuterUp", 4.5, 7.5),
    ("eyeBlink", 2.8, 5.0),
):
    REGIONS[f"{_stem}_L"] = (1, _lo, _hi)
    REGIONS[f"{_stem}_R"] = (-1, _lo, _hi)


@pytest.mark.parametrize("name", ALL_39)
def test_default_blendshape_region(default: Head, name: str) -> None:
    side, lo, hi = REGIONS[name]
    centroid, peak = _moved_centroid(default, name)
    assert 0.2 < peak < 5.0, f"{name} peak displacement {peak:.2f} cm"
    assert lo < centroid[1] < hi, f"{name} moves around y = {centroid[1]:.2f}, expected ({lo}, {hi})"
    if side:
        assert side * centroid[0] > 1.0, (
            f"{name} should move the {'left (+x)' if side > 0 else 'right (-x)'} side"
        )
        mirror = name[:-1] + ("R" if name.endswith("L") else "L")
        a = np.abs(_delta(default, name)).sum()
        b = np.abs(_delta(default, mirror)).sum()
        assert abs(a - b) < 0.02 * a, "left and right shapes must mirror each other"
    else:
        assert abs(centroid[0]) < 0.3 or name in ("jawLeft", "jawRight", "mouthLeft", "mouthRight")


def _lm_delta(head: Head, name: str) -> np.ndarray:
    return _delta(head, name)[head.landmark_vertices]


def test_jaw_open(default: Head, ict_head: Head) -> None:
    d = _lm_delta(default, "jawOpen")
    assert d[8, 1] < -1.5, "the chin (landmark 8) must drop"
    gap = d[62, 1] - d[66, 1]
    assert gap > 1.5, f"inner lips 62/66 must separate, got {gap:.2f} cm"
    assert np.linalg.norm(d[62]) < 0.2, "the upper inner lip stays with the skull"
    assert np.abs(_delta(default, "jawOpen")[default.neutral[:, 1] > 0.5]).max() < 0.05
    ict_chin = np.linalg.norm(_lm_delta(ict_head, "jawOpen")[8])
    ours = np.linalg.norm(d[8])
    assert 0.5 * ict_chin < ours < 1.5 * ict_chin, f"chin moves {ours:.2f} cm, ICT-FaceKit {ict_chin:.2f} cm"
    # the lower teeth ride with the jaw, the upper teeth do not
    kinds = np.array([m.kind for m in default.materials])[default.face_material]
    teeth = np.unique(default.triangles[kinds == "teeth"])
    lower = teeth[default.neutral[teeth, 1] < -3.5]
    upper = teeth[default.neutral[teeth, 1] > -3.25]
    jaw = _delta(default, "jawOpen")
    assert lower.size and upper.size
    assert np.all(jaw[lower, 1] < -0.5) and np.abs(jaw[upper]).max() < 1e-6


def test_eye_blink(default: Head) -> None:
    for name, side, upper_lid, lower_lid in (
        ("eyeBlink_L", 1, (43, 44), (46, 47)),
        ("eyeBlink_R", -1, (37, 38), (40, 41)),
    ):
        d = _delta(default, name)
        lm = _lm_delta(default, name)
        assert np.all(lm[list(upper_lid), 1] < -0.4), f"{name}: the upper lid margin must come down"
        gap_before = (
            default.landmarks_3d()[list(upper_lid), 1].mean()
            - default.landmarks_3d()[list(lower_lid), 1].mean()
        )
        after = default.landmarks_3d() + lm
        gap_after = after[list(upper_lid), 1].mean() - after[list(lower_lid), 1].mean()
        assert gap_after < 0.3 * gap_before
        moved = np.linalg.norm(d, axis=1) > 1e-4
        assert np.all(side * default.neutral[moved, 0] > 0), f"{name} moves only its own side"
        assert not np.any(moved & (default.neutral[:, 1] < 1.0)), f"{name} moves nothing below the eye"


@pytest.mark.parametrize(
    "name, landmark, axis, sign",
    [
        ("mouthSmile_L", 54, 1, 1),
        ("mouthSmile_R", 48, 1, 1),
        ("mouthSmile_L", 54, 0, 1),
        ("mouthFrown_L", 54, 1, -1),
        ("mouthFrown_R", 48, 1, -1),
        ("mouthDimple_L", 54, 2, -1),
        ("mouthStretch_L", 54, 0, 1),
        ("mouthStretch_R", 48, 0, -1),
        ("mouthPucker", 54, 0, -1),
        ("mouthPucker", 48, 0, 1),
        ("mouthPucker", 51, 2, 1),
        ("mouthFunnel", 51, 2, 1),
        ("mouthFunnel", 57, 1, -1),
        ("mouthFunnel", 51, 1, 1),
        ("mouthLeft", 62, 0, 1),
        ("mouthRight", 62, 0, -1),
        ("mouthClose", 66, 1, 1),
        ("mouthRollLower", 57, 2, -1),
        ("mouthRollUpper", 51, 2, -1),
        ("mouthShrugLower", 57, 1, 1),
        ("mouthShrugUpper", 51, 1, 1),
        ("mouthPress_L", 65, 1, 1),
        ("mouthPress_R", 67, 1, 1),
        ("mouthLowerDown_L", 56, 1, -1),
        ("mouthLowerDown_R", 58, 1, -1),
        ("mouthUpperUp_L", 52, 1, 1),
        ("mouthUpperUp_R", 50, 1, 1),
        ("noseSneer_L", 35, 1, 1),
        ("noseSneer_R", 31, 1, 1),
        ("browDown_L", 24, 1, -1),
        ("browDown_R", 19, 1, -1),
        ("browInnerUp", 21, 1, 1),
        ("browInnerUp", 22, 1, 1),
        ("browOuterUp_L", 26, 1, 1),
        ("browOuterUp_R", 17, 1, 1),
        ("jawForward", 8, 2, 1),
        ("jawLeft", 8, 0, 1),
        ("jawRight", 8, 0, -1),
    ],
)
def test_default_blendshape_direction(default: Head, name: str, landmark: int, axis: int, sign: int) -> None:
    move = _lm_delta(default, name)[landmark, axis]
    assert sign * move > 0.03, f"{name} moves landmark {landmark} along axis {axis} by {move:.3f} cm"


def test_cheek_shapes(default: Head) -> None:
    v = default.neutral
    puff = _delta(default, "cheekPuff")
    cheek = (np.abs(v[:, 0]) > 3.5) & (v[:, 1] > -4.0) & (v[:, 1] < -1.0) & (v[:, 2] > 5.0)
    assert np.all(np.sign(puff[cheek, 0]) == np.sign(v[cheek, 0])) and np.abs(puff[cheek, 0]).max() > 0.5
    squint = _delta(default, "cheekSquint_L")
    under_eye = (v[:, 0] > 2.5) & (v[:, 0] < 4.5) & (v[:, 1] > 1.0) & (v[:, 1] < 2.5) & (v[:, 2] > 7.0)
    assert squint[under_eye, 1].mean() > 0.1


def _similarity_align(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity transform of src (n, 2) onto dst (n, 2) (Umeyama)."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    u, s, vt = np.linalg.svd(a.T @ b)
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ d @ vt
    scale = float((s * np.diag(d)).sum() / (a**2).sum())
    return scale * a @ rot + mu_d


def _grid_neutral() -> np.ndarray:
    """A GRID s1 rest shape: the first frame (silence before the command) of 40 utterances,
    aligned to the first and averaged, in image pixels with y down."""
    require_shared("grid_s1", "utts")
    files = sorted(GRID_UTTS.glob("*.npz"))[:40]
    shapes = []
    for f in files:
        with np.load(f, allow_pickle=False) as z:
            frame = z["landmarks"][0].astype(np.float64)
        if np.all(np.isfinite(frame)):
            shapes.append(frame)
    ref = shapes[0]
    return np.mean([_similarity_align(s, ref) for s in shapes], axis=0)


def _layout_error(head: Head, target: np.ndarray) -> float:
    projected = head.landmarks_3d()[:, :2] * np.array([1.0, -1.0])  # frontal camera, image y down
    aligned = _similarity_align(projected, target)
    iod = np.linalg.norm(target[36:42].mean(axis=0) - target[42:48].mean(axis=0))
    return float(np.linalg.norm(aligned - target, axis=1).mean() / iod)


def test_default_landmarks_match_grid_layout(default: Head, ict_head: Head) -> None:
    target = _grid_neutral()
    ours = _layout_error(default, target)
    theirs = _layout_error(ict_head, target)
    # 0.10 inter-ocular distances is about 4 px on GRID's 40 px inter-ocular span: a landmark in
    # the wrong place (an eye corner on the brow, a jaw point on the ear) costs far more, while
    # ICT-FaceKit, a scanned real head, itself sits at about 0.07 from this speaker.
    assert ours < 0.10, f"default head landmarks are {ours:.3f} IOD from GRID's layout (ICT: {theirs:.3f})"
    assert ours < theirs + 0.04
    # and the order is iBUG's: image-left is the subject's right (-x)
    lm = default.landmarks_3d()
    assert lm[0, 0] < 0 < lm[16, 0] and lm[36, 0] < lm[39, 0] < 0 < lm[42, 0] < lm[45, 0]
    assert lm[48, 0] < lm[51, 0] < lm[54, 0] and lm[51, 1] > lm[62, 1] >= lm[66, 1] > lm[57, 1]


def test_default_landmarks_sit_on_skin(default: Head) -> None:
    kinds = np.array([m.kind for m in default.materials])[default.face_material]
    surface = np.unique(default.triangles[np.isin(kinds, ["skin", "lips", "brows"])])
    assert np.all(np.isin(default.landmark_vertices, surface))
    assert len(set(default.landmark_vertices.tolist())) == 68


def test_default_head_npz_has_no_pickles() -> None:
    with np.load(default_head_path(), allow_pickle=False) as z:
        assert str(z["format"]) == "lipsync-studio.head"
        assert all(z[k].dtype != object for k in z.files)
        dense = z["neutral"].shape[0] * len(z["blendshape_names"])
        assert z["delta_vertices"].size < 0.5 * dense, "deltas are stored sparsely"
