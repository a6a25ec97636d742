"""Lipsync Studio inside Blender: bake speech onto a mesh's shape keys, or drive them live.

Blender's Python has none of Lipsync Studio's dependencies, so this add-on never imports
``lipsync_studio``: a bake runs the user's ``lipsync convert`` as a child process and keys the
JSON track it writes; live mode receives the VMC stream (OSC over UDP) that ``lipsync live`` and
the app's Stream panel send, with its own small OSC decoder. ``product.json``, written by
``lipsync blender-addon``, says where the command was and what it offers.

Importing this package imports no ``bpy``: ``channels``, ``osc``, ``vmc`` and ``command`` are
plain Python, and ``register()`` loads the Blender side.
"""

bl_info = {
    "name": "Lipsync Studio",
    "author": "Lipsync Studio",
    "version": (0, 1, 0),
    "blender": (4, 2, 0),
    "location": "3D View > Sidebar > Lipsync Studio",
    "description": "Bake speech onto shape keys with lipsync convert, or drive them live over VMC",
    "category": "Animation",
}


def register() -> None:
    from . import registration

    registration.register()


def unregister() -> None:
    from . import registration

    registration.unregister()
