"""`lipsync bench --gui`: the GUI's worst event-loop stall, measured in a child process.

The CLI layer never imports the UI, so the probe (``lipsync_studio.ui.stall_probe``) runs as
``python -m`` in a child; with no display, a private Xvfb is started for it when one exists.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from lipsync_studio.errors import LipsyncError

TIMEOUT_SECONDS = 900


def _free_display() -> int:
    return next(
        n
        for n in range(91, 200)
        if not Path(f"/tmp/.X{n}-lock").exists() and not Path(f"/tmp/.X11-unix/X{n}").exists()
    )


def gui_bench(model: str | None = None, seconds: float = 60.0) -> dict[str, Any]:
    """Worst event-loop stall of the window while a ``seconds`` clip converts and a new L trains.

    Returns
    -------
    dict with ``gui_max_stall_ms`` (the figure the issue bounds by 50 ms: the worst of
    ``convert_stall_ms`` and ``retrain_stall_ms``), ``startup_stall_ms`` (window shown and the
    worker's warm-up, not bounded by the issue), ``convert_seconds``, ``retrain_seconds``,
    ``load_average`` (1-minute load at start and end) and notes.
    """
    env = dict(os.environ)
    xvfb = None
    if sys.platform.startswith("linux") and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        program = shutil.which("Xvfb")
        if program is None:
            raise LipsyncError("no display for the GUI benchmark; set DISPLAY or install xvfb")
        number = _free_display()
        xvfb = subprocess.Popen(
            [program, f":{number}", "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        deadline = time.monotonic() + 15
        while not Path(f"/tmp/.X11-unix/X{number}").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        env["DISPLAY"] = f":{number}"
    env.setdefault("QT_QPA_PLATFORM", "xcb")
    command = [sys.executable, "-m", "lipsync_studio.ui.stall_probe", "--seconds", str(seconds)]
    if model:
        command += ["--model", str(model)]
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
