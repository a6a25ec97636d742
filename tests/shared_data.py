"""Reaching the shared corpora from tests: through LIPSYNC_DATA, failing (never skipping) if absent."""

from __future__ import annotations

from pathlib import Path

import pytest

from lipsync_studio.resources import shared_data_dir


def require_shared(*parts: str) -> Path:
    """A path inside LIPSYNC_DATA; fail with a clear message when it is missing."""
    path = shared_data_dir().joinpath(*parts)
    if not path.exists():
        pytest.fail(
            f"shared data not found at {path}: set LIPSYNC_DATA to the folder holding grid_s1/ and "
            "ict_facekit/ (default: ../shared/data beside the checkout)",
            pytrace=False,
        )
    return path
