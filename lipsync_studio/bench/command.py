"""`lipsync bench [--json] [--render] [--export] [--gui] [--batch] [--robustness] [--live] [--soak M]
[--track] [--cross-speaker [CORPUS]]`: speed figures measured in one run, with `--robustness` the
perturbed held-out benchmark, and with `--cross-speaker` the model on another speaker's clips."""

from __future__ import annotations

import argparse
import json
import platform

from lipsync_studio.bench.batch import BATCH_FILES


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
        "--trace",
        action="store_true",
        help="with --gui: also say what the GUI thread was doing in each phase's worst stall",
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
    p.add_argument(
        "--cross-speaker",
        nargs="?",
        const="",
        default=None,
        metavar="CORPUS",
        help="also measure the model on another speaker's tracked corpus (default: the shared GRID s4 "
        "clips): uncalibrated lip-gap r beside the volume-driven mouth, adapted from video, and the "
        "running warp's streaming cost",
    )
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.bench.conversion import conversion_bench
    from lipsync_studio.pipeline import Pipeline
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
        from lipsync_studio.bench.export import bench_export

        figures.update(bench_export(pipeline.head))
    if args.gui:
        from lipsync_studio.bench.gui import gui_bench

        figures.update(gui_bench(model=args.model, retrain_cap=args.retrain_cap, trace=args.trace))
    if args.batch:
        from lipsync_studio.bench.batch import batch_figures

        figures.update(batch_figures(pipeline, args.batch))
    if args.robustness:
        from lipsync_studio.bench.robustness import robustness_bench

        figures.update(robustness_bench(pipeline.model))
    if args.live:
        from lipsync_studio.bench.live import live_bench

        figures.update(live_bench(pipeline))
    if args.soak:
        from lipsync_studio.bench.live import soak_bench

        figures.update(soak_bench(pipeline, minutes=args.soak))
    if args.track:
        from lipsync_studio.bench.track import track_bench

        figures.update(track_bench())
    if args.cross_speaker is not None:
        from lipsync_studio.bench.cross_speaker import cross_speaker_bench

        figures.update(cross_speaker_bench(pipeline, args.cross_speaker or None))
    if args.json:
        print(json.dumps(figures, indent=1))
    else:
        for key, value in figures.items():
            print(f"{key}: {value}")
    return 0


def _render_figures(pipeline: object) -> dict[str, object]:
    """render_fps of the default head at 800x600 off-screen, and of ICT-FaceKit when present."""
    from lipsync_studio.bench.render import render_bench
    from lipsync_studio.data.heads import load_head
    from lipsync_studio.errors import HeadError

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
