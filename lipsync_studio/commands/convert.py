"""`lipsync convert AUDIO -o OUT.json [--method ...] [--model M] [--head H] [--beta B] ...`."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from lipsync_studio.commands.common import add_vtln_option, convert_config
from lipsync_studio.config import EXPORT_FPS, METHODS, SHAPE_SETS, SOLVERS, ConvertConfig, SolverConfig

if TYPE_CHECKING:
    from lipsync_studio.core.track import WeightTrack
    from lipsync_studio.pipeline import Pipeline


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    d, s = ConvertConfig(), SolverConfig()
    p = subparsers.add_parser("convert", help="convert speech to blendshape weight tracks")
    p.add_argument("audio", nargs="+", help="audio files (WAV, FLAC, OGG, MP3) or folders of them")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="weight track to write (.json); with several inputs, a folder for one set of files each",
    )
    p.add_argument(
        "--jobs", type=int, default=0, help="parallel conversions for many files (0: one per core)"
    )
    p.add_argument("--method", choices=METHODS, default=d.method)
    add_vtln_option(p)
    p.add_argument("--model", default=None, help="model file (default: the bundled model)")
    p.add_argument(
        "--voice",
        default=None,
        metavar="VOICE.npz",
        help="a voice calibration from `lipsync adapt` for this model; 'auto' calibrates to each file "
        "itself (files of 5 s or more)",
    )
    p.add_argument("--head", default=None, help="head: default, ict, or a head file/folder")
    p.add_argument("--beta", type=float, default=s.beta, help="regularisation beta of eq. 12")
    p.add_argument(
        "--r",
        type=float,
        default=s.r,
        help="sigmoid slope r of eq. 13; changes no weight beyond rounding (the solver is "
        "invariant to rescaling theta): tune --max-iter or --beta",
    )
    p.add_argument(
        "--history", type=int, default=None, help="L of the proposed method (default: the model's)"
    )
    p.add_argument(
        "--articulation",
        type=float,
        default=d.articulation,
        help="0..1: scale the mouth's movement towards the training truth's variance (GMMs under-open)",
    )
    p.add_argument(
        "--max-iter", type=int, default=s.max_iter, help="solver iterations per frame (paper, lbfgs)"
    )
    p.add_argument(
        "--solver",
        choices=SOLVERS,
        default=s.solver,
        help="paper: sigmoid form (eq. 13-14), Newton to convergence; lbfgs: the same by L-BFGS, as "
        "published; qp: exact box QP",
    )
    p.add_argument(
        "--shapes",
        choices=SHAPE_SETS,
        default=s.shapes,
        help="blendshapes the solve may use: all, or mouth (jaw and mouth only; brows and lids stay at rest)",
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
    config = convert_config(args)
    voice = None if args.voice in (None, "auto") else args.voice
    pipeline = Pipeline.load(args.model, args.head, voice=voice)
    if (
        config.history is not None
        and config.method == "proposed"
        and config.history not in pipeline.model.histories
    ):
        raise ParameterError(
            f"the model has no principal GMM for L={config.history} "
            f"(it has {list(pipeline.model.histories)}); train one with `lipsync train ... --histories ...`"
        )
    inputs = expand_inputs(args.audio)
    if len(args.audio) == 1 and not Path(args.audio[0]).is_dir():
        track, written = convert_one(pipeline, inputs[0], config, args, _single_outputs(args))
        for path in written:
            print(f"wrote {Path(path).resolve()}")
        print(
            f"{track.n_frames} frames at {track.fps:g} fps ({track.seconds:.2f} s), "
            f"method {config.method}, {len(track.names)} channels",
            file=sys.stderr,
        )
        return 0
    return convert_many(inputs, config, args)


AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3")


def expand_inputs(items: list[str]) -> list[Path]:
    """Files as given, and the audio files inside any folder (sorted), without duplicates."""
    from lipsync_studio.errors import ParameterError

    out: list[Path] = []
    for item in items:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.iterdir() if p.suffix.lower() in AUDIO_SUFFIXES)
            if not found:
                raise ParameterError(f"{path}: the folder holds no WAV, FLAC, OGG or MP3 files")
            out.extend(found)
        else:
            out.append(path)
    return list(dict.fromkeys(out))


_EXTRA_FORMATS = ("fbx", "gltf", "csv")
"""The formats written beside the JSON track when their flag (--fbx, --gltf, --csv) is given."""


def _single_outputs(args: argparse.Namespace) -> dict[str, str | Path | None]:
    return {"json": args.output} | {f: getattr(args, f) for f in _EXTRA_FORMATS}


def convert_one(
    pipeline: Pipeline,
    audio: Path,
    config: ConvertConfig,
    args: argparse.Namespace,
    outputs: Mapping[str, str | Path | None],
) -> tuple[WeightTrack, list[Path]]:
    """Convert one file and write its exports; returns (track, written paths)."""
    from lipsync_studio.pipeline.export import export_clip

    if getattr(args, "voice", None) == "auto":
        pipeline = pipeline.calibrated_to_file(audio)
    track = pipeline.convert_file(audio, config)
    return track, export_clip(pipeline, track, None, outputs, name_map=args.name_map)


def convert_many(inputs: list[Path], config: ConvertConfig, args: argparse.Namespace) -> int:
    """Convert many files through the batch runner (``pipeline.batch``), one progress bar; a bad
    file is reported and skipped, and files converted before with the same content are not redone.

    Returns 0 when all converted, 1 when some failed, 2 when none did.
    """
    from lipsync_studio.commands.common import progress_bar
    from lipsync_studio.pipeline.batch import LineSettings, lines_from_files, run_batch

    settings = LineSettings(
        config=config,
        formats=("json", *(f for f in _EXTRA_FORMATS if getattr(args, f))),
        model=Path(args.model) if args.model else None,
        head=args.head,
        voice=args.voice,
        name_map=Path(args.name_map) if args.name_map else None,
    )
    folder = Path(args.output)
    with progress_bar("converting", "file") as update:
        result = run_batch(lines_from_files(inputs, settings), folder, jobs=args.jobs, progress=update)
    for row in result.rows:
        if row.status == "failed":
            print(f"lipsync convert: skipped: {row.error}", file=sys.stderr)
    ok, skipped = result.count("converted"), result.count("skipped")
    unchanged = f" ({skipped} unchanged since the last run)" if skipped else ""
    print(
        f"converted {ok + skipped} of {len(inputs)} files into {folder.resolve()}{unchanged}",
        file=sys.stderr,
    )
    if result.count("failed"):
        return 2 if ok + skipped == 0 else 1
    return 0
