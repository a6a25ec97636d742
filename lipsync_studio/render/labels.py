"""Head labels ("conventional", "proposed", "truth"): text drawn by Pillow, shown as a texture.

Drawing the label in GL rather than on a read-back image means the GUI's widget and the
off-screen renderer show the same thing.
"""

from __future__ import annotations

import functools

import moderngl
import numpy as np
from PIL import Image, ImageDraw, ImageFont

_TEXT = (240, 240, 240, 255)
_BOX = (16, 17, 20, 170)


@functools.lru_cache(maxsize=16)
def _font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    # DejaVu Sans hints well at small sizes; Pillow's bundled scalable font is the fallback.
    try:
        return ImageFont.truetype("DejaVuSans.ttf", size)
    except OSError:
        try:
            return ImageFont.load_default(size=size)
        except (TypeError, OSError):
            return ImageFont.load_default()


def label_image(text: str, *, height: int) -> np.ndarray:
    """Text on a translucent dark box, premultiplied RGBA.

    Parameters
    ----------
    text : str
    height : int, box height in pixels (the text is about 60 % of it)

    Returns
    -------
    np.ndarray [shape=(height, w, 4), uint8], top row first
    """
    height = max(int(height), 8)
    font = _font(max(int(round(height * 0.6)), 6))
    left, top, right, bottom = font.getbbox(text)
    pad = height // 2
    width = max(int(right - left) + 2 * pad, height)
    image = Image.new("RGBA", (width, height), (0, 0, 0, 0))
    draw = ImageDraw.Draw(image)
    draw.rounded_rectangle((0, 0, width - 1, height - 1), radius=height // 3, fill=_BOX)
    text_y = (height - (bottom - top)) / 2 - top
    draw.text((pad - left, text_y), text, font=font, fill=_TEXT)
    rgba = np.asarray(image, dtype=np.float32)
    rgba[..., :3] *= rgba[..., 3:4] / 255.0
    return rgba.round().astype(np.uint8)


class LabelTextures:
    """Textures of label images, made once per (text, height) and reused every frame."""

    def __init__(self, ctx: moderngl.Context) -> None:
        self.ctx = ctx
        self._cache: dict[tuple[str, int], moderngl.Texture] = {}

    def get(self, text: str, height: int) -> moderngl.Texture:
        key = (text, int(height))
        texture = self._cache.get(key)
        if texture is None:
            pixels = label_image(text, height=height)
            # GL's first row is the bottom one.
            texture = self.ctx.texture((pixels.shape[1], pixels.shape[0]), 4,
                                       np.ascontiguousarray(pixels[::-1]).tobytes())
            texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            if len(self._cache) > 64:
                self.release()
            self._cache[key] = texture
        return texture

    def release(self) -> None:
        for texture in self._cache.values():
            texture.release()
        self._cache.clear()
