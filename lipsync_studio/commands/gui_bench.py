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
    new_speaker_videos: int | None = None,
) -> dict[str, Any]:
    """Worst event-loop stall of the window while a ``seconds`` clip converts and a new L trains,
    and while the playhead moves with one head and in Compare mode (``utterance``, default
    ``COMPARE_UTTERANCE`` when the shared data is there, gives three heads).

    Returns
    -------
    dict with ``gui_max_stall_ms`` (the figure the app keeps under 50 ms: the worst of
    ``convert_stall_ms`` and ``retrain_stall_ms``), ``startup_stall_ms`` (window shown and the
    worker's warm-up, outside that budget), ``convert_seconds``, ``retrain_seconds``,
    ``load_average`` (1-minute load at start and end) and notes; and ``new_speaker_stall_ms``, the
    worst stall while File > New speaker makes a model from ``new_speaker_videos`` videos
    (default ``NEW_SPEAKER_VIDEOS``; 0 leaves it out; see ``new_speaker_bench``).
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
        count = NEW_SPEAKER_VIDEOS if new_speaker_videos is None else new_speaker_videos
        speaker = new_speaker_bench(env, count) if done.returncode == 0 and count > 0 else {}
    finally:
        if xvfb is not None:
            xvfb.terminate()
            xvfb.wait(5)
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-5:]
        raise LipsyncError("the GUI benchmark failed: " + " | ".join(tail))
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    result.update(speaker)
    return result


NEW_SPEAKER_VIDEOS = 6
"""GRID videos under $LIPSYNC_DATA/grid_s1/video that File > New speaker is measured on."""


def new_speaker_bench(env: dict[str, str], count: int = 6) -> dict[str, Any]:
    """The window's worst stall while File > New speaker tracks and trains ``count`` GRID
    videos and loads the model (``new_speaker_stall_ms``, kept under 50 ms; the work is in a
    child process), run as ``python -m lipsync_studio.ui.new_speaker`` on the display in ``env``."""
    from lipsync_studio.resources import shared_data_dir

    videos = sorted((shared_data_dir() / "grid_s1" / "video").glob("*.mpg"))[:count]
    if not videos:
        return {"new_speaker_note": f"no videos in {shared_data_dir() / 'grid_s1' / 'video'}; not measured"}
    command = [sys.executable, "-m", "lipsync_studio.ui.new_speaker", *map(str, videos)]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=TIMEOUT_SECONDS)
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-5:]
        raise LipsyncError("the New speaker benchmark failed: " + " | ".join(tail))
    figures: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return figures
