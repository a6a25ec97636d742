"""What the head shaders compute with: the GLSL sources in ``render/shaders`` and the
Blinn-Phong parameters of each material kind."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources


@dataclass(frozen=True)
class Shading:
    """Blinn-Phong parameters of one material kind."""

    specular: float
    shininess: float
    wrap: float
    exposure: float = 1.0
    """Light reaching the surface: below 1 inside the mouth, where the lips shade it."""


SHADING: dict[str, Shading] = {
    "skin": Shading(0.10, 20.0, 0.35),
    "lips": Shading(0.22, 36.0, 0.30),
    "teeth": Shading(0.30, 60.0, 0.15, 0.85),
    "gums": Shading(0.25, 40.0, 0.25, 0.5),
    "tongue": Shading(0.28, 40.0, 0.25, 0.5),
    "mouth": Shading(0.05, 10.0, 0.30, 0.4),
    "sclera": Shading(0.35, 80.0, 0.20),
    "iris": Shading(0.45, 90.0, 0.10),
    "pupil": Shading(0.55, 110.0, 0.0),
    "lashes": Shading(0.02, 8.0, 0.50),
    "brows": Shading(0.02, 8.0, 0.50),
}
"""Shading by material kind; a kind not listed is shaded as skin."""


def shading_of(kind: str) -> Shading:
    """The shading of material ``kind``, or skin's for a kind not in ``SHADING``."""
    return SHADING.get(kind, SHADING["skin"])


def shader_source(name: str) -> str:
    """Text of ``render/shaders/<name>``."""
    return resources.files("lipsync_studio.render").joinpath("shaders", name).read_text("utf-8")


def vertex_shader_source(name: str) -> str:
    """A head vertex shader with the shared lighting code (GLSL has no #include) in front."""
    return "#version 330 core\n" + shader_source("lighting.glsl") + shader_source(name)
