"""Run by Blender's Python (the bpy venv of install_readers.sh): bake speech onto ICT-FaceKit with
the Lipsync Studio add-on and render the frame where the mouth is open widest.

Usage: python blender_still.py ADDON.zip HEAD.glb AUDIO LIPSYNC OUT.png
HEAD.glb is ICT-FaceKit as `lipsync convert --head ict --gltf` writes it (its own animation is
removed here); the bake runs LIPSYNC convert through the add-on, like a user's bake.
"""

import sys

import bpy
from mathutils import Vector


def main() -> None:
    zip_path, head, audio, lipsync, out = sys.argv[-5:]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
    bpy.ops.preferences.addon_enable(module="lipsync_studio_blender")
    bpy.context.preferences.addons["lipsync_studio_blender"].preferences.command = lipsync

    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_start = 25, 1.0, 1
    bpy.ops.import_scene.gltf(filepath=head)
    ob = next(o for o in bpy.data.objects if o.type == "MESH")
    ob.data.shape_keys.animation_data_clear()
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    settings = scene.lipsync
    settings.audio_file, settings.head = audio, "ict"
    result = bpy.ops.lipsync.bake()
    assert result == {"FINISHED"}, result
    print("blender_still:", settings.last_bake)

    baked = sys.modules["lipsync_studio_blender.bake"].last_result
    jaw = ob.data.shape_keys.key_blocks["jawOpen"]
    widest, frame = -1.0, baked.start
    for f in range(baked.start, baked.end + 1):
        scene.frame_set(f)
        if jaw.value > widest:
            widest, frame = jaw.value, f
    scene.frame_set(frame)
    print(f"blender_still: frame {frame}, jawOpen {widest:.3f}")

    corners = [ob.matrix_world @ Vector(c) for c in ob.bound_box]
    low = Vector([min(c[i] for c in corners) for i in range(3)])
    high = Vector([max(c[i] for c in corners) for i in range(3)])
    size = high - low
    # The face looks down -Y (glTF's +Z front); aim at the mouth and eyes, a little above centre.
    target = Vector(((low.x + high.x) / 2, low.y, low.z + 0.58 * size.z))
    camera_data = bpy.data.cameras.new("camera")
    camera_data.lens = 85
    camera = bpy.data.objects.new("camera", camera_data)
    scene.collection.objects.link(camera)
    camera.location = target + Vector((0.4 * size.z, -1.85 * size.z, 0.04 * size.z))
    camera.rotation_euler = (target - camera.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = camera

    for name, energy, offset in (
        ("key", 14.0, (-1.2, -1.5, 1.0)),
        ("fill", 4.0, (1.4, -1.2, 0.1)),
        ("rim", 12.0, (0.8, 1.5, 1.2)),
    ):
        light_data = bpy.data.lights.new(name, "AREA")
        light_data.energy = energy * size.z**2 * 25
        light_data.size = 0.6 * size.z
        light = bpy.data.objects.new(name, light_data)
        scene.collection.objects.link(light)
        light.location = target + Vector(offset) * size.z
        light.rotation_euler = (target - light.location).to_track_quat("-Z", "Y").to_euler()
    world = bpy.data.worlds.new("world")
    world.color = (0.03, 0.033, 0.04)
    scene.world = world

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 48
    scene.cycles.use_denoising = True
    scene.render.resolution_x, scene.render.resolution_y = 720, 720
    scene.render.use_stamp = True
    for field in ("date", "time", "render_time", "camera", "lens", "scene", "filename", "memory", "hostname"):
        setattr(scene.render, f"use_stamp_{field}", False)
    scene.render.use_stamp_frame = True
    scene.render.use_stamp_note = True
    scene.render.stamp_note_text = f"Lipsync Studio bake, jawOpen {widest:.2f}"
    scene.render.filepath = out
    bpy.ops.render.render(write_still=True)
    print(f"blender_still: wrote {out}")


main()
