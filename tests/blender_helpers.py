"""What the Blender add-on tests share: running the add-on's driver (``readers/blender_addon_driver.py``)
in Blender 5.0.1, the `lipsync convert` reference a bake must reproduce, the bake settings, and
the small shell scripts and VMC frames the tests feed the add-on."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from readers.runner import blender_python

from lipsync_studio.cli import main as lipsync

HERE = Path(__file__).resolve().parent
DRIVER = HERE / "readers" / "blender_addon_driver.py"
LIPSYNC = Path(sys.executable).with_name("lipsync")
TOLERANCE = 1e-4
"""Largest difference between a baked shape key and `lipsync convert`'s weight (both have 6
decimals or better: the JSON track's weights are written with 6)."""

FPS, START = 24, 11
"""The scene's frame rate and first frame in the bakes onto the default head and in live mode."""


def script(folder: Path, name: str, body: str) -> str:
    path = folder / name
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o755)
    return str(path)


def vmc_frame(values: dict[str, float], *, bundled: bool = True) -> list[bytes]:
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    messages = []
    for name, value in values.items():
        b = OscMessageBuilder(address="/VMC/Ext/Blend/Val")
        b.add_arg(name)
        b.add_arg(value)
        messages.append(b.build())
    messages.append(OscMessageBuilder(address="/VMC/Ext/Blend/Apply").build())
    if not bundled:
        return [m.dgram for m in messages]
    bundle = OscBundleBuilder(IMMEDIATELY)
    for m in messages:
        bundle.add_content(m)
    return [bundle.build().dgram]


def run_blender(plan: dict[str, Any], folder: Path, timeout: float = 600) -> dict[str, Any]:
    """Play one scene of the driver in Blender with its user folders in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    plan_file = folder / "plan.json"
    plan_file.write_text(json.dumps(plan))
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(folder / "blender-user"))
    proc = subprocess.run(
        [str(blender_python()), str(DRIVER), str(plan_file)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("DUMP ")]
    if proc.returncode != 0 or not lines:
        raise AssertionError(
            f"Blender failed (exit {proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
        )
    out: dict[str, Any] = json.loads(lines[-1][5:])
    if "error" in out:
        raise AssertionError(f"the driver failed in Blender:\n{out['error']}\n{proc.stdout[-3000:]}")
    return out


def convert(audio: Path, out: Path, *options: str) -> dict[str, Any]:
    """`lipsync convert` run here: the reference a bake must reproduce."""
    assert lipsync(["convert", str(audio), "-o", str(out), *options]) == 0
    track: dict[str, Any] = json.loads(out.read_text())
    return track


def columns(track: dict[str, Any]) -> dict[str, np.ndarray]:
    w = np.asarray(track["weights"], dtype=float)
    return {n: w[:, j] for j, n in enumerate(track["names"])}


def settings(audio: Path, **overrides: Any) -> dict[str, Any]:
    """Every bake setting, the defaults of `lipsync convert` unless overridden."""
    out: dict[str, Any] = {
        "audio_file": str(audio),
        "use_sound_strip": True,
        "head": "default",
        "method": "proposed",
        "history": 0,
        "articulation": 0.0,
        "beta": 10.0,
        "solver": "paper",
        "shapes": "all",
        "voice": "none",
        "name_map": "",
    }
    return out | overrides
