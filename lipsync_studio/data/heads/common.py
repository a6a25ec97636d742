"""What every head loader shares: reading an npz without pickle, required keys, landmark
sidecars, and building the :class:`~lipsync_studio.core.head.Head` with canonical dtypes."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from lipsync_studio.core.head import N_LANDMARKS, Head, Material
from lipsync_studio.errors import HeadError


def open_npz(path: Path) -> Mapping[str, np.ndarray]:
    """Every array of the npz at ``path``, read without pickle."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as exc:
        raise HeadError(f"{path}: holds pickled objects or is not an npz ({exc}); re-export it") from exc
    except OSError as exc:
        raise HeadError(f"{path}: cannot read the npz ({exc})") from exc


def require_keys(z: Mapping[str, np.ndarray], keys: Sequence[str], path: Path) -> None:
    """Raise HeadError naming ``path`` and each of ``keys`` that ``z`` lacks."""
    missing = [k for k in keys if k not in z]
    if missing:
        raise HeadError(f"{path}: missing keys {', '.join(missing)}")


def landmarks_json(path: Path, key: str) -> np.ndarray:
    """The 68 landmark vertex indices (68,) int64 stored under ``key`` in the JSON at ``path``."""
    if not path.is_file():
        raise HeadError(
            f"{path} is missing: it must give the {N_LANDMARKS} landmark vertex indices as "
            f'{{"{key}": [{N_LANDMARKS} ints]}}'
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        values = data[key]
        lm = np.asarray(values, dtype=np.int64)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise HeadError(f"{path}: expected a JSON object with {key!r}: [{N_LANDMARKS} ints] ({exc})") from exc
    if lm.shape != (N_LANDMARKS,):
        raise HeadError(f"{path}: {key!r} must hold {N_LANDMARKS} vertex indices, got shape {lm.shape}")
    return lm


def make_head(
    *,
    name: str,
    neutral: np.ndarray,
    triangles: np.ndarray,
    blendshape_names: tuple[str, ...],
    deltas: np.ndarray,
    landmark_vertices: np.ndarray,
    face_material: np.ndarray,
    materials: tuple[Material, ...],
    uv: np.ndarray | None,
    source: str,
    extras: dict[str, object] | None = None,
) -> Head:
    """Build a Head with canonical dtypes; validation failures name the source file."""
    try:
        return Head(
            name=name,
            neutral=np.ascontiguousarray(neutral, dtype=np.float32),
            triangles=np.ascontiguousarray(triangles, dtype=np.int32),
            blendshape_names=blendshape_names,
            deltas=np.ascontiguousarray(deltas, dtype=np.float32),
            landmark_vertices=np.asarray(landmark_vertices, dtype=np.int64).reshape(-1),
            face_material=np.asarray(face_material, dtype=np.int16),
            materials=materials,
            uv=uv,
            source=source,
            extras=dict(extras or {}),
        )
    except HeadError as exc:
        raise HeadError(f"{source}: {exc}; fix or re-export the head") from exc
