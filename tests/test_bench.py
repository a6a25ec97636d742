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
