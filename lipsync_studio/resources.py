"""Where things live: bundled assets, the shared data folder, the user data folder."""

from __future__ import annotations

import os
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def assets_dir() -> Path:
    """The bundled assets: inside the package when installed, ``assets/`` in a checkout."""
    installed = _PACKAGE_DIR / "assets"
    if installed.is_dir():
        return installed
    return _PACKAGE_DIR.parent / "assets"


def asset(*parts: str) -> Path:
    """Path of one bundled asset, e.g. ``asset("models", "default.npz")``."""
    return assets_dir().joinpath(*parts)


def default_model_path() -> Path:
    return asset("models", "grid_s1_default.npz")


def default_head_path() -> Path:
    return asset("heads", "default_head.npz")


def demo_audio_path() -> Path:
    return asset("audio", "demo.wav")


def shared_data_dir() -> Path:
    """The shared corpora: ``$LIPSYNC_DATA``, or ``../shared/data`` beside the checkout."""
    env = os.environ.get("LIPSYNC_DATA")
    if env:
        return Path(env).expanduser()
    return _PACKAGE_DIR.parent.parent / "shared" / "data"


def user_data_dir() -> Path:
    """Per-user writable folder for caches, logs and recordings (created on demand)."""
    import platformdirs

    path = Path(platformdirs.user_data_dir("lipsync-studio", appauthor=False))
    path.mkdir(parents=True, exist_ok=True)
    return path
