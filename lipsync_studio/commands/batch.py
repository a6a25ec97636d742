"""`lipsync batch MANIFEST|FOLDER -o OUT_DIR [--scheduler none|local|tcp://HOST:PORT] ...`.

Converts every line of a manifest (or every audio file of a folder) into weight tracks,
skipping lines converted before with the same content, on joblib's local processes, a Dask
LocalCluster or a running Dask cluster.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lipsync_studio.commands.common import add_vtln_option, convert_config, name_list, progress_bar
from lipsync_studio.config import (
    EXPORT_FPS,
    METHODS,
    SCHEDULERS,
    SHAPE_SETS,
    SOLVERS,
    ConvertConfig,
    SolverConfig,
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from lipsync_studio.pipeline.batch import BATCH_SOLVER, SHIP_MODES

    d, s = ConvertConfig(), SolverConfig()
    p = subparsers.add_parser(
        "batch",
        help="convert a manifest or folder of dialogue lines, resumably, locally or on a Dask cluster",
    )
    p.add_argument(
        "source",
        metavar="MANIFEST|FOLDER",
        help="a CSV with a 'path' column (optional: name, model, head, method, fps, name_map, "
        "formats, voice) or a folder of audio files",
    )
    p.add_argument("-o", "--output", required=True, metavar="OUT_DIR", help="folder for the outputs")
    p.add_argument(
        "--scheduler",
        default=SCHEDULERS[0],
        help="none: joblib's local processes (default); local: a Dask LocalCluster of processes; "
        "tcp://HOST:PORT: a running Dask scheduler",
    )
    p.add_argument(
        "--jobs", type=int, default=0, help="local processes or LocalCluster workers (0: one per core)"
    )
    p.add_argument(
        "--ship",
        choices=SHIP_MODES,
        default="path",
        help="path: workers read models and audio by path (shared file system); scatter: send each "
        "model to every worker once and the audio with its line",
    )
    p.add_argument(
        "--report",
        default=None,
        help="report file, .csv or .json (default: OUT_DIR/batch_report.csv)",
    )
    p.add_argument(
        "--formats",
        type=name_list,
        default=("json",),
        help="output formats, comma-separated: json, fbx, gltf, csv (default: json)",
    )
    p.add_argument("--method", choices=METHODS, default=d.method)
    add_vtln_option(p)
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument("--head", default=None, help="head: default, ict, or a head file/folder")
    p.add_argument("--voice", default=None, metavar="VOICE.npz", help="voice calibration, or 'auto'")
    p.add_argument("--name-map", default=None, help="JSON map renaming or merging channels for your rig")
    p.add_argument(
        "--fps",
        type=float,
        default=d.fps,
        help="output frame rate: " + ", ".join(f"{f:g}" for f in EXPORT_FPS),
    )
    p.add_argument("--history", type=int, default=None, help="L of the proposed method")
    p.add_argument("--articulation", type=float, default=d.articulation)
    p.add_argument("--beta", type=float, default=s.beta, help="regularisation beta of eq. 12")
    p.add_argument(
        "--max-iter", type=int, default=s.max_iter, help="solver iterations per frame (paper, lbfgs)"
    )
    p.add_argument(
        "--solver",
        choices=SOLVERS,
        default=BATCH_SOLVER,
        help="paper: sigmoid form, Newton; lbfgs: sigmoid form, L-BFGS; qp: exact box QP "
        f"(default for batches: {BATCH_SOLVER}, the faster on dialogue lines as measured by "
        "`lipsync bench --batch`)",
    )
    p.add_argument("--shapes", choices=SHAPE_SETS, default=s.shapes)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.pipeline.batch import LineSettings, read_lines, run_batch
    from lipsync_studio.pipeline.cluster import check_scheduler

    check_scheduler(args.scheduler)
    config = convert_config(args)
    settings = LineSettings(
        config=config,
        formats=tuple(args.formats),
        model=Path(args.model) if args.model else None,
        head=args.head,
        voice=args.voice,
        name_map=Path(args.name_map) if args.name_map else None,
    )
    lines = read_lines(args.source, settings)
    out = Path(args.output)
    report = Path(args.report) if args.report else out / "batch_report.csv"
    with progress_bar("converting", "line") as update:
        result = run_batch(
            lines, out, scheduler=args.scheduler, jobs=args.jobs, ship=args.ship,
            report=report, progress=update,
        )  # fmt: skip
    for row in result.rows:
        if row.status == "failed":
            print(f"lipsync batch: failed: {row.error}", file=sys.stderr)
    c = result.counts
    print(
        f"{len(lines)} lines: {c['converted']} converted, {c['skipped']} unchanged (skipped), "
        f"{c['failed']} failed; {result.audio_seconds:.1f} s of audio in {result.wall_seconds:.1f} s "
        f"on {result.workers} workers ({result.scheduler}); report {report}",
        file=sys.stderr,
    )
    if c["failed"]:
        return 2 if c["failed"] == len(lines) else 1
    return 0
