"""Off-screen rendering to numpy images and PNG files, on a headless EGL context."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import moderngl
import numpy as np
from PIL import Image

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.errors import ExportError, ParameterError
from lipsync_studio.render.camera import OrbitCamera
from lipsync_studio.render.context import OffscreenTarget, create_offscreen_context
from lipsync_studio.render.renderer import HeadRenderer


class OffscreenRenderer:
    """Render ``heads`` copies of ``head`` side by side into images.

    Parameters
    ----------
    head : Head
    config : RenderConfig, image size, MSAA samples, field of view, background
    heads : int, copies side by side (e.g. 3 for conventional | proposed | truth)
    blend : str, ``"cpu"`` or ``"gpu"``
    ctx : moderngl.Context or None, an existing context to share; a headless one is made if None
    edge_filter : bool, smooth edges with an FXAA-style pass when ``config.samples`` is 0 or 1

    Examples
    --------
    >>> r = OffscreenRenderer(head, RenderConfig(width=640, height=480))
    >>> image = r.render([weights])            # (480, 640, 3) uint8
    >>> save_png("still.png", image)
    """

    def __init__(self, head: Head, config: RenderConfig | None = None, *, heads: int = 1,
                 blend: str = "cpu", ctx: moderngl.Context | None = None,
                 edge_filter: bool = True) -> None:
        self.config = config or RenderConfig()
        self.ctx = ctx if ctx is not None else create_offscreen_context()
        self._owns_ctx = ctx is None
        self.target = OffscreenTarget(self.ctx, (self.config.width, self.config.height),
                                      samples=self.config.samples, edge_filter=edge_filter)
        self.renderer = HeadRenderer(self.ctx, head, config=self.config, heads=heads, blend=blend)

    @property
    def camera(self) -> OrbitCamera:
        return self.renderer.camera

    @property
    def head(self) -> Head:
        return self.renderer.head

    def draw(self, weights_per_head: Sequence[np.ndarray] | None = None,
             labels: Sequence[str] | None = None) -> None:
        """Draw without reading back (the image stays on the GPU until :meth:`read`)."""
        if weights_per_head is None:
            neutral = np.zeros(self.head.n_blendshapes, np.float32)
            weights_per_head = [neutral] * self.renderer.n_heads
        self.renderer.draw(self.target.framebuffer, weights_per_head, labels=labels)

    def read(self) -> np.ndarray:
        """The last drawn picture, (H, W, 3) uint8, top row first."""
        # Labels are drawn by Pillow, already smooth: only the heads need the edge filter.
        return self.target.read(self.renderer.drawn_region)

    def render(self, weights_per_head: Sequence[np.ndarray] | None = None,
               labels: Sequence[str] | None = None) -> np.ndarray:
        """Draw the heads with weights (one (J,) array each) and labels; (H, W, 3) uint8.

        ``None`` weights draw every head at the neutral.
        """
        self.draw(weights_per_head, labels)
        return self.read()

    def release(self) -> None:
        self.renderer.release()
        self.target.release()
        if self._owns_ctx:
            self.ctx.release()

    def __enter__(self) -> OffscreenRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def save_png(path: str | Path, image: np.ndarray) -> Path:
    """Write an (H, W, 3) or (H, W, 4) uint8 image as PNG, creating the folder; returns the path."""
    path = Path(path)
    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] not in (3, 4):
        raise ParameterError(
            f"save_png needs an (H, W, 3|4) uint8 image, got {array.shape} {array.dtype}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(array).save(path, optimize=True)
    except OSError as exc:
        raise ExportError(f"could not write {path}: {exc}") from exc
    return path


def weights_for(head: Head, named: dict[str, float] | None = None) -> np.ndarray:
    """A (J,) weight vector of ``head`` from ``{blendshape name: weight}``; unknown names raise."""
    w = np.zeros(head.n_blendshapes, dtype=np.float32)
    index = {name: i for i, name in enumerate(head.blendshape_names)}
    for name, value in (named or {}).items():
        if name not in index:
            raise ParameterError(f"head {head.name!r} has no blendshape {name!r}; it has "
                                 f"{', '.join(head.blendshape_names[:8])}, ...")
        w[index[name]] = value
    return w


def render_still(head: Head, weights: np.ndarray | dict[str, float] | None = None, *,
                 path: str | Path | None = None, view: str = "front",
                 config: RenderConfig | None = None, label: str | None = None,
                 ctx: moderngl.Context | None = None) -> np.ndarray:
    """One picture of ``head``: the quickest way to look at a head or a pose.

    Parameters
    ----------
    head : Head
    weights : np.ndarray [shape=(J,)] or {name: weight} or None (neutral)
    path : where to save a PNG, or None
    view : ``front``, ``three_quarter`` or ``profile``
    config : RenderConfig (size, samples); default 800x600, 4x MSAA
    label : text drawn at the top, or None
    ctx : an existing context to reuse (making one is the slow part of a still); a headless
        one if None

    Returns
    -------
    np.ndarray [shape=(H, W, 3), uint8]
    """
    w = weights_for(head, weights) if isinstance(weights, dict) or weights is None else weights
    with OffscreenRenderer(head, config, ctx=ctx) as renderer:
        renderer.camera.set_preset(view)
        image = renderer.render([w], [label] if label else None)
    if path is not None:
        save_png(path, image)
    return image
