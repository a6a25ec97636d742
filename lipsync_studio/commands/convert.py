"""`lipsync convert AUDIO -o OUT.json [--method ...] [--model M] [--head H] [--beta B] ...`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from lipsync_studio.config import EXPORT_FPS, METHODS, ConvertConfig, SolverConfig


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d, s = ConvertConfig(), SolverConfig()
    p = subparsers.add_parser("convert", help="convert speech to blendshape weight tracks")
    p.add_argument("audio", help="audio file (WAV, FLAC, OGG, MP3)")
    p.add_argument("-o", "--output", required=True, help="weight track to write (.json)")
    p.add_argument("--method", choices=METHODS, default=d.method)
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument("--head", default=None, help="head: default, ict, or a head file/folder")
    p.add_argument("--beta", type=float, default=s.beta, help="regularisation beta of eq. 12")
    p.add_argument("--r", type=float, default=s.r, help="sigmoid slope r of eq. 13")
    p.add_argument(
        "--history", type=int, default=None, help="L of the proposed method (default: the model's)"
    )
    p.add_argument("--max-iter", type=int, default=s.max_iter, help="L-BFGS iterations per frame")
    p.add_argument(
        "--solver",
        choices=("paper", "qp"),
        default=s.solver,
        help="paper: sigmoid + L-BFGS; qp: exact box QP",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=d.fps,
        help="output frame rate: " + ", ".join(f"{f:g}" for f in EXPORT_FPS),
    )
    p.add_argument("--fbx", default=None, help="also write a binary FBX with the head and its animation")
    p.add_argument("--gltf", default=None, help="also write a GLB with morph-target animation")
    p.add_argument("--csv", default=None, help="also write a Live Link Face / ARKit CSV")
    p.add_argument("--name-map", default=None, help="JSON map renaming or merging channels for your rig")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.errors import ParameterError
    from lipsync_studio.pipeline import Pipeline

    if args.fps not in EXPORT_FPS:
        raise ParameterError(
            f"--fps must be one of {', '.join(f'{f:g}' for f in EXPORT_FPS)}, got {args.fps:g}"
        )
    config = ConvertConfig(
        method=args.method,
        history=args.history,
        fps=args.fps,
        solver=SolverConfig(beta=args.beta, r=args.r, max_iter=args.max_iter, solver=args.solver),
    )
    pipeline = Pipeline.load(args.model, args.head)
    if (
        config.history is not None
        and config.method == "proposed"
        and config.history not in pipeline.model.histories
    ):
        raise ParameterError(
            f"the model has no principal GMM for L={config.history} "
            f"(it has {list(pipeline.model.histories)}); train one with `lipsync train ... --histories ...`"
        )
    track = pipeline.convert_file(args.audio, config)
    from lipsync_studio.io.export import write_exports

    written = write_exports(
        track,
        pipeline.head,
        json=args.output,
        fbx=args.fbx,
        gltf=args.gltf,
        csv=args.csv,
        name_map=args.name_map,
    )
    for path in written:
        print(f"wrote {Path(path).resolve()}")
    print(
        f"{track.n_frames} frames at {track.fps:g} fps ({track.seconds:.2f} s), method {config.method}, "
        f"{len(track.names)} channels",
        file=sys.stderr,
    )
    return 0
