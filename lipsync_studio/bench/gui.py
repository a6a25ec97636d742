"""`lipsync bench --gui`: the GUI's worst event-loop stall, measured on the real window.

Each probe (``bench.stall_probe``, ``bench.new_speaker_probe``) builds the window in a child
process of its own, with a fresh QApplication and, with no display, a private Xvfb
(``rigs.private_display``): a stall measured there is the window's, not this process's.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from lipsync_studio.bench.rigs import private_display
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
    *,
    trace: bool = False,
) -> dict[str, Any]:
    """Worst event-loop stall of the window while a ``seconds`` clip converts and a new L trains,
    and while the playhead moves with one head and in Compare mode (``utterance``, default
    ``COMPARE_UTTERANCE`` when the shared data is there, gives three heads).

    Returns
    -------
    dict with ``gui_max_stall_ms`` (the figure the app keeps under 50 ms: the worst of
    ``convert_stall_ms`` and ``retrain_stall_ms``), ``startup_stall_ms`` (window shown and the
    worker's warm-up, outside that budget), ``compare_toggle_stall_ms`` (Compare switched on and
    off, also outside it), ``convert_seconds``, ``retrain_seconds``,
    ``load_average`` (1-minute load at start and end) and notes; and ``new_speaker_stall_ms``, the
    worst stall while File > New speaker makes a model from ``new_speaker_videos`` videos
    (default ``NEW_SPEAKER_VIDEOS``; 0 leaves it out; see ``new_speaker_bench``). With ``trace``,
    ``stall_traces`` says what the GUI thread was doing in each phase's worst stall.
    """
    command = [
        sys.executable, "-m", "lipsync_studio.bench.stall_probe",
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
    if trace:
        command.append("--trace")
    count = NEW_SPEAKER_VIDEOS if new_speaker_videos is None else new_speaker_videos
    with private_display(dict(os.environ)) as env:
        result = run_probe(command, env, "the GUI benchmark")
        if count > 0:
            result.update(new_speaker_bench(env, count))
    return result


def run_probe(command: list[str], env: dict[str, str], what: str) -> dict[str, Any]:
    """Run a probe's ``command`` in a child process with ``env``; the JSON object it prints last.

    Raises
    ------
    LipsyncError
        naming ``what`` and the last lines the probe wrote to stderr, when it exits with an error.
    """
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=TIMEOUT_SECONDS)
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-5:]
        raise LipsyncError(f"{what} failed: " + " | ".join(tail))
    figures: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return figures


NEW_SPEAKER_VIDEOS = 6
"""GRID videos under $LIPSYNC_DATA/grid_s1/video that File > New speaker is measured on."""


def new_speaker_bench(env: dict[str, str], count: int = 6) -> dict[str, Any]:
    """The window's worst stall while File > New speaker tracks and trains ``count`` GRID
    videos and loads the model (``new_speaker_stall_ms``, kept under 50 ms; the work is in a
    child process), run as ``python -m lipsync_studio.bench.new_speaker_probe`` on the display in
    ``env``."""
    from lipsync_studio.resources import shared_data_dir

    videos = sorted((shared_data_dir() / "grid_s1" / "video").glob("*.mpg"))[:count]
    if not videos:
        return {"new_speaker_note": f"no videos in {shared_data_dir() / 'grid_s1' / 'video'}; not measured"}
    command = [sys.executable, "-m", "lipsync_studio.bench.new_speaker_probe", *map(str, videos)]
    return run_probe(command, env, "the New speaker benchmark")
