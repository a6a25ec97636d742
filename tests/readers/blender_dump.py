"""Run by Blender's Python (the bpy venv): import an FBX or GLB and dump what Blender sees.

Usage: python blender_dump.py KIND FILE FPS FRAMES
  KIND   fbx or glb
  FPS    the scene frame rate to sample at (glTF keys land on frame t * fps)
  FRAMES comma-separated frame numbers
Prints one line 'DUMP {json}' with the mesh's shape key names, the largest delta length of
each shape key in world space, Blender units (metres), the animated values at each frame,
and the scene fps.
"""

import json
import sys

import bpy
import numpy as np


def main() -> None:
    kind, path, fps, frame_list = sys.argv[-4:]
    frames = [int(f) for f in frame_list.split(",")]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = int(round(float(fps)))
    scene.render.fps_base = 1.0
    if kind == "fbx":
        result = bpy.ops.import_scene.fbx(filepath=path, anim_offset=0.0)
    else:
        result = bpy.ops.import_scene.gltf(filepath=path)
    meshes = [ob for ob in bpy.data.objects if ob.type == "MESH"]
    out = {
        "result": sorted(result),
        "scene_fps": scene.render.fps / scene.render.fps_base,
        "meshes": len(meshes),
    }
    if meshes:
        ob = meshes[0]
        keys = ob.data.shape_keys
        blocks = list(keys.key_blocks) if keys else []
        out["n_vertices"] = len(ob.data.vertices)
        out["names"] = [kb.name for kb in blocks[1:]]
        n = len(ob.data.vertices)

        def coords(kb):
            a = np.empty(n * 3, dtype=np.float32)
            kb.data.foreach_get("co", a)
            return a.reshape(n, 3)

        # The unit scale may sit on the object rather than the mesh: measure in world space.
        to_world = np.array(ob.matrix_world.to_3x3())
        basis = coords(blocks[0]) if blocks else None
        out["max_delta"] = [
            float(np.linalg.norm((coords(kb) - basis) @ to_world.T, axis=1).max())
            for kb in blocks[1:]
        ]
        values = {}
        for f in frames:
            scene.frame_set(f)
            values[str(f)] = [kb.value for kb in blocks[1:]]
        out["values"] = values
        action = keys.animation_data.action if keys and keys.animation_data else None
        out["action"] = action.name if action else None
    print("DUMP " + json.dumps(out))


main()
