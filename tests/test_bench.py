"""`lipsync bench` runs and reports every figure it promises.

The figures are timings of this machine at this moment: the bench is where they are read. Here
their presence, the counts, and the relations that hold whatever the machine are checked: a
ratio equals its parts, a stall is positive and no longer than the phase it was watched over.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
from typing import Any

import pytest
from shared_data import require_shared


def _finite_positive(figures: dict[str, Any], *keys: str) -> None:
    for key in keys:
        assert key in figures, f"{key} missing from {sorted(figures)}"
        value = figures[key]
        assert isinstance(value, int | float) and not isinstance(value, bool), (key, value)
        assert math.isfinite(value) and value > 0, (key, value)


def test_bench_reports_conversion_and_batch_figures() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "bench", "--json", "--batch", "6"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    figures = json.loads(proc.stdout)
    assert figures["machine"]["python"] == platform.python_version()
    assert figures["audio_seconds"] == 60.0
    _finite_positive(
        figures,
        "realtime_factor",
        "realtime_factor_blas_threads",
        "stream_frame_ms",
        "stream_frame_ms_with_solve",
        "conventional_frames_per_s",
        "proposed_frames_per_s",
        "sklearn_predict_proba_frames_per_s",
        "our_posterior_frames_per_s",
        "conventional_vs_sklearn_predict_proba",
        "batch_files_per_s",
        "batch_cluster_files_per_s",
        "batch_speedup_vs_single",
        "batch_cluster_speedup_vs_single",
    )
    assert figures["conventional_vs_sklearn_predict_proba"] == pytest.approx(
        figures["conventional_frames_per_s"] / figures["sklearn_predict_proba_frames_per_s"]
    )
    # The streaming figures: a 10 ms hop, and the ratios are their parts'.
    assert figures["frame_period_ms"] == pytest.approx(10.0)
    assert figures["stream_frame_fraction_of_period"] == pytest.approx(
        figures["stream_frame_ms"] / figures["frame_period_ms"]
    )
    assert figures["stream_solve_lbfgs_vs_newton"] == pytest.approx(
        figures["stream_frame_ms_with_lbfgs_solve"] / figures["stream_frame_ms_with_solve"]
    )
    solver = figures["solver"]
    _finite_positive(solver["solve_frames_per_s"], "qp", "paper")
    assert solver["frames"] == 3000  # the first 30 s of the 60 s clip, at 100 fps
    _finite_positive(solver, "stream_step_ms_median", "stream_step_ms_p95", "paper_iterations_mean")
    assert solver["stream_step_ms_p95"] >= solver["stream_step_ms_median"]
    side_by_side = solver["scipy"]
    assert side_by_side["frames"] == 100
    _finite_positive(side_by_side, "paper_step_ms_median", "scipy_step_ms_median", "scipy_vs_paper_step_time")
    assert side_by_side["scipy_vs_paper_step_time"] == pytest.approx(
        side_by_side["scipy_step_ms_median"] / side_by_side["paper_step_ms_median"]
    )
    for key in ("paper_vs_qp_max_abs", "scipy_vs_qp_max_abs"):
        assert 0.0 <= side_by_side[key] <= 1.0, key  # weights are in [0, 1]

    batch = figures["batch"]
    assert batch["lines"] == 6 and batch["workers"] >= 1 and batch["solver"] in ("paper", "qp")
    assert 6 * 2.5 - 0.1 <= batch["audio_seconds"] <= 6 * 3.5 + 0.1  # six 2.5-3.5 s lines
    for solver_name in ("paper", "qp"):
        _finite_positive(batch["single"][solver_name], "seconds_per_line", "cpu_seconds_per_line")
    per_line = batch["single"][batch["solver"]]["seconds_per_line"]
    for name, key in (("local_processes", "batch"), ("local_cluster", "batch_cluster")):
        run = batch[name]
        assert run["converted"] == 6 and run["failed"] == 0, (name, run)
        _finite_positive(run, "wall_seconds")
        # The rates are the rounded reciprocals of the measured times, the speed-up their ratio.
        assert figures[f"{key}_files_per_s"] == pytest.approx(6 / run["wall_seconds"], rel=0.05, abs=0.1)
        assert figures[f"{key}_speedup_vs_single"] == pytest.approx(
            per_line * 6 / run["wall_seconds"], rel=0.05, abs=0.02
        )


def _stall_within(figures: dict[str, Any], stall: str, seconds: str) -> None:
    """A stall is a delay the probe saw: positive, and no longer than the phase it watched."""
    assert 0.0 < figures[stall] <= 1000.0 * figures[seconds], (
        stall,
        figures[stall],
        seconds,
        figures[seconds],
    )


def test_gui_bench_measures_the_real_window_and_exits_cleanly() -> None:
    """The probes run the real window in children on a private Xvfb and report every phase."""
    import os

    from shared_data import require_shared

    from lipsync_studio.bench.gui import COMPARE_UTTERANCE, gui_bench
    from lipsync_studio.bench.stall_probe import PLAY_SECONDS, PROBE_MS

    require_shared(*COMPARE_UTTERANCE.split("/"))  # Compare mode with ground truth: three heads
    env = {k: os.environ.pop(k) for k in ("DISPLAY", "WAYLAND_DISPLAY") if k in os.environ}
    try:
        figures = gui_bench(seconds=5.0, retrain_cap=5.0, new_speaker_videos=3)
    finally:
        os.environ.update(env)
    assert figures["convert_ok"] and figures["clip_seconds"] == 5.0
    assert figures["probe_interval_ms"] == PROBE_MS
    for phase in ("startup", "convert", "retrain"):
        _stall_within(figures, f"{phase}_stall_ms", f"{phase}_seconds")
    assert figures["gui_max_stall_ms"] == max(figures["convert_stall_ms"], figures["retrain_stall_ms"])
    # Capped at 5 s, the retrain is cancelled (or has failed): either way it says why.
    assert isinstance(figures["retrain_completed"], bool)
    assert figures["retrain_completed"] or figures["retrain_note"]
    # File > New speaker ran on three videos (its table and model are checked in test_gui_new_speaker).
    assert figures["new_speaker_ok"] is True and figures["new_speaker_videos"] == 3
    for part in ("work", "load"):
        _stall_within(figures, f"new_speaker_{part}_stall_ms", "new_speaker_seconds")
    assert figures["new_speaker_stall_ms"] == max(
        figures["new_speaker_work_stall_ms"], figures["new_speaker_load_stall_ms"]
    )
    start, end = figures["load_average"]
    assert start >= 0.0 and end >= 0.0
    # Switching Compare on and off is watched on its own, outside the budget of the phases above.
    assert set(figures["compare_toggle_stall_ms"]) == {"on", "off"}
    assert all(stall > 0.0 for stall in figures["compare_toggle_stall_ms"].values())
    assert figures["playback"]["heads"] == 1 and figures["compare"]["heads"] == 3
    assert figures["playback_utterance"]["heads"] == 1
    for mode in ("playback", "playback_utterance", "compare"):
        # Heads drew while the playhead moved (a count over time, not a speed bound), and the
        # worst stall is shorter than the playback it was watched over.
        _finite_positive(figures[mode], "updates_per_s_per_head", "frames_per_s")
        assert 0.0 < figures[mode]["stall_ms"] < 1000.0 * PLAY_SECONDS
    one_head, compare = (figures[m]["updates_per_s_per_head"] for m in ("playback_utterance", "compare"))
    assert figures["compare_vs_one_head"] == pytest.approx(compare / one_head, abs=0.006)
    cost = figures["playhead_update_cost"]
    for host in ("qopenglwidget", "qopenglwindow"):
        _finite_positive(cost[host], "median_ms", "max_ms")
        assert cost[host]["max_ms"] >= cost[host]["median_ms"]


def test_the_stall_trace_names_what_the_thread_was_doing() -> None:
    """The sampler of ``--trace`` sees the function the sampled thread is busy in, and only in
    the time it was busy there."""
    import time

    from lipsync_studio.bench.stall_trace import StackSampler

    def busy_in_a_slot(seconds: float) -> None:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            sum(range(1000))

    sampler = StackSampler()
    sampler.start()
    try:
        time.sleep(0.05)
        start = time.perf_counter()
        busy_in_a_slot(0.3)
        end = time.perf_counter()
        time.sleep(0.05)
    finally:
        sampler.stop()
    during = sampler.during(start + 0.01, end - 0.01)
    samples, gui_thread = during["samples"], during["gui_thread"]
    assert isinstance(samples, int) and isinstance(gui_thread, list) and samples > 0
    stacks: dict[str, int] = dict(gui_thread)
    busy = sum(n for stack, n in stacks.items() if stack.startswith("tests/test_bench.py:busy_in_a_slot:"))
    assert busy == samples, stacks
    assert sampler.during(end + 1.0, end + 2.0)["samples"] == 0
    # The machine's CPU time over the busy spell: it spans the spell, and one core at least was busy.
    cpu = during["cpu"]
    assert isinstance(cpu, dict)
    cores = os.cpu_count() or 1
    assert cpu["span_ms"] >= 1000.0 * (end - start - 0.02)
    assert 0.0 <= cpu["steal_ms"] <= cores * cpu["span_ms"]
    assert 0.8 / cores <= cpu["busy_share"] <= 1.0


def test_the_cross_speaker_bench_scores_clips_it_did_not_adapt_on(default_pipeline: Any) -> None:
    """`lipsync bench --cross-speaker` on GRID s4: the adapted model is scored on the ten clips
    it never adapted on, and gains there; the figures are related as they claim."""
    from lipsync_studio.bench.cross_speaker import cross_speaker_bench
    from lipsync_studio.pipeline.evaluate import hashed_split

    require_shared("grid_s4", "utts")
    out = cross_speaker_bench(default_pipeline)["cross_speaker"]
    assert out["clips"] == 25 and 10 <= out["unseen_clips"] <= 25
    adapted = out["adapted"]
    assert adapted["before"]["utterances"] == adapted["after"]["utterances"] == 10
    assert adapted["clips_adapted_on"] == len(hashed_split([f"c{i}" for i in range(25)])[1]) == 15
    for method in default_pipeline.model.methods:
        before, after = adapted["before"]["lip_gap_r"][method], adapted["after"]["lip_gap_r"][method]
        assert after > before, (method, before, after)
    # Her formants lie higher than his: the warps chosen for her clips shrink the frequency axis.
    assert out["vtln_median_warp"] < 1.0
    ratio = out["stream_frame_ms_with_solve_vtln_auto"] / out["stream_frame_ms_with_solve_vtln_off"]
    assert out["stream_vtln_auto_vs_off"] == pytest.approx(ratio)
    assert 0.0 < out["stream_frame_ms_with_solve_vtln_auto"] <= out["stream_vtln_max_frame_ms"]
