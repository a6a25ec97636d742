"""Exporters: the JSON weight track, binary FBX, glTF (GLB) and the Live Link Face CSV.

:func:`write_exports` is the one entry point the CLI, the GUI and the tests share. It resamples
the track to the chosen frame rate, puts it on the head's channels (so a track made for one
head exports onto another), applies a user's name map, and writes each requested file
atomically.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from dataclasses import replace
from pathlib import Path

from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError
from lipsync_studio.io.atomic import all_or_nothing
from lipsync_studio.io.export.csv_arkit import read_csv, write_csv
from lipsync_studio.io.export.fbx import write_fbx
from lipsync_studio.io.export.geometry import merged_deltas
from lipsync_studio.io.export.gltf import write_glb
from lipsync_studio.io.export.json_track import read_track, validate_track, write_track
from lipsync_studio.io.export.name_map import (
    ARKIT_52,
    NameMap,
    apply_name_map,
    read_name_map,
    retarget,
    to_arkit,
)
from lipsync_studio.io.export.resample import check_fps, resample_track

logger = logging.getLogger(__name__)

EXPORT_SUFFIX: dict[str, str] = {"json": ".json", "fbx": ".fbx", "gltf": ".glb", "csv": ".csv"}
"""Each export format's key (the keyword of ``write_exports``) and its file suffix, in order."""
EXPORT_FORMATS: tuple[str, ...] = tuple(EXPORT_SUFFIX)

__all__ = [
    "ARKIT_52",
    "EXPORT_FORMATS",
    "EXPORT_SUFFIX",
    "NameMap",
    "check_export_formats",
    "export_paths",
    "prepare_exports",
    "read_csv",
    "read_name_map",
    "read_track",
    "resample_track",
    "retarget",
    "to_arkit",
    "write_csv",
    "write_export_paths",
    "write_exports",
    "write_fbx",
    "write_glb",
    "write_track",
]


def check_export_formats(formats: Iterable[str]) -> None:
    """Raise ExportError naming any format that is not one of ``EXPORT_FORMATS``."""
    unknown = sorted(set(formats) - set(EXPORT_SUFFIX))
    if unknown:
        raise ExportError(
            f"unknown export format(s): {', '.join(unknown)}; choose from {', '.join(EXPORT_FORMATS)}"
        )


def export_paths(stem: str | Path, formats: Iterable[str]) -> dict[str, Path]:
    """The file of each format beside ``stem``: ``<stem>.json``, ``<stem>.glb`` for gltf ...

    Raises
    ------
    ExportError
        for a format that is not one of ``EXPORT_FORMATS``.
    """
    chosen = list(formats)
    check_export_formats(chosen)
    base = Path(stem)
    return {f: base.with_name(base.name + EXPORT_SUFFIX[f]) for f in chosen}


def prepare_exports(
    track: WeightTrack,
    head: Head | None,
    *,
    name_map: NameMap | str | Path | None = None,
    fps: float | None = None,
) -> tuple[WeightTrack, Head | None]:
    """The track and head as they will be written.

    1. Resample to ``fps`` (one of config.EXPORT_FPS) by linear interpolation over time.
    2. With a head: retarget the track onto the head's blendshapes (exact names, then through
       ARKit names; see name_map.retarget), and record the head in ``track.head``.
    3. With a name map: rename and merge the channels onto the map's targets; the head's
       blendshapes are merged the same way (a merged channel's delta is the sum of its
       sources'), so FBX and glTF carry geometry under the new names.

    Returns
    -------
    (track, head) : the head is None if none was given
    """
    validate_track(track)
    if fps is not None:
        track = resample_track(track, check_fps(fps))
    if head is not None:
        track = retarget(track, head.blendshape_names)
        if track.head.get("name") != head.name:
            track = replace(
                track,
                head={
                    "name": head.name,
                    "source": head.source,
                    "retargeted_from": dict(track.head),
                },
            )
    if name_map is not None:
        nm = name_map if isinstance(name_map, NameMap) else read_name_map(name_map)
        track = apply_name_map(track, nm)
        if head is not None:
            head = replace(
                head, blendshape_names=nm.targets, deltas=merged_deltas(head, nm.channels)
            )
    return track, head


def write_exports(
    track: WeightTrack,
    head: Head | None,
    *,
    json: str | Path | None = None,
    fbx: str | Path | None = None,
    gltf: str | Path | None = None,
    csv: str | Path | None = None,
    name_map: NameMap | str | Path | None = None,
    fps: float | None = None,
) -> list[Path]:
    """Write any subset of the four formats; return the paths written, in that order.

    Parameters
    ----------
    track : WeightTrack, weights (T, J) in [0, 1]
    head : the head FBX and glTF carry; required for those two, unused by JSON and CSV
        except to put the track on its channels
    json, fbx, gltf, csv : destination paths, or None to skip a format
    name_map : a NameMap or the path of a ``--name-map`` JSON file
    fps : output frame rate (24, 25, 30, 50, 60 or 100); None keeps the track's

    Raises
    ------
    ExportError
        for an invalid track, a missing head for FBX/glTF, a bad name map, or a failed write
        (the files are written as one unit: if one fails, none is written and every
        destination keeps what it held).
    ParameterError
        for an fps that is not an export rate.
    """
    if head is None and (fbx is not None or gltf is not None):
        raise ExportError("FBX and glTF export carry a head mesh: give a head (--head)")
    out_track, out_head = prepare_exports(track, head, name_map=name_map, fps=fps)
    written: list[Path] = []
    # One run's exports belong together: a full disk on the third must not leave the first two
    # looking like a finished run, nor replace an earlier run's complete set with half of one.
    with all_or_nothing():
        if json is not None:
            written.append(write_track(out_track, json))
        if fbx is not None and out_head is not None:
            written.append(write_fbx(out_track, out_head, fbx))
        if gltf is not None and out_head is not None:
            written.append(write_glb(out_track, out_head, gltf))
        if csv is not None:
            written.append(write_csv(out_track, csv))
    return written


def write_export_paths(
    track: WeightTrack,
    head: Head | None,
    paths: Mapping[str, str | Path | None],
    *,
    name_map: NameMap | str | Path | None = None,
    fps: float | None = None,
) -> list[Path]:
    """``write_exports`` with the destinations as a mapping format -> path (None skips one).

    Raises
    ------
    ExportError
        for a key that is not one of ``EXPORT_FORMATS``, before anything is written; else as
        ``write_exports``.
    """
    check_export_formats(paths)
    return write_exports(
        track,
        head,
        json=paths.get("json"),
        fbx=paths.get("fbx"),
        gltf=paths.get("gltf"),
        csv=paths.get("csv"),
        name_map=name_map,
        fps=fps,
    )
