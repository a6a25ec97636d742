"""Bake: ``lipsync convert`` the audio, then key the active mesh's matching shape keys.

The audio is the scene's sound strip when there is one (and the setting allows), else a file;
the keys start at the scene's start frame, or where that strip starts. Every shape key whose
name matches a channel (``channels.match``) gets one linear key a frame. A bake replaces, over
its frames, the keys of every earlier bake it overlaps (the Key datablock keeps their ranges in
``lipsync_bakes``), and a file's audio is added as a sound strip at the start frame. The
operator is one undo step; from the interface it runs in the background with the progress bar
and Esc cancels it.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import bpy

from . import channels, command, keying
from .product import PRODUCT, ProductFileError
from .settings import preferences

ARKIT = channels.ArkitNames(PRODUCT.arkit_names)


class BakeError(RuntimeError):
    """Why a bake cannot run or cannot key, in one line."""


ERRORS = (BakeError, keying.KeyingError, command.CommandError, ProductFileError)


@dataclass
class BakeRequest:
    """What a bake will do, decided before the conversion starts.

    Attributes
    ----------
    object_name : the mesh to key
    audio : the audio file converted
    from_strip : the name of the sound strip the audio came from, or None (a file)
    start : the first frame keyed
    executable : the ``lipsync`` command
    options : ``lipsync convert``'s options
    scratch : a folder of the bake's own (a packed sound written out), removed by ``cleanup``
    """

    object_name: str
    audio: str
    from_strip: str | None
    start: int
    executable: str
    options: command.ConvertOptions
    scratch: str | None = None

    def cleanup(self) -> None:
        if self.scratch:
            shutil.rmtree(self.scratch, ignore_errors=True)
            self.scratch = None


@dataclass(frozen=True)
class BakeResult:
    """What a bake keyed.

    Attributes
    ----------
    object_name : the mesh
    start, end : the first and last frame keyed
    keyed : the shape keys keyed, in the mesh's order
    unmatched : the channels no shape key took
    strip : the sound strip added, or None when the audio came from one
    """

    object_name: str
    start: int
    end: int
    keyed: tuple[str, ...]
    unmatched: tuple[str, ...] = field(default=())
    strip: str | None = None

    def message(self) -> str:
        text = (
            f"baked {len(self.keyed)} shape keys of '{self.object_name}' over frames {self.start}-{self.end}"
        )
        if self.unmatched:
            shown = ", ".join(self.unmatched[:8]) + (", ..." if len(self.unmatched) > 8 else "")
            text += f"; {len(self.unmatched)} channels matched no shape key: {shown}"
        return text


last_result: BakeResult | None = None
"""The most recent bake's result (for scripts and tests)."""


def shape_key_names(mesh_object: Any) -> list[str]:
    """The mesh's shape key names, its reference (basis) key left out."""
    key = mesh_object.data.shape_keys
    if key is None:
        return []
    reference = key.reference_key
    return [kb.name for kb in key.key_blocks if kb != reference]


def scene_fps(scene: Any) -> float:
    return float(scene.render.fps) / float(scene.render.fps_base)


def _all_strips(scene: Any) -> list[Any]:
    editor = scene.sequence_editor
    if editor is None:
        return []
    # Blender 4.4 renamed the sequencer's strips (sequences_all became strips_all).
    return list(editor.strips_all if hasattr(editor, "strips_all") else editor.sequences_all)


def sound_strip(scene: Any) -> Any | None:
    """The scene's sound strip: the active strip if it is one, else the earliest; or None."""
    strips = [s for s in _all_strips(scene) if s.type == "SOUND" and s.sound is not None and not s.mute]
    if not strips:
        return None
    active = scene.sequence_editor.active_strip
    if active is not None and active in strips:
        return active
    return min(strips, key=lambda s: (s.frame_start, s.channel))


def _strip_audio(strip: Any) -> tuple[str, str | None]:
    """(audio file, scratch folder or None) for a sound strip; a packed sound is written out."""
    sound = strip.sound
    if sound.packed_file is not None:
        scratch = tempfile.mkdtemp(prefix="lipsync-sound-")
        path = Path(scratch) / (Path(bpy.path.basename(sound.filepath)).name or "sound.wav")
        path.write_bytes(sound.packed_file.data)
        return str(path), scratch
    path = Path(bpy.path.abspath(sound.filepath, library=sound.library))
    if not path.is_file():
        raise BakeError(f"the sound strip '{strip.name}' plays {path}, which does not exist")
    return str(path), None


