"""Render the application icon: the default head's face, mid-syllable, on a rounded square.

    python packaging/make_icon.py [OUT.png]      (default: assets/icons/lipsync-studio.png)

The picture comes from the same off-screen renderer as `lipsync render`, so the icon is the
head the app shows. It needs an OpenGL 3.3 context (headless EGL is enough; no display).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from lipsync_studio.config import RenderConfig
from lipsync_studio.data.heads import load_head
from lipsync_studio.render.offscreen import render_still

REPO = Path(__file__).resolve().parent.parent
ICON_SIZE = 256
# Rendered larger, then reduced: the reduction smooths the silhouette better than MSAA alone.
RENDER_SIZE = 768
# An open "ah" with a slight smile reads as "speaking" even at 48 px in a launcher.
POSE = {
    "jawOpen": 0.45,
    "mouthSmile_L": 0.25,
    "mouthSmile_R": 0.25,
    "mouthUpperUp_L": 0.2,
    "mouthUpperUp_R": 0.2,
}


def rounded_mask(size: int, radius: int) -> Image.Image:
    """An 8-bit alpha mask of a rounded square, drawn at 4x and reduced for smooth corners."""
    big = Image.new("L", (size * 4, size * 4), 0)
    ImageDraw.Draw(big).rounded_rectangle((0, 0, size * 4 - 1, size * 4 - 1), radius * 4, fill=255)
    return big.resize((size, size), Image.Resampling.LANCZOS)


def make_icon(out: Path) -> Path:
    """Write the ``ICON_SIZE`` square RGBA icon to ``out`` and return it."""
    head = load_head()
    config = RenderConfig(width=RENDER_SIZE, height=RENDER_SIZE, samples=4, fov_degrees=19.0)
    rgb = render_still(head, POSE, view="front", config=config)
    image = Image.fromarray(np.ascontiguousarray(rgb)).resize(
        (ICON_SIZE, ICON_SIZE), Image.Resampling.LANCZOS
    )
    icon = image.convert("RGBA")
    icon.putalpha(rounded_mask(ICON_SIZE, ICON_SIZE // 6))
    out.parent.mkdir(parents=True, exist_ok=True)
    icon.save(out, optimize=True)
    return out


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else REPO / "assets" / "icons" / "lipsync-studio.png"
    print(make_icon(target))
