"""Finding and running the real readers installed by packaging/install_readers.sh.

They live in $LIPSYNC_READERS (default /opt/lipsync-readers, where packaging/setup.sh installs
them): bpy-venv/ (Blender 5.0.1 as a module), node/ (npm gltf-validator); pyassimp is in the
project's venv. A missing reader fails the test
with the command that installs it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parent.parent
INSTALL_HINT = (
    "run `bash packaging/install_readers.sh {dir}` (sets up Blender, gltf-validator, pyassimp)"
)


def readers_dir() -> Path:
    return Path(os.environ.get("LIPSYNC_READERS", "/opt/lipsync-readers")).expanduser()


def _missing(what: str) -> None:
    pytest.fail(
        f"{what} is missing from {readers_dir()}; " + INSTALL_HINT.format(dir=readers_dir())
    )


def blender_python() -> Path:
    py = readers_dir() / "bpy-venv" / "bin" / "python"
    if not py.is_file():
        _missing("Blender (bpy-venv with bpy==5.0.1)")
    return py


def blender_dump(kind: str, path: Path, fps: float, frames: list[int]) -> dict[str, Any]:
    """Import ``path`` (fbx or glb) in Blender and return what it read (see blender_dump.py)."""
    proc = subprocess.run(
        [
            str(blender_python()),
            str(HERE / "blender_dump.py"),
            kind,
            str(path),
            f"{fps:g}",
            ",".join(str(f) for f in frames),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("DUMP ")]
    if proc.returncode != 0 or not lines:
        raise AssertionError(
            f"Blender failed to import {path} (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n"
            f"{proc.stderr[-3000:]}"
        )
    result: dict[str, Any] = json.loads(lines[-1][5:])
    return result


def gltf_validate(path: Path) -> dict[str, Any]:
    """The Khronos glTF validator's report on ``path``."""
    modules = readers_dir() / "node" / "node_modules"
    if not (modules / "gltf-validator" / "package.json").is_file():
        _missing("gltf-validator (npm)")
    node = shutil.which("node")
    if node is None:
        pytest.fail(
            "node is not on PATH; install Debian's nodejs ("
            + INSTALL_HINT.format(dir=readers_dir())
            + ")"
        )
    proc = subprocess.run(
        [node, str(HERE / "validate_gltf.cjs"), str(modules), str(path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0:
        raise AssertionError(f"gltf-validator failed on {path}: {proc.stderr[-2000:]}")
    report: dict[str, Any] = json.loads(proc.stdout)
    return report


def pyassimp_module() -> Any:
    try:
        import pyassimp
    except Exception as e:  # pyassimp raises a bare AssimpError when libassimp is missing
        pytest.fail(f"pyassimp cannot be imported ({e}); " + INSTALL_HINT.format(dir=readers_dir()))
    return pyassimp
