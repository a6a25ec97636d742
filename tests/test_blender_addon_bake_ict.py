"""The Blender add-on baking the demo onto ICT-FaceKit, imported from our own GLB with some keys
renamed, from the interface in Blender 5.0.1: `lipsync convert`'s values at every frame, in the
background with progress, Esc cancelling, and keys in other casings taking their channels."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from blender_helpers import LIPSYNC, TOLERANCE, columns, convert, run_blender, settings
from shared_data import require_shared

from lipsync_studio.resources import demo_audio_path

ICT_RENAMED = {
    "jawOpen": "JawOpen",
    "mouthClose": "mouth_close",
    "mouthSmile_L": "mouthSmileLeft",
    "mouthSmile_R": "MOUTH_SMILE.R",
    "browInnerUp_L": "BrowInnerUp",
    "browInnerUp_R": "Brow Inner Up",
    "eyeBlink_L": "Blink",
}
"""ICT-FaceKit's keys renamed: other casings, an ARKit name for each half of browInnerUp (each
takes the mean of the two halves), and a key no channel matches."""


@pytest.fixture(scope="module")
def ict_bake(addon_zip: Path, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A bake of the demo onto ICT-FaceKit (imported from our GLB, some keys renamed), and
    `lipsync convert` of the demo with the same options."""
    require_shared("ict_facekit")
    folder = tmp_path_factory.mktemp("bake_ict")
    demo = demo_audio_path()
    options = ["--fps", "25", "--head", "ict", "--method", "conventional", "--solver", "lbfgs"]
    track = convert(demo, folder / "ict.json", *options, "--voice", "auto", "--gltf", str(folder / "ict.glb"))
    frames = list(range(1, 1 + len(track["weights"])))
    ict = settings(demo, head="ict", method="conventional", solver="lbfgs", voice="auto")
    plan = {
        "scene": "bake",
        "zip": str(addon_zip),
        "fps": 25,
        "frame_start": 1,
        "command": str(LIPSYNC),
        "steps": [
            {"do": "import", "path": str(folder / "ict.glb"), "name": "ICT"},
            {"do": "rename", "object": "ICT", "renames": ICT_RENAMED},
            {"do": "bake_modal", "object": "ICT", "label": "cancelled", "options": ict, "cancel": True},
            {"do": "state", "object": "ICT", "label": "cancelled", "frames": frames[:2]},
            {"do": "bake_modal", "object": "ICT", "label": "ict", "options": ict},
            {"do": "state", "object": "ICT", "label": "ict", "frames": frames},
        ],
    }
    out = run_blender(plan, folder)
    steps = out["steps"]
    return {
        "track": track,
        "cancelled": steps[2],
        "after cancel": steps[3],
        "bake": steps[4],
        "state": steps[5],
    }


def test_a_bake_on_the_ict_head_equals_lipsync_convert_at_every_frame(ict_bake) -> None:
    bake, state, track = ict_bake["bake"], ict_bake["state"], ict_bake["track"]
    assert bake["ok"], bake["message"]
    assert len(bake["keyed"]) == 52 and set(state["values"]) == {
        ICT_RENAMED.get(n, n) for n in track["names"]
    }
    ref = columns(track)
    brows = (ref["browInnerUp_L"] + ref["browInnerUp_R"]) / 2
    for channel, values in ref.items():
        key = ICT_RENAMED.get(channel, channel)
        if key == "Blink":
            continue
        want = brows if channel.startswith("browInnerUp") else values
        np.testing.assert_allclose(
            state["values"][key], want, atol=TOLERANCE, rtol=0, err_msg=f"{key} <- {channel}"
        )
    assert [(s["type"], s["frame_start"]) for s in state["strips"]] == [("SOUND", 1)]
    assert max(state["values"]["JawOpen"]) > 0.2


def test_from_the_interface_a_bake_runs_in_the_background_with_progress(ict_bake) -> None:
    bake = ict_bake["bake"]
    assert bake["invoke"] == ["RUNNING_MODAL"] and bake["other_event"] == ["PASS_THROUGH"]
    assert bake["result"] == ["FINISHED"] and bake["polls"] >= 2
    assert bake["progress"] == [["begin", 0, 100], 5, 80, 100, "end"]
    assert "converting" in bake["status"][0] and "Esc cancels" in bake["status"][0]
    assert bake["status"][-1] is None and bake["timers_left"] == 0 and bake["running"] == []
    assert bake["reports"] == [[["WARNING"], bake["message"]]]


def test_esc_cancels_a_bake_and_stops_its_conversion(ict_bake) -> None:
    cancelled = ict_bake["cancelled"]
    assert cancelled["result"] == ["CANCELLED"] and cancelled["polls"] == 0
    assert cancelled["reports"] == [[["WARNING"], "bake cancelled; nothing was keyed"]]
    assert cancelled["child_ended"] and not cancelled["scratch_left"]
    assert cancelled["progress"][-1] == "end" and cancelled["timers_left"] == 0 and cancelled["running"] == []
    after = ict_bake["after cancel"]
    assert after["keyframes"] == {} and after["strips"] == []


def test_keys_in_other_casings_take_their_channels_and_the_rest_are_reported(ict_bake) -> None:
    bake, state = ict_bake["bake"], ict_bake["state"]
    assert {
        "JawOpen",
        "mouth_close",
        "mouthSmileLeft",
        "MOUTH_SMILE.R",
        "BrowInnerUp",
        "Brow Inner Up",
    } <= set(bake["keyed"])
    assert bake["unmatched"] == ["eyeBlink_L"]
    assert "1 channels matched no shape key: eyeBlink_L" in bake["message"]
    assert "Blink" not in bake["keyed"] and 'key_blocks["Blink"].value' not in state["keyframes"]
    assert len(set(state["values"]["Blink"])) == 1, "a key no channel matched was animated"
