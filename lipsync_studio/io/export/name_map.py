"""Channel names: the ARKit 52 list, the ``_L``/``_R`` head style, and retargeting by name map.

Heads name their blendshapes in two styles. ARKit (and the Live Link Face CSV) says
``mouthSmileLeft`` and has one ``browInnerUp`` and one ``cheekPuff``; ICT-FaceKit and the
default head say ``mouthSmile_L`` and ICT splits ``browInnerUp_L``/``_R`` and
``cheekPuff_L``/``_R``.
:func:`arkit_name` maps any of these spellings to its ARKit name, and :func:`retarget` moves a
weight track from one set of names to another through that common ARKit vocabulary: several
channels landing on one ARKit name are merged by their mean, and one ARKit value fans out to
every head channel that maps onto it.

A user's own rig is reached with a name map (``--name-map MAP.json``): a JSON object whose keys
are the rig's channel names and whose values name the track channel, or the list of track
channels (merged by mean), that drive it::

    {"JawDrop": "jawOpen", "BrowsUp": ["browInnerUp_L", "browInnerUp_R"]}

An optional wrapper ``{"format": "lipsync-studio.name-map", "version": 1, "channels": {...}}``
is accepted too. Source names are matched exactly first, then through their ARKit names.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from lipsync_studio.core.track import WeightTrack
from lipsync_studio.errors import ExportError

logger = logging.getLogger(__name__)

ARKIT_52: tuple[str, ...] = (
    "eyeBlinkLeft",
    "eyeLookDownLeft",
    "eyeLookInLeft",
    "eyeLookOutLeft",
    "eyeLookUpLeft",
    "eyeSquintLeft",
    "eyeWideLeft",
    "eyeBlinkRight",
    "eyeLookDownRight",
    "eyeLookInRight",
    "eyeLookOutRight",
    "eyeLookUpRight",
    "eyeSquintRight",
    "eyeWideRight",
    "jawForward",
    "jawRight",
    "jawLeft",
    "jawOpen",
    "mouthClose",
    "mouthFunnel",
    "mouthPucker",
    "mouthRight",
    "mouthLeft",
    "mouthSmileLeft",
    "mouthSmileRight",
    "mouthFrownLeft",
    "mouthFrownRight",
    "mouthDimpleLeft",
    "mouthDimpleRight",
    "mouthStretchLeft",
    "mouthStretchRight",
    "mouthRollLower",
    "mouthRollUpper",
    "mouthShrugLower",
    "mouthShrugUpper",
    "mouthPressLeft",
    "mouthPressRight",
    "mouthLowerDownLeft",
    "mouthLowerDownRight",
    "mouthUpperUpLeft",
    "mouthUpperUpRight",
    "browDownLeft",
    "browDownRight",
    "browInnerUp",
    "browOuterUpLeft",
    "browOuterUpRight",
    "cheekPuff",
    "cheekSquintLeft",
    "cheekSquintRight",
    "noseSneerLeft",
    "noseSneerRight",
    "tongueOut",
)
"""The 52 ARKit blendshape names in the column order of Live Link Face's CSV export
(which lists jawRight before jawLeft and mouthRight before mouthLeft)."""

_ARKIT_BY_FOLDED = {n.lower(): n for n in ARKIT_52}
_SIDE_SUFFIXES = (("_l", "Left"), ("_r", "Right"), (".l", "Left"), (".r", "Right"))


def arkit_name(name: str) -> str | None:
    """The ARKit 52 name a channel called ``name`` stands for, or None.

    Case is ignored (Live Link Face writes ``EyeBlinkLeft``). ``_L``/``_R`` become
    ``Left``/``Right``; a sided name whose ARKit shape has no side (``browInnerUp_L``,
    ``cheekPuff_R``) maps to the single ARKit shape.
    """
    folded = name.strip().lower()
    if folded in _ARKIT_BY_FOLDED:
        return _ARKIT_BY_FOLDED[folded]
    for suffix, side in _SIDE_SUFFIXES:
        if folded.endswith(suffix):
            base = folded[: -len(suffix)]
            sided = (base + side).lower()
            if sided in _ARKIT_BY_FOLDED:
                return _ARKIT_BY_FOLDED[sided]
            if base in _ARKIT_BY_FOLDED:
                return _ARKIT_BY_FOLDED[base]
    return None


@dataclass(frozen=True)
class NameMap:
    """Target channel name -> the source channel names whose mean drives it.

    Attributes
    ----------
    channels : tuple[tuple[str, tuple[str, ...]], ...], in target order
    source : str, the file it was read from (for messages)
    """

    channels: tuple[tuple[str, tuple[str, ...]], ...]
    source: str = ""

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(t for t, _ in self.channels)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, str | Sequence[str]], source: str = "") -> NameMap:
        """Build from ``{target: source | [sources]}``; raise ExportError on a malformed entry."""
        where = source or "name map"
        channels: list[tuple[str, tuple[str, ...]]] = []
        for target, value in mapping.items():
            if not isinstance(target, str) or not target.strip():
                raise ExportError(
                    f"{where}: channel names must be non-empty strings, got {target!r}"
                )
            sources = (value,) if isinstance(value, str) else value
            if (
                not isinstance(sources, Sequence)
                or len(sources) == 0
                or not all(isinstance(s, str) and s.strip() for s in sources)
            ):
                raise ExportError(
                    f"{where}: {target!r} must map to a channel name or a non-empty list of names, "
                    f"got {value!r}"
                )
            channels.append((target, tuple(sources)))
        if not channels:
            raise ExportError(f"{where}: the name map is empty; give at least one target channel")
        return cls(channels=tuple(channels), source=source)


def read_name_map(path: str | Path) -> NameMap:
    """Read a ``--name-map`` JSON file (see the module docstring for the layout)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise ExportError(f"name map {p} does not exist; check the --name-map path") from e
    except (OSError, UnicodeDecodeError) as e:
        raise ExportError(f"cannot read name map {p}: {e}") from e
    except json.JSONDecodeError as e:
        raise ExportError(f"name map {p} is not valid JSON (line {e.lineno}: {e.msg})") from e
    if isinstance(doc, dict) and "channels" in doc and isinstance(doc["channels"], dict):
        doc = doc["channels"]
    if not isinstance(doc, dict):
        raise ExportError(f"name map {p} must be a JSON object of target -> source channel names")
    return NameMap.from_mapping(doc, source=str(p))


