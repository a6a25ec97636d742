"""A contact sheet of a tracked video: sampled frames with their 68 points drawn, to check by eye."""

from __future__ import annotations

import math
from pathlib import Path
from typing import BinaryIO

import numpy as np

from lipsync_studio.io.atomic import atomic_write
from lipsync_studio.io.video import VideoInfo, VideoReader

SHEET_FRAMES = 12
TILE_WIDTH = 320
_GROUPS = (
    (range(0, 17), (255, 210, 0)),  # jaw
    (range(17, 27), (0, 200, 255)),  # brows
    (range(27, 36), (255, 120, 0)),  # nose
    (range(36, 48), (0, 255, 120)),  # eyes
    (range(48, 68), (255, 40, 90)),  # lips
)


def sample_frames(n_frames: int, *, count: int = SHEET_FRAMES) -> np.ndarray:
    """``count`` frame indices spread evenly over ``n_frames``, first and last included."""
    return np.unique(
        np.linspace(0, max(n_frames - 1, 0), num=min(count, max(n_frames, 1))).round().astype(int)
    )


def write_contact_sheet(
    info: VideoInfo,
    landmarks: np.ndarray,
    path: Path,
    *,
    count: int = SHEET_FRAMES,
    tile_width: int = TILE_WIDTH,
) -> Path:
    """Decode ``info``'s video again and write a PNG grid of sampled frames with their points.

    Parameters
    ----------
    info : the tracked video
    landmarks : np.ndarray [shape=(T, 68, 2)], the points of every decoded frame (NaN rows for
        frames without a face, shown as "no face")
    path : the PNG to write (atomically)
    count : frames shown
    tile_width : width of one tile in pixels; the height keeps the frame's aspect
    """
    from PIL import Image, ImageDraw

    wanted = {int(i) for i in sample_frames(len(landmarks), count=count)}
    width, height = info.frame_size
    scale = tile_width / width
    tile_height = max(1, int(round(height * scale)))
    columns = min(4, len(wanted)) or 1
    rows = math.ceil(len(wanted) / columns)
    sheet = Image.new("RGB", (columns * tile_width, rows * tile_height), (30, 30, 30))
    slot = 0
    for i, frame in enumerate(VideoReader(info)):
        if i not in wanted:
            continue
        tile = Image.fromarray(frame).resize((tile_width, tile_height), Image.Resampling.BILINEAR)
        draw = ImageDraw.Draw(tile)
        pts = landmarks[i] * scale if i < len(landmarks) else np.full((68, 2), np.nan)
        if np.isfinite(pts).all():
            r = max(1.0, tile_width / 220)
            for group, colour in _GROUPS:
                for x, y in pts[list(group)]:
                    draw.ellipse((x - r, y - r, x + r, y + r), fill=colour)
            label = f"frame {i}"
        else:
            label = f"frame {i}: no face"
        draw.rectangle((0, 0, 8 * len(label) + 6, 14), fill=(0, 0, 0))
        draw.text((3, 1), label, fill=(255, 255, 255))
        sheet.paste(tile, ((slot % columns) * tile_width, (slot // columns) * tile_height))
        slot += 1

    def produce(fh: BinaryIO) -> None:
        sheet.save(fh, format="PNG")

    return atomic_write(path, produce)
