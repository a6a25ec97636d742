"""Keying shape keys: one linear key a frame on each matched shape key's F-curve, replacing
the keys of earlier bakes over their frames (the Key datablock lists their ranges in
``lipsync_bakes``) and keeping every other key as it was."""

from __future__ import annotations

import array
import json
from collections.abc import Sequence
from typing import Any

import bpy

from . import channels, command

BAKES_PROPERTY = "lipsync_bakes"
"""The Key datablock's custom property listing earlier bakes: JSON [{start, end, keys}]."""


class KeyingError(RuntimeError):
    """A shape key cannot be keyed, in one line."""


def _channelbag_fcurves(key: Any) -> Any | None:
    """The F-curves animating ``key`` (a Key datablock), or None when it has no action."""
    animation = key.animation_data
    if animation is None or animation.action is None:
        return None
    from bpy_extras import anim_utils

    slot = getattr(animation, "action_slot", None)
    channelbag = getattr(anim_utils, "action_get_channelbag_for_slot", None)
    if slot is not None and channelbag is not None:  # Blender 4.4 and later: layered actions
        bag = channelbag(animation.action, slot)
        return bag.fcurves if bag is not None else None
    return animation.action.fcurves


def _fcurve(key: Any, key_block: Any) -> Any | None:
    curves = _channelbag_fcurves(key)
    return curves.find(key_block.path_from_id("value")) if curves is not None else None


def _ensure_fcurve(key: Any, key_block: Any, frame: int) -> Any:
    curve = _fcurve(key, key_block)
    if curve is None:
        # Keying once lets Blender make the action, its slot and the F-curve, in any version.
        key_block.keyframe_insert("value", frame=frame)
        curve = _fcurve(key, key_block)
    if curve is None:
        raise KeyingError(f"cannot key '{key_block.name}' (is the shape keys' action linked from a library?)")
    return curve


_POINT_FIELDS = (
    ("co", 2, "f"),
    ("handle_left", 2, "f"),
    ("handle_right", 2, "f"),
    ("interpolation", 1, "i"),
    ("handle_left_type", 1, "i"),
    ("handle_right_type", 1, "i"),
    ("easing", 1, "i"),
    ("type", 1, "i"),
    ("back", 1, "f"),
    ("amplitude", 1, "f"),
    ("period", 1, "f"),
)
_LINEAR = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items["LINEAR"].value


def _read_points(points: Any) -> dict[str, array.array]:
    out = {}
    for name, width, code in _POINT_FIELDS:
        values = array.array(code, bytes(array.array(code).itemsize * width * len(points)))
        points.foreach_get(name, values)
        out[name] = values
    return out


def replace_keys(
    curve: Any, ranges: Sequence[tuple[int, int]], frames: Sequence[int], values: Sequence[float]
) -> None:
    """Remove the F-curve's keys within ``ranges`` (inclusive) and add linear keys at ``frames``.

    The keys outside the ranges keep every property (interpolation, handles, easing, type).
    """
    points = curve.keyframe_points
    old = _read_points(points)
    kept = [
        i
        for i in range(len(points))
        if not any(lo - 0.5 <= old["co"][2 * i] <= hi + 0.5 for lo, hi in ranges)
    ]
    points.clear()
    points.add(len(kept) + len(frames))
    if not kept:  # a first bake, or one over every key: only the new keys' own fields to write
        co = array.array("f", [x for pair in zip(frames, values, strict=True) for x in pair])
        for name in ("co", "handle_left", "handle_right"):
            points.foreach_set(name, co)
        points.foreach_set("interpolation", array.array("i", [_LINEAR]) * len(frames))
        curve.update()
        return
    fresh = _read_points(points)  # a new key's defaults, from the user's preferences
    order = sorted(
        [(old["co"][2 * i], 0, i) for i in kept] + [(float(f), 1, k) for k, f in enumerate(frames)]
    )
    for name, width, _ in _POINT_FIELDS:
        target = fresh[name]
        for at, (_, is_new, index) in enumerate(order):
            if is_new:
                if name in ("co", "handle_left", "handle_right"):
                    target[2 * at] = float(frames[index])
                    target[2 * at + 1] = values[index]
                elif name == "interpolation":
                    target[at] = _LINEAR
            else:
                target[width * at : width * at + width] = old[name][width * index : width * index + width]
        points.foreach_set(name, target)
    curve.update()


def _bake_records(key: Any) -> list[dict[str, Any]]:
    try:
        records = json.loads(key.get(BAKES_PROPERTY, "[]"))
    except (TypeError, ValueError):
        return []
    return [r for r in records if isinstance(r, dict) and {"start", "end", "keys"} <= set(r)]


def write_keys(key: Any, match: channels.Match, track: command.Track, start: int) -> int:
    """Key every matched shape key over the track's frames from ``start``; return the last frame.

    Earlier bakes overlapping these frames are replaced: their keys within their own ranges and
    these frames go, on every shape key they or this bake keyed.
    """
    end = start + track.n_frames - 1
    records = _bake_records(key)
    overlapping = [r for r in records if r["start"] <= end and r["end"] >= start]
    ranges = [(start, end)] + [(int(r["start"]), int(r["end"])) for r in overlapping]
    frames = list(range(start, end + 1))
    columns = list(zip(*track.weights, strict=True)) if track.weights else []
    for name, cols in match.sources.items():
        block = key.key_blocks[name]
        if len(cols) == 1:
            values = list(columns[cols[0]])
        else:
            values = [sum(columns[c][t] for c in cols) / len(cols) for t in range(track.n_frames)]
        replace_keys(_ensure_fcurve(key, block, start), ranges, frames, values)
    earlier = {n for r in overlapping for n in r["keys"]} - set(match.sources)
    for name in sorted(earlier):
        block = key.key_blocks.get(name)
        curve = _fcurve(key, block) if block is not None else None
        if curve is not None:
            replace_keys(curve, ranges, [], [])
    records = [r for r in records if r not in overlapping]
    records.append({"start": start, "end": end, "keys": list(match.sources)})
    key[BAKES_PROPERTY] = json.dumps(records)
    return end
