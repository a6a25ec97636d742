"""The "Lipsync Studio" tab of the 3D View's sidebar: Bake (with its options) and Live."""

from __future__ import annotations

from typing import Any

import bpy

from . import live
from .bake import shape_key_names, sound_strip


class _Sidebar:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Lipsync Studio"


def _target(layout: Any, context: Any) -> None:
    ob = context.active_object
    if ob is None or ob.type != "MESH":
        layout.label(text="Select the mesh to animate", icon="INFO")
    else:
        n = len(shape_key_names(ob))
        layout.label(text=f"{ob.name}: {n} shape keys", icon="SHAPEKEY_DATA")


class LIPSYNC_PT_bake(_Sidebar, bpy.types.Panel):
    bl_label = "Bake"

    def draw(self, context: Any) -> None:
        layout = self.layout
        settings = context.scene.lipsync
        _target(layout, context)
        layout.prop(settings, "use_sound_strip")
        strip = sound_strip(context.scene) if settings.use_sound_strip else None
        if strip is not None:
            layout.label(text=f"Sound: {strip.name}, from frame {int(strip.frame_start)}", icon="SOUND")
        else:
            layout.prop(settings, "audio_file")
        layout.prop(settings, "name_map")
        layout.operator("lipsync.bake", icon="ACTION")
        if settings.last_bake:
            box = layout.box()
            for line in settings.last_bake.split("; "):
                box.label(text=line)


class LIPSYNC_PT_bake_options(_Sidebar, bpy.types.Panel):
    bl_label = "Options"
    bl_parent_id = "LIPSYNC_PT_bake"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context: Any) -> None:
        layout = self.layout
        layout.use_property_split = True
        settings = context.scene.lipsync
        layout.prop(settings, "method")
        row = layout.row()
        row.enabled = settings.method == "proposed"
        row.prop(settings, "history")
        layout.prop(settings, "articulation")
        layout.prop(settings, "beta")
        layout.prop(settings, "solver")
        layout.prop(settings, "shapes")
        layout.prop(settings, "head")
        if settings.head == "file":
            layout.prop(settings, "head_file")
        layout.prop(settings, "voice")
        if settings.voice == "file":
            layout.prop(settings, "voice_file")
        layout.prop(settings, "model_file")


class LIPSYNC_PT_live(_Sidebar, bpy.types.Panel):
    bl_label = "Live"

    def draw(self, context: Any) -> None:
        layout = self.layout
        settings = context.scene.lipsync
        _target(layout, context)
        row = layout.row()
        row.enabled = not live.is_running()
        row.prop(settings, "live_port")
        row.prop(settings, "live_all_interfaces", text="", icon="WORLD")
        layout.prop(settings, "live_record")
        if live.is_running():
            layout.operator("lipsync.live_stop", icon="PAUSE")
            for line in live.status():
                layout.label(text=line)
        else:
            op = layout.operator("lipsync.live_start", icon="PLAY")
            op.port = settings.live_port
            op.all_interfaces = settings.live_all_interfaces


CLASSES = (LIPSYNC_PT_bake, LIPSYNC_PT_bake_options, LIPSYNC_PT_live)
