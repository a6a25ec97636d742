"""`lipsync bench --batch N`: the throughput of batches of short files, one at a time against all
at once, through the code behind `lipsync batch`."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

BATCH_FILES = 200
BATCH_SINGLE_SAMPLE = 10
"""Files converted one after another, in this process, for the single-file rate."""


def batch_figures(pipeline: Any, files: int = BATCH_FILES, jobs: int = 0) -> dict[str, object]:
    """Throughput of batches of ``files`` dialogue lines, one at a time against all at once.

    The lines are 2.5-3.5 s cuts of the bundled demo, written as WAVs and converted to JSON at
    30 fps. "Single" converts ``BATCH_SINGLE_SAMPLE`` of them one after another in this process
    (no start-up, the model already loaded), with each solver, through the code a batch's worker
    runs (``pipeline.batch.worker.convert_line``). The batches go through ``run_batch``, the code
    behind ``lipsync batch`` and ``lipsync convert FOLDER``, with ``BATCH_SOLVER``: once on
    joblib's local processes and once on a fresh Dask LocalCluster, one process per core each,
    timed from the call to the last output written, start-up included.
    """
    import os

    from lipsync_studio.pipeline.batch import BATCH_SOLVER

    cores = jobs or os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        model = Path(pipeline.model_path) if pipeline.model_path else None
        lines, audio_seconds = _batch_lines(Path(tmp) / "lines", files, model)
        load_before = os.getloadavg()[0]
        single = _single_seconds_per_line(pipeline, lines[:BATCH_SINGLE_SAMPLE])
        runs = {
            name: _batch_run(lines, Path(tmp) / name, scheduler, cores, BATCH_SOLVER)
            for name, scheduler in (("local_processes", "none"), ("local_cluster", "local"))
        }
    per_line = single[BATCH_SOLVER]["wall"]
    out: dict[str, Any] = {
        "lines": files,
        "audio_seconds": round(audio_seconds, 1),
        "workers": cores,
        "solver": BATCH_SOLVER,
        "faster_solver_by_cpu": min(single, key=lambda s: single[s]["cpu"]),
        # Other work on the machine takes cores from the batch: the figures mean little when
        # the one-minute load average is well above the core count.
        "load_average": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        "single": {
            solver: {
                "seconds_per_line": round(t["wall"], 4),
                "cpu_seconds_per_line": round(t["cpu"], 4),
                "files_per_s": round(1.0 / t["wall"], 2),
                "audio_s_per_s": round(audio_seconds / files / t["wall"], 2),
            }
            for solver, t in single.items()
        },
    }
    for name, run in runs.items():
        wall = run["wall_seconds"]
        run["files_per_s"] = round(files / wall, 2)
        run["audio_s_per_s"] = round(audio_seconds / wall, 2)
        run["speedup_vs_single"] = round(per_line * files / wall, 2)
        # After the first line is out (start-up and model loads paid): a long batch's rate.
        steady = wall - run["first_line_seconds"]
        run["speedup_after_first_line"] = round(per_line * (files - 1) / steady, 2)
        out[name] = run
    return {
        "batch": out,
        "batch_files_per_s": out["local_processes"]["files_per_s"],
        "batch_cluster_files_per_s": out["local_cluster"]["files_per_s"],
        "batch_speedup_vs_single": out["local_processes"]["speedup_vs_single"],
        "batch_cluster_speedup_vs_single": out["local_cluster"]["speedup_vs_single"],
    }


def _batch_lines(folder: Path, files: int, model: Path | None) -> tuple[list[Any], float]:
    """``files`` seeded cuts of the demo as WAV lines in ``folder``, and their total seconds."""
    import numpy as np
    import soundfile as sf

    from lipsync_studio.config import ConvertConfig
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.pipeline.batch import LineSettings, lines_from_files
    from lipsync_studio.resources import demo_audio_path

    demo = load_audio(demo_audio_path())
    rate, samples = demo.sample_rate, demo.samples
    rng = np.random.default_rng(0)
    folder.mkdir(parents=True)
    paths, seconds = [], 0.0
    for k in range(files):
        length = int(rng.uniform(2.5, 3.5) * rate)
        seconds += length / rate
        offset = int(rng.integers(0, len(samples) - length))
        paths.append(folder / f"line_{k:04d}.wav")
        sf.write(str(paths[-1]), samples[offset : offset + length], rate)
    settings = LineSettings(config=ConvertConfig(fps=30.0), model=model)
    return lines_from_files(paths, settings), seconds


def _with_solver(line: Any, solver: str) -> Any:
    from dataclasses import replace

    s = line.settings
    config = replace(s.config, solver=replace(s.config.solver, solver=solver))
    return replace(line, settings=replace(s, config=config))


def _single_seconds_per_line(pipeline: Any, lines: list[Any]) -> dict[str, dict[str, float]]:
    """Seconds per line converted one after another here (the model already loaded), for each
    solver, wall and CPU; the solvers alternate line by line, so a change in the machine's load
    falls on both."""
    from lipsync_studio.pipeline.batch import Digests, content_key
    from lipsync_studio.pipeline.batch.worker import LineTask, convert_line

    digests = Digests()
    tasks: dict[str, list[Any]] = {"paper": [], "qp": []}
    for line in lines:
        for solver, queue in tasks.items():
            x = _with_solver(line, solver)
            queue.append(LineTask(line=x, model_digest=content_key(x, digests)[1]))
    for queue in tasks.values():
        convert_line(queue[0])  # loads the worker's pipeline, as a batch's first line would
    wall = dict.fromkeys(tasks, 0.0)
    cpu = dict.fromkeys(tasks, 0.0)
    for k in range(len(lines)):
        for solver, queue in tasks.items():
            w, c = time.perf_counter(), time.process_time()
            convert_line(queue[k])
            wall[solver] += time.perf_counter() - w
            cpu[solver] += time.process_time() - c
    n = len(lines)
    return {s: {"wall": wall[s] / n, "cpu": cpu[s] / n} for s in tasks}


def _batch_run(lines: list[Any], out: Path, scheduler: str, jobs: int, solver: str) -> dict[str, Any]:
    from lipsync_studio.pipeline.batch import run_batch

    result = run_batch([_with_solver(x, solver) for x in lines], out, scheduler=scheduler, jobs=jobs)
    return {
        "scheduler": scheduler,
        "workers": result.workers,
        "converted": result.count("converted"),
        "failed": result.count("failed"),
        "wall_seconds": round(result.wall_seconds, 2),
        "backend_seconds": round(result.backend_seconds, 2),
        "first_line_seconds": round(result.first_line_seconds or 0.0, 2),
    }
