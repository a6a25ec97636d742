"""`lipsync bench --gui`: the GUI's worst event-loop stall, measured in a child process.

The CLI layer never imports the UI, so the probe (``lipsync_studio.ui.stall_probe``) runs as
``python -m`` in a child; with no display, a private Xvfb is started for it when one exists.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from lipsync_studio.commands.virtual_display import start_xvfb
from lipsync_studio.errors import LipsyncError

TIMEOUT_SECONDS = 900


COMPARE_UTTERANCE = "grid_s1/utts/bbaf5a.wav"
"""A held-out utterance of the bundled model, under $LIPSYNC_DATA, for Compare-mode playback."""


def gui_bench(
    model: str | None = None,
    seconds: float = 60.0,
    utterance: str | Path | None = None,
    retrain_cap: float = 60.0,
) -> dict[str, Any]:
    """Worst event-loop stall of the window while a ``seconds`` clip converts and a new L trains,
    and while the playhead moves with one head and in Compare mode (``utterance``, default
    ``COMPARE_UTTERANCE`` when the shared data is there, gives three heads).

    Returns
    -------
    dict with ``gui_max_stall_ms`` (the figure the app keeps under 50 ms: the worst of
    ``convert_stall_ms`` and ``retrain_stall_ms``), ``startup_stall_ms`` (window shown and the
    worker's warm-up, outside that budget), ``convert_seconds``, ``retrain_seconds``,
    ``load_average`` (1-minute load at start and end) and notes.
    """
    env = dict(os.environ)
    xvfb = None
    if sys.platform.startswith("linux") and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        xvfb, env["DISPLAY"] = start_xvfb()
    env.setdefault("QT_QPA_PLATFORM", "xcb")
    command = [
        sys.executable, "-m", "lipsync_studio.ui.stall_probe",
        "--seconds", str(seconds), "--retrain-cap", str(retrain_cap),
    ]  # fmt: skip
    if model:
        command += ["--model", str(model)]
    if utterance is None:
        from lipsync_studio.resources import shared_data_dir

        candidate = shared_data_dir() / COMPARE_UTTERANCE
        utterance = candidate if candidate.is_file() else None
    if utterance is not None:
        command += ["--utterance", str(utterance)]
    try:
        done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=TIMEOUT_SECONDS)
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(5)
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-5:]
        raise LipsyncError("the GUI benchmark failed: " + " | ".join(tail))
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result
