"""Our FBX and GLB files opened by the readers users have: Blender, the Khronos validator, assimp.

The readers are installed by ``packaging/install_readers.sh $LIPSYNC_READERS``; a missing one
fails the test with that command.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from readers.heads import SMALL_NAMES, small_head
from readers.runner import blender_dump, gltf_validate, pyassimp_module

from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.io.export import read_track, resample_track, write_exports, write_track
from lipsync_studio.io.export.geometry import moved_vertices

TOLERANCE = 0.005
"""Largest difference allowed between a weight we wrote and the value a reader animates."""


def smooth_track(names: tuple[str, ...], n_frames: int, fps: float, seed: int = 0) -> WeightTrack:
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames)[:, None] / fps
    rate = rng.uniform(0.3, 2.0, size=len(names))
    phase = rng.uniform(0, 2 * np.pi, size=len(names))
    return WeightTrack(
        fps=fps,
        names=names,
        weights=0.5 + 0.5 * np.sin(2 * np.pi * rate * t + phase),
        head={"name": "small"},
    )


def sample_frames(n_frames: int) -> list[int]:
    return sorted({0, 1, 2, n_frames // 3, n_frames // 2, n_frames - 2, n_frames - 1})


def expected_max_delta_m(head: Head, kind: str) -> np.ndarray:
    """Each blendshape's longest vertex delta, from centimetres to metres.

    Blender's glTF importer builds the mesh from the triangles and so drops vertices none uses
    (ICT-FaceKit has 760); its FBX importer keeps them.
    """
    used = np.zeros(head.n_vertices, dtype=bool)
    used[head.triangles.ravel()] = True
    if kind == "fbx":
        used[:] = True
    return np.linalg.norm(head.deltas[:, used], axis=2).max(axis=1) * 0.01


def check_blender(dump: dict, kind: str, head: Head, track: WeightTrack, frames: list[int]) -> None:
    assert dump["names"] == list(head.blendshape_names)
    np.testing.assert_allclose(
        dump["max_delta"], expected_max_delta_m(head, kind), rtol=1e-3, atol=1e-6
    )
    for f in frames:
        np.testing.assert_allclose(
            dump["values"][str(f)], track.weights[f], atol=TOLERANCE, err_msg=f"frame {f}"
        )


@pytest.fixture(scope="module")
def small_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, WeightTrack, Head]:
    folder = tmp_path_factory.mktemp("small")
    head = small_head()
    track = smooth_track(SMALL_NAMES, 300, 100.0)
    write_exports(
        track, head, json=folder / "t.json", fbx=folder / "t.fbx", gltf=folder / "t.glb", fps=30.0
    )
    return folder, read_track(folder / "t.json"), head


def test_blender_reads_every_shape_key_and_value_from_fbx(small_files) -> None:
    folder, track, head = small_files
    frames = sample_frames(track.n_frames)
    dump = blender_dump("fbx", folder / "t.fbx", 30.0, frames)
    assert dump["scene_fps"] == pytest.approx(30.0), "GlobalSettings frame rate not applied"
    check_blender(dump, "fbx", head, track, frames)
    assert "mouthFunnel" in dump["names"], "a channel with no deltas must keep its shape key"


def test_blender_reads_every_shape_key_and_value_from_glb(small_files) -> None:
    folder, track, head = small_files
    frames = sample_frames(track.n_frames)
    dump = blender_dump("glb", folder / "t.glb", 30.0, frames)
    check_blender(dump, "glb", head, track, frames)


def test_gltf_validator_finds_no_error(small_files) -> None:
    folder, _, head = small_files
    report = gltf_validate(folder / "t.glb")
    errors = [m for m in report["issues"]["messages"] if m["severity"] == 0]
    assert report["issues"]["numErrors"] == 0, errors
    assert report["info"]["hasMorphTargets"] and report["info"]["animationCount"] == 1


def test_pyassimp_reads_the_morph_animation(small_files) -> None:
    folder, track, head = small_files
    pyassimp = pyassimp_module()
    with pyassimp.load(str(folder / "t.fbx")) as scene:
        mesh = scene.meshes[0].contents
        names = [
            mesh.mAnimMeshes[i].contents.mName.data.decode() for i in range(mesh.mNumAnimMeshes)
        ]
        assert names == list(head.blendshape_names)
        anim = scene.animations[0].contents
        assert anim.mTicksPerSecond == pytest.approx(30.0)
        assert anim.mNumMorphMeshChannels >= 1
        channel = anim.mMorphMeshChannels[0].contents
        assert channel.mNumKeys == track.n_frames
        for f in sample_frames(track.n_frames):
            key = channel.mKeys[f]
            assert key.mTime == pytest.approx(f)
            n = key.mNumValuesAndWeights
            got = np.zeros(len(names))
            for i in range(n):
                got[key.mValues[i]] = key.mWeights[i]
            np.testing.assert_allclose(got, track.weights[f], atol=TOLERANCE, err_msg=f"frame {f}")


def test_name_map_renames_channels_in_blender(tmp_path: Path) -> None:
    head = small_head()
    track = smooth_track(SMALL_NAMES, 60, 30.0, seed=3)
    name_map = tmp_path / "rig.json"
    name_map.write_text(
        json.dumps({"JawDrop": "jawOpen", "BrowsUp": ["browInnerUp_L", "browInnerUp_R"]})
    )
    write_exports(track, head, fbx=tmp_path / "rig.fbx", name_map=name_map)
    frames = [0, 17, 59]
    dump = blender_dump("fbx", tmp_path / "rig.fbx", 30.0, frames)
    assert dump["names"] == ["JawDrop", "BrowsUp"]
    for f in frames:
        w = track.weights[f]
        np.testing.assert_allclose(
            dump["values"][str(f)], [w[0], (w[3] + w[4]) / 2], atol=TOLERANCE
        )


def test_ict_round_trip_json_to_fbx_and_glb_through_lipsync_export(tmp_path: Path, ict_head: Head) -> None:
    """ICT-FaceKit, a 100 fps track resampled to 24 fps by `lipsync export`, read by the readers."""
    from lipsync_studio.cli import main

    head = ict_head
    assert head.n_blendshapes == 53 and head.n_vertices == 26719
    source = smooth_track(head.blendshape_names, 250, 100.0, seed=7)
    src = write_track(source, tmp_path / "ict.json")
    rc = main(
        [
            "export",
            str(src),
            "--head",
            "ict",
            "--fbx",
            str(tmp_path / "ict.fbx"),
            "--gltf",
            str(tmp_path / "ict.glb"),
            "--json",
            str(tmp_path / "out.json"),
        ]
    )
    assert rc == 0
    rc = main(
        [
            "export",
            str(tmp_path / "out.json"),
            "--head",
            "ict",
            "--fps",
            "24",
            "--fbx",
            str(tmp_path / "ict24.fbx"),
        ]
    )
    assert rc == 0
    expected = resample_track(read_track(src), 24.0)
    frames = sample_frames(expected.n_frames)
    dump = blender_dump("fbx", tmp_path / "ict24.fbx", 24.0, frames)
    assert len(dump["names"]) == 53
    assert dump["scene_fps"] == pytest.approx(24.0)
    check_blender(dump, "fbx", head, expected, frames)
    frames100 = sample_frames(source.n_frames)
    dump = blender_dump("glb", tmp_path / "ict.glb", 100.0, frames100)
    check_blender(dump, "glb", head, source, frames100)
    report = gltf_validate(tmp_path / "ict.glb")
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:5]
    assert sum(len(i) for i in moved_vertices(head)) < 53 * head.n_vertices / 2, "deltas not sparse"


@pytest.mark.slow
def test_pyassimp_reads_ict_fbx_channels(tmp_path: Path, ict_head: Head) -> None:
    head = ict_head
    track = smooth_track(head.blendshape_names, 40, 30.0, seed=11)
    write_exports(track, head, fbx=tmp_path / "ict.fbx")
    pyassimp = pyassimp_module()
    with pyassimp.load(str(tmp_path / "ict.fbx")) as scene:
        for wrapped in scene.meshes:
            mesh = wrapped.contents
            names = [
                mesh.mAnimMeshes[i].contents.mName.data.decode() for i in range(mesh.mNumAnimMeshes)
            ]
            assert names == list(head.blendshape_names)
        anim = scene.animations[0].contents
        channel = anim.mMorphMeshChannels[0].contents
        assert channel.mNumKeys == 40
        key = channel.mKeys[17]
        got = np.zeros(head.n_blendshapes)
        for i in range(key.mNumValuesAndWeights):
            got[key.mValues[i]] = key.mWeights[i]
        np.testing.assert_allclose(got, track.weights[17], atol=TOLERANCE)
