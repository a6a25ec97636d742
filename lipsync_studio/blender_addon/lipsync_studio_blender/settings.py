"""The add-on's settings: the ``lipsync`` command in its preferences, a bake's and live mode's
options on the scene (``scene.lipsync``), so they are saved with the .blend file."""

from __future__ import annotations

from typing import Any

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from . import command
from .product import PRODUCT

_METHODS = {
    "conventional": ("Conventional", "Frame-wise GMM conversion (eq. 3-5 of Luo et al. 2014)"),
    "proposed": ("Proposed", "The paper's Markov method, L frames of visual history (eq. 6-11)"),
    "trajectory": ("Trajectory", "Toda's trajectory GMM with MLPG, over the whole clip"),
}
_SOLVERS = {
    "paper": ("Paper", "The sigmoid form of eq. 13-14, Newton's method to convergence"),
    "lbfgs": ("L-BFGS", "The sigmoid form by L-BFGS, as published"),
    "qp": ("QP", "The exact box-constrained quadratic program"),
}
_SHAPES = {
    "all": ("All", "Every blendshape of the head"),
    "mouth": ("Mouth", "Jaw and mouth only; brows and lids stay at rest"),
}


def _items(names: tuple[str, ...], text: dict[str, tuple[str, str]]) -> list[tuple[str, str, str]]:
    return [(n, *text.get(n, (n.title(), n))) for n in names]


# Blender keeps the strings of enum items by reference: they must live as long as the add-on.
METHOD_ITEMS = _items(PRODUCT.methods, _METHODS)
SOLVER_ITEMS = _items(PRODUCT.solvers, _SOLVERS)
SHAPE_ITEMS = _items(PRODUCT.shape_sets, _SHAPES)
HEAD_ITEMS = [
    ("default", "Default head", "The bundled head's blendshapes"),
    ("ict", "ICT-FaceKit", "ICT-FaceKit's 53 blendshapes (from the shared data folder)"),
    ("file", "Head file", "A head file or folder (.npz, .glb/.gltf or an OBJ folder)"),
]
VOICE_ITEMS = [
    ("none", "None", "The model as trained"),
    ("auto", "Auto", "Calibrate to the clip's own voice (clips of 5 s or more)"),
    ("file", "File", "A voice calibration from `lipsync adapt`"),
]


class LipsyncPreferences(bpy.types.AddonPreferences):
    """Where the ``lipsync`` command is."""

    bl_idname = __package__

    command: StringProperty(
        name="lipsync command",
        description="Path of Lipsync Studio's `lipsync` command; empty: on PATH, else the "
        "installation that wrote this add-on",
        subtype="FILE_PATH",
        default="",
    )

    def draw(self, context: Any) -> None:
        layout = self.layout
        layout.prop(self, "command")
        try:
            found = command.find_command(self.command, PRODUCT.command)
        except command.CommandError as e:
            layout.label(text=str(e), icon="ERROR")
        else:
            layout.label(text=f"Bakes run {found}", icon="CHECKMARK")


def preferences(context: Any) -> Any:
    """This add-on's preferences (``command``)."""
    return context.preferences.addons[__package__].preferences


class LipsyncSettings(bpy.types.PropertyGroup):
    """A bake's options (those of ``lipsync convert``) and live mode's, per scene."""

    audio_file: StringProperty(
        name="Audio",
        description="Speech to bake (WAV, FLAC, OGG or MP3), when the scene's sound strip is not used",
        subtype="FILE_PATH",
    )
    use_sound_strip: BoolProperty(
        name="Use the Scene's Sound Strip",
        description="Bake the sequencer's sound strip (the active one, else the first) when there is one; "
        "its keys start where the strip starts",
        default=True,
    )
    head: EnumProperty(
        name="Head",
        description="The head whose blendshapes the weights are solved for (eq. 12-14)",
        items=HEAD_ITEMS,
        default="default",
    )
    head_file: StringProperty(name="Head File", subtype="FILE_PATH")
    model_file: StringProperty(
        name="Model",
        description="Model file from `lipsync train`; empty: the bundled model",
        subtype="FILE_PATH",
    )
    method: EnumProperty(name="Method", items=METHOD_ITEMS, default=PRODUCT.defaults["method"])
    history: IntProperty(
        name="L",
        description="Frames of visual history of the proposed method; 0: the model's own",
        default=0,
        min=0,
        max=64,
    )
    articulation: FloatProperty(
        name="Articulation",
        description="Scale the mouth's movement towards the training truth's variance (GMMs under-open)",
        default=PRODUCT.defaults["articulation"],
        min=0.0,
        max=1.0,
    )
    beta: FloatProperty(
        name="Beta",
        description="Regularisation beta of eq. 12",
        default=PRODUCT.defaults["beta"],
        min=0.0,
        soft_max=100.0,
    )
    solver: EnumProperty(name="Solver", items=SOLVER_ITEMS, default=PRODUCT.defaults["solver"])
    shapes: EnumProperty(name="Shapes", items=SHAPE_ITEMS, default=PRODUCT.defaults["shapes"])
    voice: EnumProperty(name="Voice", items=VOICE_ITEMS, default="none")
    voice_file: StringProperty(name="Voice File", subtype="FILE_PATH")
    name_map: StringProperty(
        name="Name Map",
        description='JSON map from your shape keys\' names to channels ({"JawDrop": "jawOpen"}), '
        "the one `lipsync convert --name-map` takes",
        subtype="FILE_PATH",
    )
    last_bake: StringProperty(name="Last Bake", default="")

    live_port: IntProperty(
        name="Port", description="UDP port to receive VMC on", default=PRODUCT.vmc_port, min=1, max=65535
    )
    live_all_interfaces: BoolProperty(
        name="From Other Machines",
        description="Listen on every network interface, not only this machine's",
        default=False,
    )
    live_record: BoolProperty(
        name="Record While Playing",
        description="Key the received values at the current frame while the timeline plays",
        default=False,
    )


CLASSES = (LipsyncPreferences, LipsyncSettings)
