"""Weight tracks to pictures: PNG stills of chosen frames and H.264 video with the audio muxed in.

Video goes through the ffmpeg binary that the imageio-ffmpeg wheel bundles, so no system
ffmpeg is needed.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from lipsync_studio.config import RenderConfig
from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError, ParameterError
from lipsync_studio.render.offscreen import OffscreenRenderer, save_png

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


def _track_weights(head: Head, track: WeightTrack) -> np.ndarray:
    """Track weights in the head's blendshape order, matched by name, (T, J); missing stay 0."""
    index = {name: i for i, name in enumerate(track.names)}
    missing = [n for n in head.blendshape_names if n not in index]
    if len(missing) == head.n_blendshapes:
        raise ParameterError(f"the weight track shares no blendshape name with head {head.name!r} "
                             f"(track has {', '.join(track.names[:5])}, ...); pass the head it was "
                             "converted for with --head")
    if missing:
        log.info("track lacks %d of head %s's blendshapes; they stay at 0", len(missing), head.name)
    out = np.zeros((track.n_frames, head.n_blendshapes), dtype=np.float32)
    for j, name in enumerate(head.blendshape_names):
        if name in index:
            out[:, j] = track.weights[:, index[name]]
    return out


def _check_tracks(tracks: Sequence[WeightTrack], labels: Sequence[str] | None) -> float:
    if not tracks:
        raise ParameterError("need at least one weight track to render")
    if labels is not None and len(labels) != len(tracks):
        raise ParameterError(f"got {len(labels)} labels for {len(tracks)} tracks")
    fps = tracks[0].fps
    for t in tracks[1:]:
        if abs(t.fps - fps) > 1e-6:
            raise ParameterError(
                f"tracks side by side must share one frame rate, got {fps} and {t.fps}")
    return float(fps)


def track_frames(head: Head, tracks: Sequence[WeightTrack], *, labels: Sequence[str] | None = None,
                 config: RenderConfig | None = None, view: str = "front",
                 frames: Sequence[int] | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Yield (frame index, image (H, W, 3) uint8) for the tracks drawn side by side.

    Tracks of unequal length (a frame or two apart, from rounding) hold their last frame.
    ``frames`` picks indices; every frame of the longest track if None.
    """
    _check_tracks(tracks, labels)
    weights = [_track_weights(head, t) for t in tracks]
    total = max(w.shape[0] for w in weights)
    wanted = list(range(total)) if frames is None else list(frames)
    bad = [f for f in wanted if not 0 <= f < total]
    if bad:
        raise ParameterError(f"frame indices {bad} are outside the track's 0..{total - 1}")
    with OffscreenRenderer(head, config, heads=len(tracks)) as renderer:
        renderer.camera.set_preset(view)
        for f in wanted:
            per_head = [w[min(f, w.shape[0] - 1)] for w in weights]
            yield f, renderer.render(per_head, labels)


def write_stills(head: Head, tracks: Sequence[WeightTrack], out_dir: str | Path,
                 frames: Sequence[int], *, labels: Sequence[str] | None = None,
                 config: RenderConfig | None = None, view: str = "front",
                 progress: Progress | None = None) -> list[Path]:
    """PNG stills ``frame_00080.png`` of ``frames`` into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    paths = []
    for k, (f, image) in enumerate(track_frames(head, tracks, labels=labels, config=config,
                                                view=view, frames=frames)):
        paths.append(save_png(out / f"frame_{f:05d}.png", image))
        if progress is not None:
            progress(k + 1, len(frames))
    return paths


def write_video(head: Head, tracks: Sequence[WeightTrack], path: str | Path, *,
                audio: str | Path | None = None, labels: Sequence[str] | None = None,
                config: RenderConfig | None = None, view: str = "front", quality: float = 7.0,
                progress: Progress | None = None) -> Path:
    """An H.264 MP4 of the tracks side by side at the tracks' frame rate, with ``audio`` muxed in.

    Parameters
    ----------
    head : Head
    tracks : one WeightTrack per head, same fps
    path : output .mp4
    audio : audio file to mux (AAC), or None for a silent video
    labels : one per track, drawn above each head
    config : RenderConfig; width and height must be even (H.264 4:2:0)
    quality : imageio-ffmpeg quality 0..10
    progress : called as progress(done, total)
    """
    import imageio_ffmpeg

    fps = _check_tracks(tracks, labels)
    cfg = config or RenderConfig()
    if cfg.width % 2 or cfg.height % 2:
        even = f"{cfg.width // 2 * 2}x{cfg.height // 2 * 2}"
        raise ParameterError(f"video size must be even in both directions for H.264, got "
                             f"{cfg.width}x{cfg.height}; try {even}")
    out = Path(path)
    if audio is not None and not Path(audio).is_file():
        raise ExportError(f"audio file {audio} not found; cannot mux it into {out}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExportError(f"cannot create the folder for {out}: {exc}") from exc
    total = max(t.n_frames for t in tracks)
    writer = imageio_ffmpeg.write_frames(
        str(out), (cfg.width, cfg.height), fps=fps, codec="libx264", quality=quality,
        macro_block_size=1, ffmpeg_log_level="error",
        audio_path=None if audio is None else str(audio),
        audio_codec=None if audio is None else "aac",
        # Stop at the shorter of picture and sound; the track covers the audio to within a frame.
        output_params=["-shortest", "-movflags", "+faststart"],
    )
    try:
        writer.send(None)
        for f, image in track_frames(head, tracks, labels=labels, config=cfg, view=view):
            writer.send(image)
            if progress is not None:
                progress(f + 1, total)
    except (OSError, RuntimeError, BrokenPipeError) as exc:
        raise ExportError(f"ffmpeg failed while writing {out}: {exc}") from exc
    finally:
        try:
            writer.close()
        except (OSError, RuntimeError) as exc:
            raise ExportError(f"ffmpeg failed to finish {out}: {exc}") from exc
    return out
