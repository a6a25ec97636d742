"""`lipsync export TRACK.json`: read a weight track back, validate it, and re-export it.

``--head`` puts the track onto another head (its channels are matched by name, then through
the ARKit names); FBX and glTF carry that head's mesh. Without ``--head`` they use the head the
track names (its ``head.source`` file or ``head.name``), else the bundled default head.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from lipsync_studio.config import EXPORT_FPS
from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ParameterError

logger = logging.getLogger(__name__)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    rates = ", ".join(f"{r:g}" for r in EXPORT_FPS)
    p = subparsers.add_parser(
        "export",
        help="re-export a weight track (JSON) as FBX, glTF, CSV or JSON, onto any head",
        description=(
            "Read a lipsync-studio.weights JSON track, validate it, and write any of FBX (binary "
            "7.4), GLB, Live Link Face CSV and JSON. --head retargets onto another head."
        ),
    )
    p.add_argument("track", type=Path, metavar="TRACK.json", help="weight track from `lipsync convert`")
    p.add_argument(
        "--head",
        default=None,
        metavar="H",
        help="head: 'default', 'ict', a .npz, a .glb/.gltf or an OBJ folder",
    )
    p.add_argument("--fbx", type=Path, default=None, metavar="F", help="write binary FBX here")
    p.add_argument("--gltf", type=Path, default=None, metavar="G", help="write GLB here")
    p.add_argument("--csv", type=Path, default=None, metavar="C", help="write Live Link Face CSV here")
    p.add_argument("--json", type=Path, default=None, metavar="J", help="write the JSON track here")
    p.add_argument(
        "--name-map",
        type=Path,
        default=None,
        metavar="MAP.json",
        help="rename/merge channels onto your rig: {target: source or [sources]}",
    )
    p.add_argument(
        "--fps",
        type=float,
        default=None,
        metavar="FPS",
        help=f"resample to this frame rate ({rates}); default: the track's",
    )
    p.set_defaults(run=run)


def _head_for(track: WeightTrack, spec: str | None, needed: bool) -> Head | None:
    from lipsync_studio.data.heads import load_head

    if spec is not None:
        return load_head(spec)
    if not needed:
        return None
    source = track.head.get("source")
    if isinstance(source, str) and source and Path(source).exists():
        logger.info("using the track's head %s", source)
        return load_head(source)
    name = track.head.get("name")
    if name in ("default", "ict"):
        logger.info("using the track's head %r", name)
        return load_head(str(name))
    logger.info("the track names no loadable head; using the bundled default head")
    return load_head(None)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.io.export import read_track, write_export_paths

    outputs = {"json": args.json, "fbx": args.fbx, "gltf": args.gltf, "csv": args.csv}
    if all(v is None for v in outputs.values()):
        raise ParameterError("nothing to write: give at least one of --fbx, --gltf, --csv, --json")
    track = read_track(args.track)
    head = _head_for(track, args.head, needed=args.fbx is not None or args.gltf is not None)
    # Resampled, not converted again: a track file carries no audio to convert.
    written = write_export_paths(track, head, outputs, name_map=args.name_map, fps=args.fps)
    for path in written:
        logger.info("wrote %s", path)
    return 0
