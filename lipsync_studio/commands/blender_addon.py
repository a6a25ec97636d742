"""`lipsync blender-addon -o FILE.zip`: write the Blender add-on.

The zip holds one package, ``lipsync_studio_blender`` (its source is package data in
``lipsync_studio/blender_addon/``), which installs both as a legacy add-on (its ``bl_info``) and
as a Blender 4.2+ extension (its ``blender_manifest.toml``). Blender's own Python has none of
our dependencies, so the add-on never imports ``lipsync_studio``: it runs this installation's
``lipsync`` command and reads the JSON track that ``lipsync convert`` writes. The
``product.json`` written into the zip tells it where that command was when the zip was made,
what ``lipsync convert`` offers (methods, solvers, shape sets, frame rates and their defaults),
the ARKit names channels are matched through, the VMC port, and the add-on's timings.
"""

from __future__ import annotations

import argparse
import json
import sys
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any, BinaryIO

from lipsync_studio import __version__

ADDON_PACKAGE = "lipsync_studio_blender"
"""The one package inside the zip, and the extension's id."""

PRODUCT_FILE = "product.json"


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "blender-addon",
        help="write the Blender add-on (bake speech onto shape keys, drive them live over VMC)",
        description="Write the Lipsync Studio add-on for Blender 4.2 and later as a zip: install it "
        "with Edit > Preferences > Add-ons > Install from Disk (or drop it on Blender as an extension).",
    )
    p.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.zip", help="zip to write")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from lipsync_studio.errors import ParameterError

    out = Path(args.output)
    if out.suffix.lower() != ".zip":
        raise ParameterError(f"{out}: the add-on is a .zip file; give -o NAME.zip")
    if out.is_dir():
        raise ParameterError(f"{out} is a folder; give the zip file's name, e.g. -o {out / 'lipsync.zip'}")
    command = installed_command()
    path = write_addon(out, command=command)
    print(f"wrote {path.resolve()}")
    where = str(command) if command else "on PATH (this installation's own command was not found)"
    print(
        f"install it in Blender 4.2+ with Edit > Preferences > Add-ons > Install from Disk; it runs "
        f"`lipsync` {where}",
        file=sys.stderr,
    )
    return 0


def addon_source() -> Path:
    """The add-on package's source folder (in a checkout, a wheel or the frozen app)."""
    return Path(__file__).resolve().parent.parent / "blender_addon" / ADDON_PACKAGE


def installed_command() -> Path | None:
    """This installation's ``lipsync`` executable: beside the interpreter in a venv (``bin/`` or
    ``Scripts/``), beside the frozen app's executables; None when there is none."""
    name = "lipsync.exe" if sys.platform == "win32" else "lipsync"
    for folder in (Path(sys.executable).parent, Path(sys.executable).resolve().parent):
        if (folder / name).is_file():
            return folder / name
    return None


def product_description(command: Path | None) -> dict[str, Any]:
    """What the add-on needs to know about this installation (written as ``product.json``)."""
    from lipsync_studio.config import (
        EXPORT_FPS,
        METHODS,
        SHAPE_SETS,
        SOLVERS,
        BlenderAddonConfig,
        ConvertConfig,
        SolverConfig,
    )
    from lipsync_studio.io.export.name_map import ARKIT_52
    from lipsync_studio.io.live_out.target import DEFAULT_PORTS
    from lipsync_studio.io.live_out.vmc import BLEND_APPLY, BLEND_VAL

    convert, solver = ConvertConfig(), SolverConfig()
    return {
        "format": "lipsync-studio.blender-addon",
        "version": __version__,
        "command": str(command) if command else None,
        "methods": list(METHODS),
        "solvers": list(SOLVERS),
        "shape_sets": list(SHAPE_SETS),
        "frame_rates": list(EXPORT_FPS),
        "defaults": {
            "method": convert.method,
            "articulation": convert.articulation,
            "beta": solver.beta,
            "solver": solver.solver,
            "shapes": solver.shapes,
        },
        "arkit_names": list(ARKIT_52),
        "vmc": {"port": DEFAULT_PORTS["vmc"], "blend_val": BLEND_VAL, "blend_apply": BLEND_APPLY},
        "timing": asdict(BlenderAddonConfig()),
    }


def addon_files() -> list[Path]:
    """The source files that go into the zip, sorted (no caches, no compiled files)."""
    root = addon_source()
    return sorted(
        p
        for p in root.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo")
    )


def write_addon(path: str | Path, *, command: Path | None) -> Path:
    """Write the add-on zip: ``lipsync_studio_blender/`` with its source and ``product.json``.

    Parameters
    ----------
    path : the zip to write (atomically)
    command : the ``lipsync`` executable the add-on runs when none is set in its preferences
        and none is on PATH, or None

    Returns
    -------
    Path, the zip written
    """
    from lipsync_studio.errors import ExportError
    from lipsync_studio.io.atomic import atomic_write

    root = addon_source()
    files = addon_files()
    if not (root / "__init__.py").is_file() or not (root / "blender_manifest.toml").is_file():
        raise ExportError(f"the Blender add-on's source is missing from {root}; reinstall Lipsync Studio")
    product = json.dumps(product_description(command), indent=1) + "\n"

    def produce(fh: BinaryIO) -> None:
        with zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as z:
            for file in files:
                z.write(file, f"{ADDON_PACKAGE}/{file.relative_to(root).as_posix()}")
            z.writestr(f"{ADDON_PACKAGE}/{PRODUCT_FILE}", product)

    return atomic_write(path, produce)
