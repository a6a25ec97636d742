"""Run by Blender's Python (the bpy venv): install the Lipsync Studio add-on and play one scene.

Usage: python blender_addon_driver.py PLAN.json
The plan names the scene (``install``, ``bake``, ``live``) and its inputs; the driver prints one
line ``DUMP {json}`` with what Blender saw: shape key values at every frame, keyframe counts,
sound strips, the messages operators reported. Only ``bpy`` and the standard library: the
tests compare the dump with Lipsync Studio's own output.
"""

import base64
import json
import socket
import subprocess
import sys
import time
import traceback

import bpy


def install(plan):
    """Install and enable the add-on from the zip, as a legacy add-on or an extension; return
    the package's module name."""
    zip_path = plan["zip"]
    if plan.get("as") == "extension":
        result = bpy.ops.extensions.package_install_files(
            filepath=zip_path, repo="user_default", enable_on_install=True
        )
        module = "bl_ext.user_default.lipsync_studio_blender"
    else:
        bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
        result = bpy.ops.preferences.addon_enable(module="lipsync_studio_blender")
        module = "lipsync_studio_blender"
    assert result == {"FINISHED"}, result
    return module


def addon(module, name):
    return sys.modules[f"{module}.{name}"]


def set_command(module, path):
    bpy.context.preferences.addons[module].preferences.command = path


def import_head(path, name):
    """Import a GLB head, drop its animation, make it the active object."""
    before = set(bpy.data.objects)
    bpy.ops.import_scene.gltf(filepath=path)
    ob = next(o for o in bpy.data.objects if o not in before and o.type == "MESH")
    ob.name = name
    ob.data.shape_keys.animation_data_clear()
    activate(ob)
    return ob


def activate(ob):
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = ob


def copy_with_keys_renamed(ob, name, renames):
    """A copy of ``ob`` with its own mesh and shape keys, some keys renamed."""
    dup = ob.copy()
    dup.data = ob.data.copy()
    dup.name = name
    bpy.context.scene.collection.objects.link(dup)
    for old, new in renames.items():
        dup.data.shape_keys.key_blocks[old].name = new
    return dup


def bake(options=None):
    """Run the bake operator as the interface does (one undo step); return (ok, message)."""
    settings = bpy.context.scene.lipsync
    for k, v in (options or {}).items():
        setattr(settings, k, v)
    try:
        result = bpy.ops.lipsync.bake("EXEC_DEFAULT", True)
    except RuntimeError as e:  # an operator's ERROR report reaches a script as RuntimeError
        return False, str(e)
    return result == {"FINISHED"}, settings.last_bake


class _WindowManager:
    """The window manager of Blender's interface, as far as a modal bake uses it (a headless
    Blender has no window to add a timer to): it records the progress bar."""

    def __init__(self):
        self.progress = []
        self.timers = []

    def event_timer_add(self, step, window=None):
        self.timers.append(object())
        return self.timers[-1]

    def event_timer_remove(self, timer):
        self.timers.remove(timer)

    def modal_handler_add(self, operator):
        pass

    def progress_begin(self, low, high):
        self.progress.append(["begin", low, high])

    def progress_update(self, value):
        self.progress.append(value)

    def progress_end(self):
        self.progress.append("end")


class _Workspace:
    def __init__(self):
        self.status = []

    def status_text_set(self, text):
        self.status.append(text)


class _Event:
    def __init__(self, kind, value="NOTHING", timer=None):
        self.type, self.value, self.timer = kind, value, timer


class _InterfaceContext:
    """bpy.context with a window, that window manager and a workspace."""

    def __init__(self):
        self.window = object()
        self.window_manager = _WindowManager()
        self.workspace = _Workspace()

    def __getattr__(self, name):
        return getattr(bpy.context, name)


def bake_from_the_interface(module, options, cancel):
    """Run the bake operator's invoke and modal as Blender's interface does: timer events until
    it ends, or Esc at once when ``cancel``."""
    settings = bpy.context.scene.lipsync
    for k, v in options.items():
        setattr(settings, k, v)
    operator = addon(module, "bake").LIPSYNC_OT_bake

    class Interactive:
        invoke, modal, _done, _status, _end = (
            operator.invoke,
            operator.modal,
            operator._done,
            operator._status,
            operator._end,
        )

        def __init__(self):
            self.reports = []

        def report(self, kind, text):
            self.reports.append([sorted(kind), text])

    op, context = Interactive(), _InterfaceContext()
    out = {"invoke": sorted(op.invoke(context, _Event("LEFTMOUSE", "PRESS")))}
    out["other_event"] = sorted(op.modal(context, _Event("MOUSEMOVE")))
    polls = 0
    while True:
        if cancel:
            result = op.modal(context, _Event("ESC", "PRESS"))
        else:
            time.sleep(0.05)
            result = op.modal(context, _Event("TIMER", timer=context.window_manager.timers[0]))
            polls += 1
        if result != {"PASS_THROUGH"}:
            break
    out.update(
        result=sorted(result),
        polls=polls,
        reports=op.reports,
        progress=context.window_manager.progress,
        status=context.workspace.status,
        timers_left=len(context.window_manager.timers),
        child_ended=op._job.done(),
        scratch_left=op._job.folder.exists(),
        running=list(addon(module, "bake")._running),
    )
    return out


