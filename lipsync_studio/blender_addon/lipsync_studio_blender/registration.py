"""Registering the add-on's classes, the scene's settings and the file-load handler."""

from __future__ import annotations

import bpy

from . import bake, live, panels, settings

CLASSES = (*settings.CLASSES, *bake.CLASSES, *live.CLASSES, *panels.CLASSES)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.lipsync = bpy.props.PointerProperty(type=settings.LipsyncSettings)
    bpy.app.handlers.load_pre.append(live.stop_on_load)


def unregister() -> None:
    live.stop()
    if live.stop_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(live.stop_on_load)
    del bpy.types.Scene.lipsync
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
