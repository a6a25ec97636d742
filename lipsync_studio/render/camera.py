"""An orbit camera framed on a head's face, with the preset views the GUI and CLI offer.

Pure numpy: the GUI maps mouse drags to :meth:`OrbitCamera.orbit`, :meth:`~OrbitCamera.pan` and
:meth:`~OrbitCamera.zoom`; the renderer asks for the matrices of the viewport it draws into.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lipsync_studio.config import RenderConfig
from lipsync_studio.errors import ParameterError

PRESETS: dict[str, tuple[float, float]] = {
    "front": (0.0, 0.0),
    "three_quarter": (35.0, 5.0),
    "profile": (90.0, 0.0),
}
"""Preset views as (yaw, pitch) in degrees; yaw turns the camera to the head's left (+x)."""

_MAX_PITCH = 85.0
_MIN_ZOOM, _MAX_ZOOM = 0.1, 20.0


def perspective(fov_y_degrees: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL projection matrix, (4, 4) float32, row-major (transpose before upload)."""
    f = 1.0 / math.tan(math.radians(fov_y_degrees) / 2.0)
    m = np.zeros((4, 4), dtype=np.float32)
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """View matrix, (4, 4) float32, row-major: world to camera space (looking down -z)."""
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    right = right / np.linalg.norm(right)
    true_up = np.cross(right, forward)
    m = np.eye(4, dtype=np.float32)
    m[0, :3], m[1, :3], m[2, :3] = right, true_up, -forward
    m[:3, 3] = -m[:3, :3] @ eye
    return m


@dataclass
class OrbitCamera:
    """A camera orbiting ``target``, framed so a box of half-size ``half_extent`` fills the view.

    Attributes
    ----------
    target : np.ndarray [shape=(3,)], the point looked at (moved by pan)
    half_extent : np.ndarray [shape=(3,)], half-size of the box to frame (the face)
    yaw, pitch : float, degrees
    zoom : float, 1 frames the box; larger is closer
    fov_degrees : float, vertical field of view
    """

    target: np.ndarray
    half_extent: np.ndarray
    yaw: float = 0.0
    pitch: float = 0.0
    zoom: float = 1.0
    fov_degrees: float = RenderConfig.fov_degrees

    def __post_init__(self) -> None:
        self.target = np.asarray(self.target, dtype=np.float64).reshape(3)
        self.half_extent = np.asarray(self.half_extent, dtype=np.float64).reshape(3)
        self._home = (self.target.copy(), self.yaw, self.pitch, self.zoom)

    @classmethod
    def framing(cls, lower: np.ndarray, upper: np.ndarray, *, fov_degrees: float = RenderConfig.fov_degrees,
                view: str = "front") -> OrbitCamera:
        """A camera framed on the box ``[lower, upper]`` (each (3,)), at preset ``view``."""
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        camera = cls(target=(lo + hi) / 2.0, half_extent=np.maximum((hi - lo) / 2.0, 1e-6),
                     fov_degrees=fov_degrees)
        camera.set_preset(view)
        camera._home = (camera.target.copy(), camera.yaw, camera.pitch, camera.zoom)
        return camera

    def set_preset(self, view: str) -> None:
        """Turn to a preset (``front``, ``three_quarter``, ``profile``); target and zoom stay."""
        if view not in PRESETS:
            raise ParameterError(f"unknown view {view!r}; choose from {', '.join(PRESETS)}")
        self.yaw, self.pitch = PRESETS[view]

    def orbit(self, d_yaw: float, d_pitch: float) -> None:
        """Turn around the target by degrees; pitch stops short of the poles so up stays defined."""
        self.yaw = (self.yaw + d_yaw + 180.0) % 360.0 - 180.0
        self.pitch = float(np.clip(self.pitch + d_pitch, -_MAX_PITCH, _MAX_PITCH))

    def zoom_by(self, factor: float) -> None:
        """Multiply the zoom (``factor`` > 1 moves closer), kept within a sane range."""
        if not (math.isfinite(factor) and factor > 0):
            raise ParameterError(f"zoom factor must be positive, got {factor}")
        self.zoom = float(np.clip(self.zoom * factor, _MIN_ZOOM, _MAX_ZOOM))

    def pan(self, dx: float, dy: float) -> None:
        """Slide the target in the view plane by fractions of the framed height (+x right)."""
        right, up, _ = self._basis()
        scale = 2.0 * float(self.half_extent[1]) / self.zoom
        self.target = self.target + scale * (dx * right + dy * up)

    def reset(self) -> None:
        """Back to the view the camera was framed with."""
        target, self.yaw, self.pitch, self.zoom = self._home
        self.target = target.copy()

    def _basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        yaw, pitch = math.radians(self.yaw), math.radians(self.pitch)
        back = np.array([math.sin(yaw) * math.cos(pitch), math.sin(pitch),
                         math.cos(yaw) * math.cos(pitch)])
        right = np.array([math.cos(yaw), 0.0, -math.sin(yaw)])
        up = np.cross(back, right)
        return right, up, back

    def distance(self, aspect: float) -> float:
        """Eye-to-target distance that fits the framed box in a viewport of ``aspect`` = w / h."""
        tan_half = math.tan(math.radians(self.fov_degrees) / 2.0)
        hx, hy, hz = self.half_extent
        # The box seen from any yaw: its width is at most the diagonal of its x-z footprint.
        yaw = math.radians(self.yaw)
        half_width = abs(hx * math.cos(yaw)) + abs(hz * math.sin(yaw))
        half_depth = abs(hz * math.cos(yaw)) + abs(hx * math.sin(yaw))
        fit = max(hy / tan_half, half_width / (tan_half * aspect))
        # Fit the box's near face, not its centre plane, so nothing spills out of the frame.
        return fit / self.zoom + half_depth

    def eye(self, aspect: float) -> np.ndarray:
        """Camera position in world space, (3,)."""
        return self.target + self.distance(aspect) * self._basis()[2]

    def matrices(self, aspect: float) -> tuple[np.ndarray, np.ndarray]:
        """(view, projection) for a viewport of ``aspect`` = width / height, each (4, 4) float32."""
        _, up, _ = self._basis()
        eye = self.eye(aspect)
        view = look_at(eye, self.target, up)
        dist = self.distance(aspect)
        radius = float(np.linalg.norm(self.half_extent))
        near = max(dist - 4.0 * radius, dist * 0.02)
        far = dist + 4.0 * radius
        return view, perspective(self.fov_degrees, aspect, near, far)

    def project(self, points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """Pixel positions of world ``points`` (P, 3) in a viewport of ``size`` = (w, h).

        Returns
        -------
        np.ndarray [shape=(P, 2), float64], x right and y down from the top-left corner
        """
        width, height = size
        view, projection = self.matrices(width / height)
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        clip = (projection.astype(np.float64) @ view.astype(np.float64)
                @ np.c_[p, np.ones(len(p))].T).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1.0) * 0.5 * width, (1.0 - ndc[:, 1]) * 0.5 * height]