def key_state(name, frames):
    """Every shape key's value at each frame (frame_set, as the viewport shows it), keyframe
    counts and the earlier-bakes record of the object called ``name``."""
    ob = bpy.data.objects[name]
    key = ob.data.shape_keys
    blocks = [kb for kb in key.key_blocks if kb != key.reference_key]
    values = {kb.name: [] for kb in blocks}
    scene = bpy.context.scene
    for f in frames:
        scene.frame_set(f)
        for kb in blocks:
            values[kb.name].append(kb.value)
    counts = {}
    animation = key.animation_data
    if animation is not None and animation.action is not None:
        slot = getattr(animation, "action_slot", None)
        if slot is not None:
            from bpy_extras import anim_utils

            bag = anim_utils.action_get_channelbag_for_slot(animation.action, slot)
            curves = list(bag.fcurves) if bag is not None else []
        else:
            curves = list(animation.action.fcurves)
        for fc in curves:
            points = fc.keyframe_points
            counts[fc.data_path] = [len(points), [kp.interpolation for kp in points][:1]]
            outside = [[kp.co[0], kp.co[1], kp.interpolation] for kp in points if int(kp.co[0]) not in frames]
            if outside:  # keys off the frames asked for: what a bake must leave alone
                counts[fc.data_path].append(outside)
    return {"values": values, "keyframes": counts, "bakes": key.get("lipsync_bakes")}


def strips():
    editor = bpy.context.scene.sequence_editor
    if editor is None:
        return []
    return [
        {
            "name": s.name,
            "type": s.type,
            "frame_start": s.frame_start,
            "channel": s.channel,
            "path": bpy.path.abspath(s.sound.filepath) if s.type == "SOUND" else None,
        }
        for s in editor.strips_all
    ]


def undo():
    bpy.ops.ed.undo()


def scene_bake(plan):
    """Bakes onto heads imported from GLB; each step of the plan is one action."""
    module = install(plan)
    scene = bpy.context.scene
    scene.render.fps = plan["fps"]
    scene.render.fps_base = 1.0
    scene.frame_start = plan["frame_start"]
    del scene  # an undo replaces the scene's Python object: ask bpy.context each time
    if plan.get("command") is not None:
        set_command(module, plan["command"])
    bpy.ops.ed.undo_push(message="before the bakes")
    out = {"steps": []}
    objects = {}
    for step in plan["steps"]:
        kind = step["do"]
        record = {"do": kind, "label": step.get("label", kind)}
        began = time.monotonic()
        if kind == "import":
            objects[step["name"]] = import_head(step["path"], step["name"]).name
            bpy.ops.ed.undo_push(message="imported")
        elif kind == "copy":
            dup = copy_with_keys_renamed(bpy.data.objects[step["from"]], step["name"], step["renames"])
            bpy.ops.ed.undo_push(message="copied")
            record["keys"] = [kb.name for kb in dup.data.shape_keys.key_blocks]
        elif kind == "hand_keys":
            block = bpy.data.objects[step["object"]].data.shape_keys.key_blocks[step["key"]]
            for frame, value, interpolation in step["keys"]:
                block.value = value
                block.keyframe_insert("value", frame=frame)
                curve = addon(module, "keying")._fcurve(block.id_data, block)
                next(p for p in curve.keyframe_points if p.co[0] == frame).interpolation = interpolation
            bpy.ops.ed.undo_push(message="hand keys")
        elif kind == "rename":
            for old, new in step["renames"].items():
                bpy.data.objects[step["object"]].data.shape_keys.key_blocks[old].name = new
            bpy.ops.ed.undo_push(message="renamed")
        elif kind == "cube":
            bpy.ops.mesh.primitive_cube_add()
            cube = bpy.context.active_object
            cube.name = step["name"]
            for key_name in step["keys"]:
                cube.shape_key_add(name=key_name)
            bpy.ops.ed.undo_push(message="cube")
        elif kind == "bake":
            activate(bpy.data.objects[step["object"]])
            if step.get("edit_mode"):
                bpy.ops.object.mode_set(mode="EDIT")
            if "command" in step:
                set_command(module, step["command"])
            if "fps" in step:
                bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = step["fps"]
            started = time.monotonic()
            record["ok"], record["message"] = bake(step.get("options"))
            record["seconds"] = time.monotonic() - started
            result = addon(module, "bake").last_result
            record["unmatched"] = list(result.unmatched) if result and record["ok"] else None
            record["keyed"] = list(result.keyed) if result and record["ok"] else None
            if "fps" in step:
                bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = plan["fps"], 1.0
            if step.get("edit_mode"):
                bpy.ops.object.mode_set(mode="OBJECT")
        elif kind == "bake_modal":
            activate(bpy.data.objects[step["object"]])
            record.update(bake_from_the_interface(module, step["options"], step.get("cancel", False)))
            result = addon(module, "bake").last_result
            record["unmatched"] = list(result.unmatched) if result else None
            record["keyed"] = list(result.keyed) if result else None
            record["message"] = bpy.context.scene.lipsync.last_bake
            record["ok"] = record["result"] == ["FINISHED"]
        elif kind == "state":
            record.update(key_state(step["object"], step["frames"]))
            record["strips"] = strips()
        elif kind == "undo":
            undo()
        elif kind == "export_fbx":
            activate(bpy.data.objects[step["object"]])
            bpy.ops.export_scene.fbx(
                filepath=step["path"],
                use_selection=True,
                object_types={"MESH"},
                bake_anim=True,
                bake_anim_use_all_actions=False,
                bake_anim_use_nla_strips=False,
                bake_anim_force_startend_keying=True,
                bake_anim_simplify_factor=0.0,
                add_leaf_bones=False,
            )
        record["step_seconds"] = time.monotonic() - began
        out["steps"].append(record)
    return out


