"""Heads for the renderer tests: ICT-FaceKit from LIPSYNC_DATA, through the project's loader."""

from __future__ import annotations

from pathlib import Path

from shared_data import require_shared

from lipsync_studio.core.head import Head
from lipsync_studio.data.heads import load_head


def ict_npz_path() -> Path:
    return require_shared("ict_facekit", "ict_facekit_expressions.npz")


def build_ict_head() -> Head:
    """The ICT-FaceKit Head (26,719 vertices, 53 ARKit-named blendshapes); fails if data is missing."""
    ict_npz_path()
    return load_head("ict")
