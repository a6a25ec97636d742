"""`lipsync bench [--json] [--render] [--export] [--gui] [--batch] [--robustness] [--live] [--soak M]
[--track]`: speed figures measured in one run, and with `--robustness` the perturbed held-out
benchmark."""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

BATCH_FILES = 200
BATCH_SINGLE_SAMPLE = 10
"""Files converted one after another, in this process, for the single-file rate."""


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bench", help="measure conversion, solver, render and export speed")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--model", default=None)
    p.add_argument("--head", default=None)
    p.add_argument("--audio", default=None, help="clip to repeat to 60 s (default: the bundled demo)")
    p.add_argument("--render", action="store_true", help="also measure off-screen rendering")
    p.add_argument("--export", action="store_true", help="also measure the exporters")
    p.add_argument("--gui", action="store_true", help="also measure the GUI's worst event-loop stall")
    p.add_argument(
        "--batch",
        type=int,
        nargs="?",
        const=BATCH_FILES,
        default=0,
        metavar="N",
        help=f"also measure `lipsync convert` on N short files at once (default N: {BATCH_FILES})",
    )
    p.add_argument(
        "--retrain-cap",
        type=float,
        default=60.0,
        metavar="S",
        help="with --gui: seconds the new-L training may take before it is cancelled (default 60)",
    )
    p.add_argument(
        "--robustness",
        action="store_true",
        help="also run the perturbed held-out benchmark (every condition and method, 40 utterances "
        "of the model's training corpus)",
    )
    p.add_argument(
        "--live",
        action="store_true",
        help="also measure end-to-end live latency on the PulseAudio null sink (mic to packet, mic to pixel)",
    )
    p.add_argument(
        "--soak",
        type=float,
        default=0.0,
        metavar="MINUTES",
        help="also run live conversion and streaming for MINUTES, reporting xruns, drops and RSS growth",
    )
    p.add_argument("--track", action="store_true", help="also measure 68-point tracking speed (track_fps)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.pipeline import Pipeline
    from lipsync_studio.pipeline.bench import conversion_bench
    from lipsync_studio.resources import demo_audio_path

    pipeline = Pipeline.load(args.model, args.head)
    figures: dict[str, object] = {
        "machine": {
            "python": platform.python_version(),
            "cpu": platform.processor() or platform.machine(),
        }
    }
    figures.update(conversion_bench(pipeline, args.audio or demo_audio_path()))
    if args.render:
        figures.update(_render_figures(pipeline))
    if args.export and pipeline.head is not None:
        from lipsync_studio.io.export.bench import bench_export

        figures.update(bench_export(pipeline.head))
    if args.gui:
        from lipsync_studio.commands.gui_bench import gui_bench

        figures.update(gui_bench(model=args.model, retrain_cap=args.retrain_cap))
    if args.batch:
        figures.update(batch_figures(pipeline, args.batch))
    if args.robustness:
        from lipsync_studio.pipeline.robustness import robustness_bench

        figures.update(robustness_bench(pipeline.model))
    if args.live:
        from lipsync_studio.commands.live_bench import live_bench

        figures.update(live_bench(pipeline))
    if args.soak:
        from lipsync_studio.commands.live_bench import soak_bench

        figures.update(soak_bench(pipeline, minutes=args.soak))
    if args.track:
        from lipsync_studio.commands.track_bench import track_bench

        figures.update(track_bench())
    if args.json:
        print(json.dumps(figures, indent=1))
    else:
        for key, value in figures.items():
            print(f"{key}: {value}")
    return 0


def _render_figures(pipeline: object) -> dict[str, object]:
    """render_fps of the default head at 800x600 off-screen, and of ICT-FaceKit when present."""
    from lipsync_studio.data.heads import load_head
    from lipsync_studio.errors import HeadError
    from lipsync_studio.render.bench import render_bench

    out: dict[str, object] = {}
    default = render_bench(load_head(None), size=(800, 600))
    out["render_fps"] = default["render_fps"]
    out["render"] = {"default": default}
    try:
        ict = load_head("ict")
    except HeadError:
        return out
    out["render"]["ict"] = render_bench(ict, size=(800, 600))  # type: ignore[index]
    out["render_fps_ict"] = out["render"]["ict"]["render_fps"]  # type: ignore[index]
    return out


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
