"""A labelled grid of a head's blendshapes, each at weight 1: the quickest check of a head."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import moderngl
import numpy as np

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.errors import ParameterError
from lipsync_studio.render.offscreen import OffscreenRenderer, save_png, weights_for


def contact_sheet(
    head: Head,
    names: Sequence[str] | None = None,
    path: str | Path | None = None,
    *,
    tile: tuple[int, int] = (240, 240),
    columns: int | None = None,
    view: str = "front",
    weight: float = 1.0,
    include_neutral: bool = True,
    samples: int = 4,
    ctx: moderngl.Context | None = None,
) -> np.ndarray:
    """Render every blendshape (or ``names``) at ``weight``, one labelled tile each, in a grid.

    Parameters
    ----------
    head : Head
    names : blendshape names to show, in order; all of them if None
    path : PNG to write, or None
    tile : (width, height) of one tile in pixels
    columns : tiles per row; about sqrt(4/3 * count) if None
    view : camera preset for every tile
    weight : weight of the shown blendshape
    include_neutral : put the neutral face first, labelled "neutral"
    samples : MSAA samples
    ctx : an existing context to reuse, or None for a headless one

    Returns
    -------
    np.ndarray [shape=(rows * tile_h, columns * tile_w, 3), uint8]
    """
    shown = list(head.blendshape_names if names is None else names)
    unknown = [n for n in shown if n not in head.blendshape_names]
    if unknown:
        raise ParameterError(f"head {head.name!r} has no blendshapes {', '.join(unknown)}")
    entries: list[tuple[str, dict[str, float]]] = [("neutral", {})] if include_neutral else []
    entries += [(n, {n: weight}) for n in shown]
    if not entries:
        raise ParameterError("contact_sheet needs at least one tile")
    cols = columns or max(1, round(math.sqrt(len(entries) * 4.0 / 3.0)))
    rows = -(-len(entries) // cols)
    tw, th = tile
    sheet = np.zeros((rows * th, cols * tw, 3), dtype=np.uint8)
    sheet[:] = 24
    config = RenderConfig(width=tw, height=th, samples=samples)
    with OffscreenRenderer(head, config, ctx=ctx) as renderer:
        renderer.camera.set_preset(view)
        for k, (label, named) in enumerate(entries):
            image = renderer.render([weights_for(head, named)], [label])
            r, c = divmod(k, cols)
            sheet[r * th : (r + 1) * th, c * tw : (c + 1) * tw] = image
    if path is not None:
        save_png(path, sheet)
    return sheet
