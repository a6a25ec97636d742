"""moderngl head renderer that draws into any framebuffer it is handed; no widgets, no Qt."""

from lipsync_studio.render.camera import PRESETS, OrbitCamera
from lipsync_studio.render.context import OffscreenTarget, create_offscreen_context
from lipsync_studio.render.offscreen import OffscreenRenderer, render_still, save_png, weights_for
from lipsync_studio.render.renderer import HeadRenderer

__all__ = [
    "PRESETS",
    "HeadRenderer",
    "OffscreenRenderer",
    "OffscreenTarget",
    "OrbitCamera",
    "create_offscreen_context",
    "render_still",
    "save_png",
    "weights_for",
]
