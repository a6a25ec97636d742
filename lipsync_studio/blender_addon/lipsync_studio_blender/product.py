"""What ``lipsync blender-addon`` wrote into ``product.json`` beside this file.

The command that wrote it, what ``lipsync convert`` offers and its defaults, the ARKit names
channels match through, the VMC addresses and port, and the add-on's timings: all come from the
Lipsync Studio installation, so nothing here repeats a default of its own.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

PRODUCT_FILE = Path(__file__).with_name("product.json")


class ProductFileError(RuntimeError):
    """``product.json`` is missing or not one ``lipsync blender-addon`` wrote."""


@dataclass(frozen=True)
class Product:
    """The installation the add-on was written by.

    Attributes
    ----------
    version : Lipsync Studio's version
    command : the ``lipsync`` executable of that installation, or None
    methods, solvers, shape_sets : the choices of ``lipsync convert --method/--solver/--shapes``
    frame_rates : the ``--fps`` values ``lipsync convert`` writes
    defaults : ``method``, ``articulation``, ``beta``, ``solver`` and ``shapes`` by default
    arkit_names : the 52 ARKit blendshape names
    vmc_port, blend_val, blend_apply : the VMC receivers' port and the blendshape addresses
    bake_poll_s, live_poll_s, live_max_datagrams, live_receive_buffer : timings and limits
    """

    version: str
    command: str | None
    methods: tuple[str, ...]
    solvers: tuple[str, ...]
    shape_sets: tuple[str, ...]
    frame_rates: tuple[float, ...]
    defaults: dict[str, Any]
    arkit_names: tuple[str, ...]
    vmc_port: int
    blend_val: str
    blend_apply: str
    bake_poll_s: float
    live_poll_s: float
    live_max_datagrams: int
    live_receive_buffer: int


def read_product(path: Path = PRODUCT_FILE) -> Product:
    """Read ``product.json``; raise ProductFileError saying how to rebuild the add-on."""
    rebuild = "write the add-on again with `lipsync blender-addon -o FILE.zip` and reinstall it"
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as e:
        raise ProductFileError(f"{path} is missing; {rebuild}") from e
    except (OSError, ValueError) as e:
        raise ProductFileError(f"cannot read {path} ({e}); {rebuild}") from e
    if not isinstance(doc, dict) or doc.get("format") != "lipsync-studio.blender-addon":
        raise ProductFileError(f"{path} was not written by `lipsync blender-addon`; {rebuild}")
    try:
        timing, vmc = doc["timing"], doc["vmc"]
        return Product(
            version=str(doc["version"]),
            command=doc["command"],
            methods=tuple(doc["methods"]),
            solvers=tuple(doc["solvers"]),
            shape_sets=tuple(doc["shape_sets"]),
            frame_rates=tuple(float(f) for f in doc["frame_rates"]),
            defaults=dict(doc["defaults"]),
            arkit_names=tuple(doc["arkit_names"]),
            vmc_port=int(vmc["port"]),
            blend_val=str(vmc["blend_val"]),
            blend_apply=str(vmc["blend_apply"]),
            bake_poll_s=float(timing["bake_poll_s"]),
            live_poll_s=float(timing["live_poll_s"]),
            live_max_datagrams=int(timing["live_max_datagrams"]),
            live_receive_buffer=int(timing["live_receive_buffer"]),
        )
    except (KeyError, TypeError, ValueError) as e:
        raise ProductFileError(f"{path} lacks {e} or has it in the wrong form; {rebuild}") from e


PRODUCT = read_product()
