"""The pictures in docs/: stills of key poses, contact sheets and compare strips.

``python -m lipsync_studio.bench.gallery HEAD OUT_DIR`` regenerates the stills and the contact
sheet of a head (``default``, ``ict`` or a head file), to remake them whenever a head changes;
``--compare AUDIO`` adds ``OUT_DIR/compare_strip_<HEAD>.png``: conventional | proposed (| truth)
at a few frames of AUDIO, converted by the bundled model.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

import moderngl
import numpy as np

from lipsync_studio.bench.contact_sheet import contact_sheet
from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.render.context import create_offscreen_context
from lipsync_studio.render.offscreen import OffscreenRenderer, save_png, weights_for
from lipsync_studio.render.video import track_frames

log = logging.getLogger(__name__)

KEY_POSES: dict[str, dict[str, float]] = {
    "neutral": {},
    "jawOpen": {"jawOpen": 1.0},
    "smile": {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0},
    "pucker": {"mouthPucker": 1.0},
}
"""The poses every head is shown in: ARKit names, which both shipped heads use."""

STILL_VIEWS: tuple[str, ...] = ("front", "three_quarter")
STRIP_FPS = 30.0
"""Frame rate of the compare strip's tracks, which ``--frames`` counts in."""


def write_stills(
    head: Head,
    out_dir: str | Path,
    *,
    prefix: str | None = None,
    config: RenderConfig | None = None,
    ctx: moderngl.Context | None = None,
) -> list[Path]:
    """``<prefix>_<view>_<pose>.png`` for each key pose the head has and each still view."""
    out = Path(out_dir)
    name = prefix or head.name.lower().replace(" ", "_").replace("-", "_")
    paths = []
    with OffscreenRenderer(head, config or RenderConfig(), ctx=ctx) as renderer:
        for pose, named in KEY_POSES.items():
            present = {k: v for k, v in named.items() if k in head.blendshape_names}
            if len(present) < len(named):
                log.warning(
                    "head %s lacks %s; skipping the %s still",
                    head.name,
                    ", ".join(sorted(set(named) - set(present))),
                    pose,
                )
                continue
            for view in STILL_VIEWS:
                renderer.camera.set_preset(view)
                image = renderer.render([weights_for(head, present)], [pose])
                paths.append(save_png(out / f"{name}_{view}_{pose}.png", image))
    return paths


def compare_strip(
    head: Head,
    tracks: Sequence[WeightTrack],
    labels: Sequence[str],
    frames: Sequence[int],
    path: str | Path | None = None,
    *,
    tile: tuple[int, int] = (300, 300),
    view: str = "front",
) -> np.ndarray:
    """Chosen frames of tracks side by side, one row per frame (conventional | proposed | truth).

    Returns
    -------
    np.ndarray [shape=(len(frames) * tile_h, len(tracks) * tile_w, 3), uint8]
    """
    config = RenderConfig(width=tile[0] * len(tracks), height=tile[1])
    rows = [
        image
        for _, image in track_frames(head, tracks, labels=labels, config=config, view=view, frames=frames)
    ]
    fps = tracks[0].fps if tracks else 30.0
    rows = [_stamp_time(row, frame / fps) for row, frame in zip(rows, frames, strict=True)]
    strip = np.concatenate(rows, axis=0)
    if path is not None:
        save_png(path, strip)
    return strip


def _stamp_time(image: np.ndarray, seconds: float) -> np.ndarray:
    """Write the row's time into its bottom-left corner, so a reader knows which moment it is."""
    from PIL import Image, ImageDraw

    pil = Image.fromarray(image)
    draw = ImageDraw.Draw(pil)
    text = f"t = {seconds:.2f} s"
    x, y = 8, image.shape[0] - 24
    draw.rectangle((x - 4, y - 2, x + 8 * len(text), y + 16), fill=(30, 30, 34))
    draw.text((x, y), text, fill=(235, 235, 235))
    return np.asarray(pil)


def main(argv: Sequence[str] | None = None) -> int:
    from lipsync_studio.data.heads import load_head

    parser = argparse.ArgumentParser(
        prog="python -m lipsync_studio.bench.gallery",
        description="Render a head's docs stills and contact sheet.",
    )
    parser.add_argument("head", help="'default', 'ict' or a head file")
    parser.add_argument("out", type=Path, help="docs folder (stills go into OUT/stills)")
    parser.add_argument("--prefix", default=None, help="file name prefix (default: HEAD)")
    parser.add_argument(
        "--compare",
        type=Path,
        default=None,
        metavar="AUDIO",
        help="also write a compare strip of this corpus utterance",
    )
    parser.add_argument("--frames", default="15,30,45,60", help=f"strip frames at {STRIP_FPS:g} fps")
    args = parser.parse_args(argv)
    head = load_head(args.head)
    prefix = args.prefix or args.head
    ctx = create_offscreen_context()
    write_stills(head, args.out / "stills", prefix=prefix, ctx=ctx)
    contact_sheet(head, path=args.out / f"contact_sheet_{prefix}.png", tile=(220, 220), ctx=ctx)
    if args.compare is not None:
        from lipsync_studio.pipeline import Pipeline
        from lipsync_studio.pipeline.compare import compare_tracks

        tracks, labels = compare_tracks(Pipeline.load(head=head), args.compare, fps=STRIP_FPS)
        frames = [int(f) for f in args.frames.split(",")]
        compare_strip(head, tracks, labels, frames, args.out / f"compare_strip_{prefix}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
