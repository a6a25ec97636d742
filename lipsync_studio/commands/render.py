"""`lipsync render AUDIO`: a video (audio muxed in) or PNG stills of the animated head.

``--compare`` puts conventional | proposed (| truth, when the corpus landmark track sits beside
the audio) side by side, all solved to weights by the same solver so they share one space.
Runs without any display, on a headless EGL context.
"""

from __future__ import annotations

import argparse
import logging
import re
from pathlib import Path

from lipsync_studio.config import COMPARE_METHODS, METHODS, RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ParameterError

log = logging.getLogger(__name__)


def _size(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 1280x720, got {text!r}")
    return int(match.group(1)), int(match.group(2))


def _frames(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected frame indices like 0,80,150, got {text!r}") from None
    if not values or min(values) < 0:
        raise argparse.ArgumentTypeError("expected one or more frame indices >= 0")
    return values


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "render",
        help="render the animated head to an MP4 (with the audio) or to PNG stills",
        description=(
            "Convert AUDIO to blendshape weights and render the head off-screen: an H.264 MP4 "
            "with the audio muxed in, or with --frames PNG stills of those frame indices. "
            "--compare shows conventional | proposed (| truth) side by side."
        ),
    )
    p.add_argument("audio", type=Path, metavar="AUDIO", help="speech audio file (wav, flac, ...)")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="OUT",
        help="output .mp4, or a folder with --frames",
    )
    p.add_argument(
        "--method", default="proposed", choices=METHODS, help="conversion method (default: proposed)"
    )
    p.add_argument(
        "--compare",
        action="store_true",
        help="conventional | proposed (| truth when the corpus landmark npz is beside AUDIO)",
    )
    p.add_argument(
        "--size", type=_size, default=(1280, 720), metavar="WxH", help="picture size (default 1280x720)"
    )
    p.add_argument("--fps", type=float, default=30.0, help="video frame rate (default 30)")
    p.add_argument(
        "--frames",
        type=_frames,
        default=None,
        metavar="I,J,...",
        help="write PNG stills of these frame indices (at --fps) into OUT instead of a video",
    )
    p.add_argument(
        "--view",
        default="front",
        choices=("front", "three_quarter", "profile"),
        help="camera preset (default front)",
    )
    p.add_argument(
        "--head",
        default=None,
        metavar="H",
        help="head: 'default', 'ict', a .npz, a .glb/.gltf or an OBJ folder",
    )
    p.add_argument(
        "--model",
        type=Path,
        default=None,
        metavar="M",
        help="model file from `lipsync train` (default: the bundled one)",
    )
    p.add_argument(
        "--track",
        type=Path,
        default=None,
        metavar="TRACK.json",
        help="render this weight track (from `lipsync convert`) instead of converting AUDIO",
    )
    p.add_argument("--samples", type=int, default=4, help="MSAA samples (default 4)")
    p.set_defaults(run=run)


def _tracks_from_pipeline(args: argparse.Namespace) -> tuple[Head, list[WeightTrack], list[str]]:
    from lipsync_studio.pipeline import Pipeline
    from lipsync_studio.pipeline.compare import TRUTH, compare_tracks

    pipe = Pipeline.load(model=args.model, head=args.head)
    methods = COMPARE_METHODS if args.compare else (args.method,)
    tracks, labels = compare_tracks(pipe, args.audio, fps=args.fps, methods=methods, truth=args.compare)
    if args.compare and TRUTH not in labels:
        log.info("no corpus landmark track beside %s; comparing without truth", args.audio)
    if pipe.head is not None:
        return pipe.head, tracks, labels
    # A model whose visual features are the weights themselves carries no head: draw on --head.
    from lipsync_studio.data.heads import load_head

    return load_head(args.head), tracks, labels


def _tracks_from_file(args: argparse.Namespace) -> tuple[Head, list[WeightTrack], list[str]]:
    from lipsync_studio.data.heads import load_head
    from lipsync_studio.io.export.json_track import read_track

    if args.compare:
        raise ParameterError("--compare converts AUDIO with each method; it cannot be used with --track")
    track = read_track(args.track)
    if abs(track.fps - args.fps) > 1e-6:
        log.info("rendering %s at its own %.6g fps, not --fps %.6g", args.track, track.fps, args.fps)
    return load_head(args.head), [track], [""]


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.commands.common import tqdm_progress
    from lipsync_studio.render.video import write_stills, write_video

    if not args.audio.is_file():
        raise ParameterError(f"audio file {args.audio} not found")
    if args.fps <= 0:
        raise ParameterError(f"--fps must be positive, got {args.fps}")
    width, height = args.size
    config = RenderConfig(width=width, height=height, samples=args.samples)
    head, tracks, labels = _tracks_from_file(args) if args.track is not None else _tracks_from_pipeline(args)
    shown_labels = labels if len(tracks) > 1 else None
    update, close = tqdm_progress("render", unit="frame")
    try:
        if args.frames is not None:
            paths = write_stills(
                head,
                tracks,
                args.output,
                args.frames,
                labels=shown_labels,
                config=config,
                view=args.view,
                progress=update,
            )
            log.info("wrote %d stills into %s", len(paths), args.output)
        else:
            write_video(
                head,
                tracks,
                args.output,
                audio=args.audio,
                labels=shown_labels,
                config=config,
                view=args.view,
                progress=update,
            )
            log.info("wrote %s", args.output)
    finally:
        close()
    return 0
