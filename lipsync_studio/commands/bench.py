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
    """Throughput of ``lipsync convert`` on ``files`` short clips at once, against one at a time.

    The clips are 1.5-3.5 s cuts of the bundled demo (dialogue-line length), written as WAVs,
    converted to JSON at 30 fps with the default settings. The single-file rate converts
    ``BATCH_SINGLE_SAMPLE`` of them one after another in this process (no process start-up, the
    model already loaded); the batch goes through ``convert_many``, the code behind
    ``lipsync convert FOLDER -o DIR``, with one job per core.
    """
    import os

    import numpy as np
    import soundfile as sf

    from lipsync_studio.commands.convert import _batch_outputs, convert_many, convert_one
    from lipsync_studio.config import ConvertConfig
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.resources import demo_audio_path

    demo = load_audio(demo_audio_path())
    rate, samples = demo.sample_rate, demo.samples
    rng = np.random.default_rng(0)
    config = ConvertConfig(fps=30.0)
    with tempfile.TemporaryDirectory() as tmp:
        inputs: list[Path] = []
        audio_seconds = 0.0
        for k in range(files):
            length = int(rng.uniform(1.5, 3.5) * rate)
            audio_seconds += length / rate
            offset = int(rng.integers(0, len(samples) - length))
            path = Path(tmp) / "lines" / f"line_{k:04d}.wav"
            path.parent.mkdir(exist_ok=True)
            sf.write(str(path), samples[offset : offset + length], rate)
            inputs.append(path)
        args = argparse.Namespace(
            output=str(Path(tmp) / "out"), fbx=None, gltf=None, csv=None, name_map=None,
            jobs=jobs or os.cpu_count() or 1,
        )  # fmt: skip
        Path(args.output).mkdir()
        sample = inputs[:BATCH_SINGLE_SAMPLE]
        convert_one(pipeline, sample[0], config, args, _batch_outputs(args, sample[0]))  # warm
        t0 = time.perf_counter()
        for path in sample:
            convert_one(pipeline, path, config, args, _batch_outputs(args, path))
        single = (time.perf_counter() - t0) / len(sample)
        t0 = time.perf_counter()
        code = convert_many(pipeline, inputs, config, args)
        batch = time.perf_counter() - t0
        written = len(list(Path(args.output).glob("*.json")))
    return {
        "batch": {
            "files": files,
            "jobs": args.jobs,
            "exit_code": code,
            "outputs_written": written,
            "audio_seconds": round(audio_seconds, 1),
            "batch_seconds": round(batch, 2),
            "single_seconds_per_file": round(single, 4),
        },
        "batch_files_per_s": round(files / batch, 1),
        "single_files_per_s": round(1.0 / single, 1),
        "batch_speedup_vs_single": round(single * files / batch, 2),
    }
