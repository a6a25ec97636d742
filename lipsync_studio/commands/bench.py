"""`lipsync bench [--json] [--render] [--export] [--gui]`: speed figures measured in one run."""

from __future__ import annotations

import argparse
import json
import platform


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("bench", help="measure conversion, solver, render and export speed")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    p.add_argument("--model", default=None)
    p.add_argument("--head", default=None)
    p.add_argument("--audio", default=None, help="clip to repeat to 60 s (default: the bundled demo)")
    p.add_argument("--render", action="store_true", help="also measure off-screen rendering")
    p.add_argument("--export", action="store_true", help="also measure the exporters")
    p.add_argument("--gui", action="store_true", help="also measure the GUI's worst event-loop stall")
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

        figures.update(gui_bench())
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
