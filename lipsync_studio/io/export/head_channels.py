"""The check FBX and glTF share: a track written with a head mesh must drive that head's shapes."""

from __future__ import annotations

from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError


def check_head_channels(track: WeightTrack, head: Head, *, format_name: str) -> None:
    """Raise ExportError unless ``track.names`` are ``head.blendshape_names`` and it has frames.

    Parameters
    ----------
    track : WeightTrack, weights [shape=(T, J)]
    head : Head with J blendshapes
    format_name : the format written ("FBX", "glTF"), to start the message with
    """
    if tuple(track.names) != tuple(head.blendshape_names):
        raise ExportError(
            f"{format_name} export: the track's {len(track.names)} channels are not the blendshapes "
            f"of head {head.name!r}; retarget the track onto the head first"
        )
    if track.n_frames == 0:
        raise ExportError(f"{format_name} export: the track has no frames")
