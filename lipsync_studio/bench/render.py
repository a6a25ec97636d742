"""Render throughput, off-screen, with the per-frame weight update included.

Each frame gets a different weight vector (a smooth random walk over the mouth-heavy shapes a
speech track moves), so the blend and normal recomputation are timed, and every frame is read
back (or finished with ``glFinish``) so the GPU work is real, not queued.
"""

from __future__ import annotations

import os
import time

import numpy as np

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.render.offscreen import OffscreenRenderer


def varying_weights(head: Head, frames: int, *, active: int = 12, seed: int = 0) -> np.ndarray:
    """(frames, J) float32 weights in [0, 1]: ``active`` shapes on a smooth random walk, the rest 0.

    Mouth shapes are preferred when the names say which they are, as in a speech track.
    """
    rng = np.random.default_rng(seed)
    names = head.blendshape_names
    mouthy = [i for i, n in enumerate(names) if n.lower().startswith(("jaw", "mouth"))]
    pool = mouthy if len(mouthy) >= active else list(range(len(names)))
    chosen = rng.choice(pool, size=min(active, len(pool)), replace=False)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=chosen.size)
    rate = rng.uniform(0.5, 3.0, size=chosen.size)
    t = np.arange(frames)[:, None] / 30.0
    w = np.zeros((frames, len(names)), dtype=np.float32)
    w[:, chosen] = 0.5 + 0.5 * np.sin(2.0 * np.pi * rate * t + phase)
    return w


def render_bench(
    head: Head,
    *,
    size: tuple[int, int] = (800, 600),
    frames: int = 120,
    heads: int = 1,
    blend: str = "cpu",
    samples: int = 0,
    edge_filter: bool = True,
    read_back: bool = True,
    warmup: int = 5,
) -> dict[str, float | int | str]:
    """Frames per second of off-screen rendering of ``head``.

    Parameters
    ----------
    head : Head
    size : (width, height)
    frames : timed frames, each with new weights
    heads : copies side by side (3 for a compare video)
    blend : ``"cpu"`` or ``"gpu"``
    samples : MSAA samples; 0 (the default) draws one sample per pixel...
    edge_filter : ...and smooths edges with the FXAA-style pass (render/edge_filter.py)
    read_back : read every frame into numpy (as the video writer does, edge filter included);
        else ``glFinish`` only

    Returns
    -------
    dict with ``render_fps``, ``ms_per_frame``, ``median_ms_per_frame`` and
    ``render_fps_median`` (from the median frame: on a shared machine a few frames that lose
    the CPU to another process move the mean, not the median), ``cpu_ms_per_frame`` (CPU time
    of all this process's threads, llvmpipe's included), ``update_ms`` (CPU blend + normals + upload),
    ``n_vertices``, ``n_triangles``, ``renderer`` (GL_RENDERER), ``load_average`` (1-minute, to
    judge figures from a shared machine), and the settings used.
    """
    config = RenderConfig(width=size[0], height=size[1], samples=samples)
    weights = varying_weights(head, frames + warmup)
    with OffscreenRenderer(head, config, heads=heads, blend=blend, edge_filter=edge_filter) as r:

        def frame(i: int) -> None:
            r.draw([weights[(i + k * 7) % weights.shape[0]] for k in range(heads)])
            if read_back:
                r.read()
            else:
                r.ctx.finish()

        for i in range(warmup):
            frame(i)
        start, cpu_start = time.perf_counter(), time.process_time()
        stamps = [start]
        for i in range(warmup, warmup + frames):
            frame(i)
            stamps.append(time.perf_counter())
        elapsed = stamps[-1] - start
        frame_ms = 1000.0 * float(np.median(np.diff(stamps)))
        # llvmpipe's raster threads run in this process, so this is the whole frame's CPU cost.
        cpu_elapsed = time.process_time() - cpu_start
        update_start = time.perf_counter()
        for i in range(frames):
            for k in range(heads):
                r.renderer.set_weights(k, weights[(i + k * 3 + 1) % weights.shape[0]])
        r.ctx.finish()
        update_elapsed = time.perf_counter() - update_start
        gl_renderer = str(r.ctx.info.get("GL_RENDERER", "?"))
        filtered = r.target.edge_filter is not None
    return {
        "render_fps": frames / elapsed,
        "ms_per_frame": 1000.0 * elapsed / frames,
        "median_ms_per_frame": frame_ms,
        "render_fps_median": 1000.0 / frame_ms,
        "cpu_ms_per_frame": 1000.0 * cpu_elapsed / frames,
        "update_ms": 1000.0 * update_elapsed / frames,
        "frames": frames,
        "width": size[0],
        "height": size[1],
        "heads": heads,
        "samples": samples,
        "edge_filter": int(filtered),
        "blend": blend,
        "read_back": int(read_back),
        "n_vertices": head.n_vertices,
        "n_triangles": int(head.triangles.shape[0]),
        "renderer": gl_renderer,
        "load_average": os.getloadavg()[0],
    }