def read_name_map_targets(path: str) -> tuple[str, ...]:
    """The channel names a ``--name-map`` JSON file gives (its keys); BakeError if unreadable."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise BakeError(f"the name map {path} does not exist") from e
    except (OSError, ValueError) as e:
        raise BakeError(f"the name map {path} cannot be read as JSON ({e})") from e
    if isinstance(doc, dict) and isinstance(doc.get("channels"), dict):
        doc = doc["channels"]
    if not isinstance(doc, dict) or not doc:
        raise BakeError(f"the name map {path} must be a JSON object of shape key -> channel names")
    return tuple(str(k) for k in doc)


def _refusal(object_name: str, keys: Sequence[str], wanted: str) -> BakeError:
    shown = ", ".join(keys[:5]) + (", ..." if len(keys) > 5 else "")
    return BakeError(
        f"none of the {len(keys)} shape keys of '{object_name}' ({shown}) matches {wanted}: name them "
        "like jawOpen or mouthSmile_L (any casing), or give a name map"
    )


def _abspath(path: str) -> str:
    return bpy.path.abspath(path) if path else ""


def prepare(context: Any) -> BakeRequest:
    """Check everything a bake needs before it converts anything; raise BakeError or CommandError."""
    scene = context.scene
    settings = scene.lipsync
    ob = context.active_object
    if ob is None or ob.type != "MESH":
        what = f"'{ob.name}' is a {ob.type.lower()}" if ob is not None else "nothing is active"
        raise BakeError(f"select the mesh to bake onto ({what})")
    if ob.mode == "EDIT":
        raise BakeError(f"'{ob.name}' is in Edit Mode; go back to Object Mode to bake")
    keys = shape_key_names(ob)
    if not keys:
        raise BakeError(
            f"'{ob.name}' has no shape keys to bake onto; add shape keys named like jawOpen or "
            "mouthSmile_L (any casing)"
        )
    name_map = _abspath(settings.name_map)
    if name_map:
        targets = read_name_map_targets(name_map)
        if not any(channels.match([k], targets, ARKIT).sources for k in keys):
            raise _refusal(ob.name, keys, f"a channel of the name map ({', '.join(targets[:4])}, ...)")
    elif settings.head != "file" and not any(channels.could_match(k, ARKIT) for k in keys):
        raise _refusal(ob.name, keys, "an ARKit blendshape name")
    fps = scene_fps(scene)
    command.check_frame_rate(fps, PRODUCT.frame_rates)
    executable = command.find_command(preferences(context).command, PRODUCT.command)

    head = settings.head if settings.head != "file" else _abspath(settings.head_file)
    if not head:
        raise BakeError("choose the head file, or the default or ICT-FaceKit head")
    voice = {"none": "", "auto": "auto", "file": _abspath(settings.voice_file)}[settings.voice]
    if settings.voice == "file" and not voice:
        raise BakeError("choose the voice calibration file, or set Voice to None or Auto")
    strip = sound_strip(scene) if settings.use_sound_strip else None
    scratch = None
    if strip is not None:
        audio, scratch = _strip_audio(strip)  # last: a packed sound is written out
        start = int(round(strip.frame_start))
    else:
        audio = _abspath(settings.audio_file)
        if not audio:
            raise BakeError("choose an audio file to bake, or add a sound strip to the scene's sequencer")
        if not Path(audio).is_file():
            raise BakeError(f"the audio file {audio} does not exist")
        start = scene.frame_start
    options = command.ConvertOptions(
        fps=fps,
        method=settings.method,
        solver=settings.solver,
        shapes=settings.shapes,
        history=settings.history or None,
        articulation=settings.articulation,
        beta=settings.beta,
        head=head,
        model=_abspath(settings.model_file),
        voice=voice,
        name_map=name_map,
    )
    return BakeRequest(
        object_name=ob.name,
        audio=audio,
        from_strip=strip.name if strip is not None else None,
        start=start,
        executable=executable,
        options=options,
        scratch=scratch,
    )


def add_sound_strip(scene: Any, audio: str, start: int, frames: int) -> str:
    """Add ``audio`` as a sound strip at ``start`` on the first channel free over its frames."""
    editor = scene.sequence_editor or scene.sequence_editor_create()
    strips = editor.strips if hasattr(editor, "strips") else editor.sequences
    busy = {
        s.channel
        for s in _all_strips(scene)
        if s.frame_final_start < start + frames and s.frame_final_end > start
    }
    channel = next(c for c in range(1, 129) if c not in busy)
    strip = strips.new_sound(f"Lipsync {Path(audio).name}"[:63], audio, channel, start)
    return str(strip.name)


def finish(context: Any, request: BakeRequest, track: command.Track) -> BakeResult:
    """Key the converted track onto the request's mesh and add the sound strip."""
    global last_result
    ob = bpy.data.objects.get(request.object_name)
    if ob is None or ob.type != "MESH" or ob.data.shape_keys is None:
        raise BakeError(f"'{request.object_name}' is gone or lost its shape keys during the bake")
    keys = shape_key_names(ob)
    found = channels.match(keys, track.names, ARKIT)
    if not found.sources:
        raise _refusal(ob.name, keys, f"a channel of the track ({', '.join(track.names[:4])}, ...)")
    if track.n_frames == 0:
        raise BakeError(f"{Path(request.audio).name} gave no frames; is it silent or too short?")
    end = keying.write_keys(ob.data.shape_keys, found, track, request.start)
    strip = None
    if request.from_strip is None:
        strip = add_sound_strip(context.scene, request.audio, request.start, track.n_frames)
    context.scene.frame_set(context.scene.frame_current)
    last_result = BakeResult(
        object_name=ob.name,
        start=request.start,
        end=end,
        keyed=tuple(k for k in keys if k in found.sources),
        unmatched=found.unmatched,
        strip=strip,
    )
    context.scene.lipsync.last_bake = last_result.message()
    return last_result


