"""`lipsync bench` runs and reports its figures (their values are read, not bounded, here)."""

from __future__ import annotations

import json
import subprocess
import sys


def test_bench_reports_conversion_and_batch_figures() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "bench", "--json", "--batch", "6"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    figures = json.loads(proc.stdout)
    assert figures["realtime_factor"] > 1
    assert 0 < figures["stream_frame_ms"] < 10
    batch = figures["batch"]
    assert batch["files"] == 6 and batch["outputs_written"] == 6 and batch["exit_code"] == 0
    assert figures["batch_files_per_s"] > 0 and figures["single_files_per_s"] > 0
    assert "converted 6 of 6 files" in proc.stderr


def test_gui_bench_measures_the_real_window_and_exits_cleanly() -> None:
    """The probe runs the real window in a child on a private Xvfb and reports every phase."""
    import os

    from shared_data import require_shared

    from lipsync_studio.commands.gui_bench import COMPARE_UTTERANCE, gui_bench

    require_shared(*COMPARE_UTTERANCE.split("/"))  # Compare mode with ground truth: three heads
    env = {k: os.environ.pop(k) for k in ("DISPLAY", "WAYLAND_DISPLAY") if k in os.environ}
    try:
        figures = gui_bench(seconds=5.0, retrain_cap=5.0)
    finally:
        os.environ.update(env)
    assert figures["convert_ok"]
    for phase in ("convert_stall_ms", "retrain_stall_ms", "startup_stall_ms", "gui_max_stall_ms"):
        assert figures[phase] >= 0
    assert figures["playback"]["heads"] == 1 and figures["compare"]["heads"] == 3
    assert figures["compare"]["updates_per_s_per_head"] > 0
    cost = figures["playhead_update_cost"]
    assert cost["qopenglwidget"]["median_ms"] > 0 and cost["qopenglwindow"]["median_ms"] > 0