def _resolve(source: str, names: Sequence[str], weights: np.ndarray) -> np.ndarray | None:
    """Column (T,) of ``weights`` for ``source``: exact name, else the mean over its ARKit name."""
    if source in names:
        return weights[:, list(names).index(source)]
    target_arkit = arkit_name(source)
    if target_arkit is None:
        return None
    cols = [i for i, n in enumerate(names) if arkit_name(n) == target_arkit]
    if not cols:
        return None
    return weights[:, cols].mean(axis=1)


def retarget_weights(
    names: Sequence[str], weights: np.ndarray, targets: Sequence[str | Sequence[str]]
) -> tuple[np.ndarray, list[int]]:
    """Weights for ``targets`` from channels ``names``.

    Parameters
    ----------
    names : sequence of str [len J], the source channels
    weights : np.ndarray [shape=(T, J)]
    targets : sequence [len K] of a source name, or of a list of source names merged by mean

    Returns
    -------
    out : np.ndarray [shape=(T, K), float64], 0 for a target no source reaches
    missing : list of int, indices of targets no source reached
    """
    w = np.asarray(weights, dtype=np.float64)
    out = np.zeros((w.shape[0], len(targets)), dtype=np.float64)
    missing: list[int] = []
    for k, target in enumerate(targets):
        sources = (target,) if isinstance(target, str) else tuple(target)
        cols = [c for c in (_resolve(s, names, w) for s in sources) if c is not None]
        if cols:
            out[:, k] = np.mean(cols, axis=0)
        else:
            missing.append(k)
    return out, missing


def retarget(track: WeightTrack, target_names: Sequence[str]) -> WeightTrack:
    """The track on channels ``target_names`` (a head's blendshapes, or ARKit 52).

    Channels are matched by exact name, then through their ARKit names (see
    :func:`arkit_name`); a target nothing matches is 0 and is logged.
    """
    targets = tuple(target_names)
    if targets == track.names:
        return track
    out, missing = retarget_weights(track.names, track.weights, targets)
    if targets and len(missing) == len(targets):
        raise ExportError(
            f"none of the track's channels ({', '.join(track.names[:5])}) match the head's "
            f"blendshapes ({', '.join(targets[:5])}, ...); give --name-map MAP.json to map them"
        )
    if missing:
        logger.info(
            "retarget: %d of %d channels have no source in the track and stay at 0: %s",
            len(missing),
            len(targets),
            ", ".join(targets[i] for i in missing[:8]),
        )
    return replace(track, names=targets, weights=out)


def apply_name_map(track: WeightTrack, name_map: NameMap) -> WeightTrack:
    """The track renamed and merged onto ``name_map``'s targets; raise if nothing matches."""
    out, missing = retarget_weights(track.names, track.weights, [s for _, s in name_map.channels])
    if len(missing) == len(name_map.channels):
        raise ExportError(
            f"{name_map.source or 'name map'}: none of its source channels is in the track "
            f"(track channels: {', '.join(track.names[:6])}, ...); check the names"
        )
    for k in missing:
        target, sources = name_map.channels[k]
        logger.warning(
            "%s: %s <- %s: no such channel in the track; written as 0",
            name_map.source or "name map",
            target,
            ", ".join(sources),
        )
    return replace(track, names=name_map.targets, weights=out)


def to_arkit(track: WeightTrack) -> np.ndarray:
    """The track as ARKit 52 weights, (T, 52) float64 in :data:`ARKIT_52` order; absent ones 0."""
    out, _ = retarget_weights(track.names, track.weights, ARKIT_52)
    return out