_running: list[Any] = []
"""The bake running in the background, if any (one at a time)."""


class LIPSYNC_OT_bake(bpy.types.Operator):
    """Convert the audio with lipsync convert and key the active mesh's matching shape keys"""

    bl_idname = "lipsync.bake"
    bl_label = "Bake Lipsync"
    bl_options = {"UNDO"}

    def _done(self, result: BakeResult) -> set[str]:
        self.report({"WARNING"} if result.unmatched else {"INFO"}, result.message())
        return {"FINISHED"}

    def execute(self, context: Any) -> set[str]:
        request = None
        try:
            request = prepare(context)
            track = command.run_convert(request.executable, request.audio, request.options)
            return self._done(finish(context, request, track))
        except ERRORS as e:
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        finally:
            if request is not None:
                request.cleanup()

    def invoke(self, context: Any, event: Any) -> set[str]:
        if context.window is None:
            return self.execute(context)
        if _running:
            self.report({"ERROR"}, "a bake is already running; wait for it or press Esc to cancel it")
            return {"CANCELLED"}
        try:
            self._request = prepare(context)
            self._job = command.ConvertJob(
                self._request.executable, self._request.audio, self._request.options
            )
            self._job.start()
        except ERRORS as e:
            if getattr(self, "_request", None) is not None:
                self._request.cleanup()
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        wm = context.window_manager
        self._timer = wm.event_timer_add(PRODUCT.bake_poll_s, window=context.window)
        self._started = time.monotonic()
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        wm.progress_update(5)
        _running.append(self)
        self._status(context)
        return {"RUNNING_MODAL"}

    def _status(self, context: Any) -> None:
        seconds = time.monotonic() - self._started
        context.workspace.status_text_set(
            f"Lipsync Studio: converting {Path(self._request.audio).name} ({seconds:.0f} s); Esc cancels"
        )

    def _end(self, context: Any) -> None:
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        self._request.cleanup()
        _running.clear()

    def modal(self, context: Any, event: Any) -> set[str]:
        if event.type == "ESC" and event.value == "PRESS":
            self._job.cancel()
            self._end(context)
            self.report({"WARNING"}, "bake cancelled; nothing was keyed")
            return {"CANCELLED"}
        if event.type != "TIMER" or event.timer is not self._timer:
            return {"PASS_THROUGH"}
        if not self._job.done():
            self._status(context)
            return {"PASS_THROUGH"}
        wm = context.window_manager
        try:
            track = self._job.result()
            wm.progress_update(80)
            result = finish(context, self._request, track)
        except ERRORS as e:
            self._end(context)
            self.report({"ERROR"}, str(e))
            return {"CANCELLED"}
        wm.progress_update(100)
        self._end(context)
        return self._done(result)

    def cancel(self, context: Any) -> None:
        """Blender ends the modal bake (the window closes, a file loads): stop the child."""
        self._job.cancel()
        self._end(context)


CLASSES = (LIPSYNC_OT_bake,)
