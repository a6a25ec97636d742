"""The drawn region is worked out when asked, for the frame as it was drawn."""

from __future__ import annotations

import numpy as np

from lipsync_studio.config import RenderConfig
from lipsync_studio.data.heads import load_head
from lipsync_studio.render import OffscreenRenderer, weights_for


def test_drawn_region_is_the_drawn_frames_after_the_camera_and_weights_move() -> None:
    head = load_head(None)
    config = RenderConfig(width=320, height=240, samples=0)
    opened = weights_for(head, {"jawOpen": 1.0})
    with OffscreenRenderer(head, config, edge_filter=False) as r:
        r.camera.set_preset("profile")
        profile = r.render([opened])
        region = r.renderer.drawn_region
        # Turning the camera and changing the weights without drawing leave the frame, and so
        # its region, as they were.
        r.camera.set_preset("front")
        r.renderer.set_weights(0, np.zeros(head.n_blendshapes, np.float32))
        assert r.renderer.drawn_region == region
        front = r.render([np.zeros(head.n_blendshapes, np.float32)])
        assert r.renderer.drawn_region != region
        r.renderer.mesh.ranges = []  # background only
        background = r.render()
    x, y, width, _ = region
    covered = np.abs(profile.astype(int) - background.astype(int)).max(axis=2) > 0
    cols = np.nonzero(covered)[1]
    assert cols.min() >= x and cols.max() < x + width
    # the front view is wider than the profile here, so the old region would not have held it
    front_cols = np.nonzero(np.abs(front.astype(int) - background.astype(int)).max(axis=2) > 0)[1]
    assert front_cols.min() < x or front_cols.max() >= x + width