def scene_install(plan):
    module = install(plan)
    ops = bpy.ops.lipsync
    return {
        "module": module,
        "operators": sorted(n for n in ("bake", "live_start", "live_stop") if hasattr(ops, n)),
        "panels": sorted(
            c
            for c in ("LIPSYNC_PT_bake", "LIPSYNC_PT_bake_options", "LIPSYNC_PT_live")
            if hasattr(bpy.types, c)
        ),
        "settings": {
            k: getattr(bpy.context.scene.lipsync, k) for k in ("method", "solver", "beta", "live_port")
        },
        "drain": repr(addon(module, "live").drain()),
        "command_preference": bpy.context.preferences.addons[module].preferences.command,
    }


def port_is_free(port):
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(("127.0.0.1", port))
    except OSError:
        return False
    finally:
        probe.close()
    return True


def scene_live(plan):
    """Receive ``lipsync live --file`` on the add-on's port while calling drain()."""
    module = install(plan)
    live = addon(module, "live")
    ob = import_head(plan["head"], "live head")
    port = plan["port"]
    out = {}

    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", port))
    try:
        bpy.ops.lipsync.live_start(port=port)
        out["in_use"] = None
    except RuntimeError as e:
        out["in_use"] = str(e)
    blocker.close()
    out["running_after_in_use"] = live.is_running()

    assert bpy.ops.lipsync.live_start(port=port) == {"FINISHED"}
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for junk in (b"not osc at all", b"#bundle\x00" + b"\x00" * 8 + b"\x00\x00\x01\x00/VMC"):
        sender.sendto(junk, ("127.0.0.1", port))
    time.sleep(0.05)
    bad = live.drain()
    out["bad"] = {"bad": bad.bad, "message": bad.message, "status": list(live.status())}

    child = subprocess.Popen(plan["live_command"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    applied = []
    key = ob.data.shape_keys
    drains = 0
    deadline = time.monotonic() + plan["timeout"]
    settle = None
    while time.monotonic() < deadline:
        got = live.drain()
        drains += 1
        if got.applied:
            applied.append(
                {
                    "frame": got.frame,
                    "applied": got.applied,
                    "keys": {kb.name: kb.value for kb in key.key_blocks if kb != key.reference_key},
                }
            )
        if child.poll() is not None:
            settle = settle or time.monotonic() + 0.3  # frames still in the socket
            if time.monotonic() > settle:
                break
        time.sleep(0.002)
    stdout, stderr = child.communicate(timeout=30)
    out["child"] = {"code": child.returncode, "stdout": stdout[-3000:], "stderr": stderr[-3000:]}
    out["applied"] = applied
    out["drains"] = drains
    out["received"] = live._session.receiver.frames.frames if live._session else None

    scene = bpy.context.scene
    scene.frame_set(7)
    sender.sendto(base64.b64decode(plan["one_frame"]), ("127.0.0.1", port))
    time.sleep(0.05)
    recorded = live.drain(record=True)
    out["recorded"] = {
        "frame": recorded.recorded,
        "applied": recorded.applied,
        "keys": key_state(ob.name, [7]),
    }
    sender.close()

    assert bpy.ops.lipsync.live_stop() == {"FINISHED"}
    out["running_after_stop"] = live.is_running()
    out["port_free_after_stop"] = port_is_free(port)
    return out


SCENES = {"install": scene_install, "bake": scene_bake, "live": scene_live}


def main():
    with open(sys.argv[-1], encoding="utf-8") as fh:
        plan = json.load(fh)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    try:
        out = SCENES[plan["scene"]](plan)
    except Exception:
        out = {"error": traceback.format_exc()}
    print("DUMP " + json.dumps(out))


main()
