"""The Blender add-on baking onto the default head, imported from our own GLB, in Blender 5.0.1
(``readers/blender_addon_driver.py``): at every frame the values of ``lipsync convert --fps 24``
run here with the same options; the file's audio becomes a sound strip; a second bake replaces
the first; each bake is one undo step; keys with other names through a name map; the refusals,
each one line; and an FBX exported by Blender reads back with the same keys."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from blender_helpers import FPS, START, TOLERANCE, columns, convert, run_blender, script, settings
from readers.runner import blender_dump

MAPPED = {
    "jawOpen": "JawDrop",
    "mouthClose": "LipsTogether",
    "mouthSmile_L": "Smiles",
    "mouthSmile_R": "SmileRightSide",
    "browInnerUp": "BrowsUp",
}
NAME_MAP = {
    "JawDrop": "jawOpen",
    "LipsTogether": "mouthClose",
    "Smiles": ["mouthSmile_L", "mouthSmile_R"],
    "BrowsUp": "browInnerUp",
    "NotOnThisMesh": "jawForward",
}


@pytest.fixture(scope="module")
def default_head_bakes(
    addon_zip: Path, first_reference, tmp_path_factory: pytest.TempPathFactory
) -> dict[str, Any]:
    """One Blender session on the default head (imported from our GLB) and copies of it."""
    folder = tmp_path_factory.mktemp("bake_default")
    first, glb, utt = first_reference
    fps = ["--fps", str(FPS)]
    second_options = [
        "--history",
        "5",
        "--articulation",
        "0.5",
        "--beta",
        "4",
        "--solver",
        "qp",
        "--shapes",
        "mouth",
    ]
    second = convert(utt, folder / "b.json", *fps, *second_options)
    (folder / "map.json").write_text(json.dumps(NAME_MAP))
    mapped = convert(utt, folder / "m.json", *fps, "--name-map", str(folder / "map.json"))
    frames = list(range(START, START + len(first["weights"])))
    broken = script(folder, "broken-lipsync", 'echo "Segmentation fault" >&2\nexit 139\n')
    state = {"do": "state", "frames": frames}
    plan = {
        "scene": "bake",
        "zip": str(addon_zip),
        "fps": FPS,
        "frame_start": START,
        "command": None,
        "steps": [
            {"do": "import", "path": str(glb), "name": "head"},
            state | {"object": "head", "label": "before"},
            {"do": "bake", "object": "head", "label": "first", "options": settings(utt)},
            state | {"object": "head", "label": "first"},
            {
                "do": "bake",
                "object": "head",
                "label": "second",
                "options": settings(
                    utt, audio_file="", history=5, articulation=0.5, beta=4.0, solver="qp", shapes="mouth"
                ),
            },
            state | {"object": "head", "label": "second"},
            {"do": "export_fbx", "object": "head", "path": str(folder / "baked.fbx")},
            {"do": "undo"},
            state | {"object": "head", "label": "one undo"},
            {"do": "undo"},
            state | {"object": "head", "label": "two undos"},
            {"do": "copy", "from": "head", "name": "mapped", "renames": MAPPED},
            {
                "do": "hand_keys",
                "object": "mapped",
                "key": "JawDrop",
                "keys": [[5, 0.25, "CONSTANT"], [200, 0.75, "BEZIER"], [40, 0.5, "CONSTANT"]],
            },
            {
                "do": "bake",
                "object": "mapped",
                "label": "mapped",
                "options": settings(utt, name_map=str(folder / "map.json")),
            },
            state | {"object": "mapped", "label": "mapped"},
            {"do": "cube", "name": "cube", "keys": ["Basis", "Key 1", "Key 2"]},
            {"do": "bake", "object": "cube", "label": "no match", "options": settings(utt)},
            {
                "do": "bake",
                "object": "cube",
                "label": "no match in the map",
                "options": settings(utt, name_map=str(folder / "map.json")),
            },
            {
                "do": "bake",
                "object": "head",
                "label": "edit mode",
                "edit_mode": True,
                "options": settings(utt),
            },
            {"do": "cube", "name": "bare", "keys": []},
            {"do": "bake", "object": "bare", "label": "no keys", "options": settings(utt)},
            {
                "do": "bake",
                "object": "head",
                "label": "missing command",
                "command": "/no/such/lipsync",
                "options": settings(utt),
            },
            {
                "do": "bake",
                "object": "head",
                "label": "broken command",
                "command": broken,
                "options": settings(utt),
            },
            {
                "do": "bake",
                "object": "head",
                "label": "29.97 fps",
                "command": "",
                "fps": [30000, 1001],
                "options": settings(utt),
            },
        ],
    }
    out = run_blender(plan, folder)
    steps = {s["label"]: s for s in out["steps"] if s["do"] in ("bake", "state")}
    baked = {s["label"]: s for s in out["steps"] if s["do"] == "state"}
    return {
        "first": first,
        "second": second,
        "mapped": mapped,
        "frames": frames,
        "steps": steps,
        "states": baked,
        "folder": folder,
        "utt": utt,
        "bakes": {s["label"]: s for s in out["steps"] if s["do"] == "bake"},
    }


def assert_keys_equal_track(
    state: dict[str, Any], track: dict[str, Any], renames: dict[str, str] | None = None
) -> None:
    want = columns(track)
    renames = renames or {}
    keyed = 0
    for channel, values in want.items():
        key = renames.get(channel, channel)
        if key not in state["values"]:
            continue
        got = np.asarray(state["values"][key])
        np.testing.assert_allclose(got, values, atol=TOLERANCE, rtol=0, err_msg=f"{key} <- {channel}")
        keyed += 1
    assert keyed >= 3


def test_a_bake_on_the_default_head_equals_lipsync_convert_at_every_frame(default_head_bakes) -> None:
    b = default_head_bakes
    bake = b["bakes"]["first"]
    assert bake["ok"], bake["message"]
    assert bake["unmatched"] == [] and len(bake["keyed"]) == len(b["first"]["names"])
    state = b["states"]["first"]
    assert set(state["values"]) == set(b["first"]["names"])
    assert_keys_equal_track(state, b["first"])
    assert max(np.max(v) for v in state["values"].values()) > 0.2, "the mouth never moved"
    # One linear key a frame on every shape key.
    assert len(state["keyframes"]) == len(b["first"]["names"])
    for count, interpolation in state["keyframes"].values():
        assert count == len(b["frames"]) and interpolation == ["LINEAR"]


def test_a_bake_from_a_file_adds_its_sound_strip_at_the_start_frame(default_head_bakes) -> None:
    b = default_head_bakes
    strips = b["states"]["first"]["strips"]
    assert [(s["type"], s["frame_start"], Path(s["path"])) for s in strips] == [("SOUND", START, b["utt"])]
    # The second bake took its sound from that strip and added none.
    assert b["states"]["second"]["strips"] == strips


def test_a_second_bake_replaces_the_first(default_head_bakes) -> None:
    b = default_head_bakes
    assert b["bakes"]["second"]["ok"], b["bakes"]["second"]["message"]
    state = b["states"]["second"]
    assert_keys_equal_track(state, b["second"])
    assert not np.allclose(columns(b["second"])["jawOpen"], columns(b["first"])["jawOpen"], atol=0.01)
    for count, _ in state["keyframes"].values():
        assert count == len(b["frames"])
    assert len(json.loads(state["bakes"])) == 1


def test_undo_takes_back_one_bake_at_a_time(default_head_bakes) -> None:
    b = default_head_bakes
    assert_keys_equal_track(b["states"]["one undo"], b["first"])
    gone = b["states"]["two undos"]
    assert gone["keyframes"] == {} and gone["bakes"] is None and gone["strips"] == []
    assert gone["values"] == b["states"]["before"]["values"]


def test_a_mesh_with_other_names_bakes_through_a_name_map(default_head_bakes) -> None:
    b = default_head_bakes
    bake = b["bakes"]["mapped"]
    assert bake["ok"], bake["message"]
    assert sorted(bake["keyed"]) == ["BrowsUp", "JawDrop", "LipsTogether", "Smiles"]
    assert bake["unmatched"] == ["NotOnThisMesh"]
    state = b["states"]["mapped"]
    ref = columns(b["mapped"])
    for key in bake["keyed"]:
        np.testing.assert_allclose(state["values"][key], ref[key], atol=TOLERANCE, err_msg=key)
    # The merged channel is the mean of its two sources.
    first = columns(b["first"])
    np.testing.assert_allclose(
        state["values"]["Smiles"], (first["mouthSmile_L"] + first["mouthSmile_R"]) / 2, atol=2e-6 + TOLERANCE
    )
    assert len(state["keyframes"]) == 4
    # Keys outside the bake's frames are kept as they were; the one inside is replaced.
    count, _, outside = state["keyframes"]['key_blocks["JawDrop"].value']
    assert count == len(b["frames"]) + 2
    assert outside == [[5.0, 0.25, "CONSTANT"], [200.0, 0.75, "BEZIER"]]


def test_a_mesh_without_matching_keys_and_a_missing_command_each_give_one_line(default_head_bakes) -> None:
    bakes = default_head_bakes["bakes"]
    cube = "none of the 2 shape keys of 'cube' (Key 1, Key 2) matches"
    expected = {
        "no match": f"{cube} an ARKit blendshape name",
        "no match in the map": f"{cube} a channel of the name map",
        "no keys": "'bare' has no shape keys to bake onto",
        "edit mode": "'head' is in Edit Mode; go back to Object Mode to bake",
        "missing command": "the lipsync command set in the add-on's preferences, /no/such/lipsync, "
        "does not exist",
        "broken command": "broken-lipsync convert failed (exit 139): Segmentation fault",
        "29.97 fps": "the scene runs at 29.97 fps and lipsync convert writes 24, 25, 30, 50, 60, 100",
    }
    for label, words in expected.items():
        bake = bakes[label]
        assert not bake["ok"], label
        assert words in bake["message"], (label, bake["message"])
        assert "Traceback" not in bake["message"] and len(bake["message"].strip().splitlines()) == 1


def test_an_fbx_blender_exports_from_a_baked_mesh_reads_back_with_the_same_keys(default_head_bakes) -> None:
    b = default_head_bakes
    state = b["states"]["second"]
    frames = [b["frames"][i] for i in (0, 1, 10, 30, len(b["frames"]) // 2, -2, -1)]
    dump = blender_dump("fbx", b["folder"] / "baked.fbx", FPS, frames)
    assert dump["names"] == list(state["values"])
    for f in frames:
        want = [state["values"][n][b["frames"].index(f)] for n in dump["names"]]
        np.testing.assert_allclose(dump["values"][str(f)], want, atol=TOLERANCE, err_msg=f"frame {f}")
