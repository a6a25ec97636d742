"""Live: drive a mesh's shape keys from the VMC stream of ``lipsync live`` or the app's Stream panel.

``live_start`` opens a UDP port (``vmc.VmcReceiver``) and registers a ``bpy.app.timers`` timer
that calls :func:`drain`; tests call :func:`drain` themselves. A drain reads every datagram
waiting and puts the newest complete frame on the matching shape keys (``channels.match``: ARKit
names in any casing reach ``mouthSmile_L`` keys), and, while the timeline plays with "Record While
Playing" on, keys them at the current frame. A port in use is the operator's error; a bad
packet is counted and shown in the panel; ``live_stop`` closes the port.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import bpy

from . import channels, vmc
from .bake import shape_key_names
from .product import PRODUCT

logger = logging.getLogger(__name__)
ARKIT = channels.ArkitNames(PRODUCT.arkit_names)


@dataclass(frozen=True)
class DrainResult:
    """What one :func:`drain` read and did.

    Attributes
    ----------
    datagrams, frames, bad : datagrams read, complete frames among them, bad ones ignored
    frame : the newest complete frame received (name -> value), or None
    applied : shape key name -> the value it was given (empty when nothing was applied)
    recorded : the frame keyed, or None
    message : what was wrong with a bad datagram, or why nothing could be applied, else None
    """

    datagrams: int = 0
    frames: int = 0
    bad: int = 0
    frame: dict[str, float] | None = None
    applied: dict[str, float] = field(default_factory=dict)
    recorded: int | None = None
    message: str | None = None


@dataclass
class _Session:
    receiver: vmc.VmcReceiver
    object_name: str
    applied: int = 0
    last_recorded: int | None = None
    matched_for: tuple[tuple[str, ...], tuple[str, ...]] = ((), ())
    match: channels.Match | None = None
    status: str = ""
    """Why the newest frame could not be shown, else empty."""


_session: _Session | None = None


def is_running() -> bool:
    return _session is not None


def status() -> tuple[str, ...]:
    """Lines for the panel: where live mode listens, what it received and showed, what went wrong."""
    s = _session
    if s is None:
        return ()
    r = s.receiver
    lines = [
        f"Listening on {r.address}:{r.port} for '{s.object_name}'",
        f"{r.frames.frames} frames received, {s.applied} shown, {r.bad} bad packets",
    ]
    if s.status:
        lines.append(s.status)
    if r.last_error:
        lines.append(r.last_error)
    return tuple(lines)


def _playing() -> bool:
    wm = bpy.context.window_manager
    return any(w.screen is not None and w.screen.is_animation_playing for w in wm.windows)


def _redraw() -> None:
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _apply(s: _Session, frame: dict[str, float], record: bool | None) -> tuple[dict[str, float], int | None]:
    ob = bpy.data.objects.get(s.object_name)
    key = ob.data.shape_keys if ob is not None and ob.type == "MESH" else None
    if key is None:
        s.status = f"'{s.object_name}' is gone or has no shape keys: stop, select a mesh and start again"
        return {}, None
    names, keys = tuple(frame), tuple(shape_key_names(ob))
    if s.match is None or s.matched_for != (names, keys):
        s.match, s.matched_for = channels.match(keys, names, ARKIT), (names, keys)
    if not s.match.sources:
        shown = ", ".join(names[:4]) + (", ..." if len(names) > 4 else "")
        s.status = f"none of the {len(names)} names received ({shown}) matches a shape key of '{ob.name}'"
        return {}, None
    values = s.match.values([frame[n] for n in names])
    blocks = key.key_blocks
    for name, value in values.items():
        blocks[name].value = value
    s.applied += 1
    recorded = None
    scene = bpy.context.scene
    if (record if record is not None else scene.lipsync.live_record and _playing()) and (
        scene.frame_current != s.last_recorded
    ):
        for name in values:
            blocks[name].keyframe_insert("value", frame=scene.frame_current)
        recorded = s.last_recorded = scene.frame_current
    return values, recorded


def drain(*, record: bool | None = None) -> DrainResult:
    """Read every datagram waiting and show the newest complete frame on the mesh's shape keys.

    Parameters
    ----------
    record : key the values at the scene's current frame (True), or not (False); None: when
        "Record While Playing" is on and the timeline plays. A frame is keyed once.

    Returns
    -------
    DrainResult (all zero when live mode is not running)
    """
    s = _session
    if s is None:
        return DrainResult()
    got = s.receiver.drain()
    applied: dict[str, float] = {}
    recorded = None
    message = got.message
    if got.frame is not None:
        applied, recorded = _apply(s, got.frame, record)
        if applied:
            s.status = ""
        else:
            message = message or s.status
        _redraw()
    if got.message:
        logger.warning("Lipsync Studio live: %s", got.message)
    return DrainResult(
        datagrams=got.datagrams,
        frames=got.frames,
        bad=got.bad,
        frame=got.frame,
        applied=applied,
        recorded=recorded,
        message=message,
    )


def _tick() -> float | None:
    if _session is None:
        return None
    try:
        drain()
    except Exception as e:  # a timer that raises is dropped by Blender: keep receiving, say why
        logger.exception("Lipsync Studio live: drain failed")
        _session.status = f"could not apply a frame ({type(e).__name__}: {e})"
    return PRODUCT.live_poll_s


def start(object_name: str, *, port: int, address: str) -> vmc.VmcReceiver:
    """Listen on ``address:port`` for frames for ``object_name`` (stopping any earlier session).

    Raises
    ------
    vmc.ReceiverError
        when the port is in use or cannot be listened on.
    """
    global _session
    stop()
    receiver = vmc.VmcReceiver(
        port,
        address=address,
        blend_val=PRODUCT.blend_val,
        blend_apply=PRODUCT.blend_apply,
        max_datagrams=PRODUCT.live_max_datagrams,
        receive_buffer=PRODUCT.live_receive_buffer,
    )
    _session = _Session(receiver=receiver, object_name=object_name)
    if not bpy.app.timers.is_registered(_tick):
        bpy.app.timers.register(_tick, first_interval=PRODUCT.live_poll_s)
    return receiver


def stop() -> None:
    """Close the port and stop the timer (nothing to do when live mode is not running)."""
    global _session
    if _session is not None:
        _session.receiver.close()
        _session = None
    if bpy.app.timers.is_registered(_tick):
        bpy.app.timers.unregister(_tick)


@bpy.app.handlers.persistent
def stop_on_load(*_args: Any) -> None:
    """A file is loading: its objects replace the mesh being driven."""
    stop()


class LIPSYNC_OT_live_start(bpy.types.Operator):
    """Receive VMC (from lipsync live or the app's Stream panel) and drive the active mesh's shape keys"""

    bl_idname = "lipsync.live_start"
    bl_label = "Start Live"

    port: bpy.props.IntProperty(name="Port", default=PRODUCT.vmc_port, min=1, max=65535)
    all_interfaces: bpy.props.BoolProperty(
        name="From Other Machines", description="Listen on every network interface", default=False
    )

    def execute(self, context: Any) -> set[str]:
        ob = context.active_object
        if ob is None or ob.type != "MESH" or not shape_key_names(ob):
            what = f"'{ob.name}' has no shape keys" if ob is not None else "nothing is active"
            self.report({"ERROR"}, f"select the mesh with shape keys to drive ({what})")
            return {"CANCELLED"}
        address = "0.0.0.0" if self.all_interfaces else "127.0.0.1"
        try:
            receiver = start(ob.name, port=self.port, address=address)
        except vmc.ReceiverError as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        self.report({"INFO"}, f"receiving VMC on {address}:{receiver.port}, driving '{ob.name}'")
        return {"FINISHED"}


class LIPSYNC_OT_live_stop(bpy.types.Operator):
    """Stop receiving VMC and free the port"""

    bl_idname = "lipsync.live_stop"
    bl_label = "Stop Live"

    def execute(self, context: Any) -> set[str]:
        stop()
        return {"FINISHED"}


CLASSES = (LIPSYNC_OT_live_start, LIPSYNC_OT_live_stop)
