"""Binary FBX 7.4 writer: the head mesh, its blendshapes, and the weight track as animation.

FBX has no public specification; the layout here follows what the readers our users have
(Autodesk's SDK in Maya, Unity and Unreal; Blender's io_scene_fbx; assimp) write and accept.

- ``records``: bytes only: property encoding, node records, the file header and footer;
- ``scene``: the head and track as FBX objects (geometry, materials, blend shapes,
  animation) over a small ``Scene`` that hands out ids and keeps the connections.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

from lipsync_studio.core.head import Head
from lipsync_studio.core.track import WeightTrack
from lipsync_studio.io.atomic import atomic_write_bytes
from lipsync_studio.io.export.fbx.records import FBX_VERSION
from lipsync_studio.io.export.fbx.scene import KTIME_PER_SECOND, encode_fbx, ktimes, time_mode

__all__ = ["FBX_VERSION", "KTIME_PER_SECOND", "encode_fbx", "ktimes", "time_mode", "write_fbx"]


def write_fbx(
    track: WeightTrack, head: Head, path: str | Path, *, creation_time: dt.datetime | None = None
) -> Path:
    """Write ``head`` animated by ``track`` as binary FBX 7.4, atomically (see ``encode_fbx``)."""
    return atomic_write_bytes(path, encode_fbx(track, head, creation_time=creation_time))
