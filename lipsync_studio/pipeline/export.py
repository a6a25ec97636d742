"""The export job the GUI and ``lipsync convert`` share: a clip's track written in chosen formats.

At the track's own rate the track is written as it is. At another rate the clip is converted and
solved again at that rate, so the files equal ``lipsync convert --fps`` with the same settings:
interpolating 100 fps weights would smooth them differently from the solver at the new rate.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

from lipsync_studio.config import ConvertConfig
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError
from lipsync_studio.io.audio import Audio
from lipsync_studio.io.export import NameMap, check_export_formats, write_export_paths
from lipsync_studio.io.export.resample import check_fps
from lipsync_studio.pipeline.pipeline import Pipeline


def export_clip(
    pipeline: Pipeline,
    track: WeightTrack,
    audio: Audio | None,
    paths: Mapping[str, str | Path | None],
    *,
    fps: float | None = None,
    config: ConvertConfig | None = None,
    name_map: NameMap | str | Path | None = None,
) -> list[Path]:
    """Write ``track`` in the formats whose keys are in ``paths``; return the paths written.

    Parameters
    ----------
    pipeline : Pipeline, whose head FBX and glTF carry
    track : WeightTrack, the clip converted by ``pipeline`` (weights [shape=(T, J)])
    audio : Audio of the clip, needed only when ``fps`` differs from ``track.fps``
    paths : format ("json", "fbx", "gltf", "csv") -> destination; None skips a format
    fps : output rate, one of config.EXPORT_FPS; None keeps the track's
    config : L, solver and rest gate for converting at ``fps`` (default ``ConvertConfig()``);
        the method is always the track's (``track.params["method"]``)
    name_map : a NameMap or the path of a ``--name-map`` JSON file

    Raises
    ------
    ExportError
        for an unknown format or, at another rate, no audio, before anything is written; for a
        failed write (then none of the files is written).
    ParameterError
        for an fps that is not an export rate.
    """
    check_export_formats(paths)
    rate = check_fps(fps) if fps is not None else track.fps
    out = track
    if not math.isclose(rate, track.fps):
        if audio is None:
            raise ExportError(
                f"exporting at {rate:g} fps converts the clip again, and its audio was not given"
            )
        at_rate = replace(config or ConvertConfig(), fps=rate)
        if "method" in track.params:
            at_rate = replace(at_rate, method=track.params["method"])
        out = pipeline.track(pipeline.convert_audio(audio, at_rate), audio, at_rate)
    return write_export_paths(out, pipeline.head, paths, name_map=name_map)
