"""The 2-D key shapes K of section 3.2: a 3-D head's blendshapes seen as landmark motion.

The paper transfers each 3-D blendshape to the 68-point shape of the speaker's neutral face and
assumes the 2-D key shapes share the blendshape weights (section 3.2, before eq. 12). We make the
transfer with a frontal orthographic camera and a similarity transform:

1. project the head's 68 landmark vertices, ``(x, y, z) -> (x, -y)``: heads have +y up and the
   face looking down +z, while the speaker's shapes are image pixels with y pointing down;
2. fit a similarity transform (Umeyama, no reflection) taking the projected head neutral onto
   the speaker's neutral ``s_neutral``;
3. K_j is the transformed projection of ``neutral + delta_j`` minus that of ``neutral``.

This is the *delta form* of eq. 12: ``s_t - s_neutral ~= sum_j b_j K_j``.

Units. The speaker's shapes live in the aligned frame of the shape model: image pixels at the
corpus's mean size (an inter-ocular distance of about 40-50 px for GRID). K carries the same
units, so ``||K_j||^2`` is in px^2 and is what the ridge weight beta of eq. 12 competes with:
on its own, weight j is shrunk by ``||K_j||^2 / (||K_j||^2 + beta)``. With ICT-FaceKit at GRID
scale, jawOpen has ``||K_j||^2`` of several thousand px^2 (beta = 10 barely touches it), while
blendshapes that move landmarks by a pixel or two (eyeSquint, cheekSquint) have ``||K_j||^2``
below 10 and are damped by more than half. Rescaling the frame by a factor c multiplies every
``||K_j||^2`` by c^2, so the equivalent beta becomes ``c^2 * beta``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lipsync_studio.errors import ParameterError

N_LANDMARKS = 68
ACTIVE_RELATIVE_THRESHOLD = 1e-3
"""A key shape takes part if ``||K_j|| > ACTIVE_RELATIVE_THRESHOLD * max_j ||K_j||``."""


@dataclass(frozen=True)
class SimilarityTransform:
    """``p -> scale * rotation @ p + translation`` on 2-D points.

    Attributes
    ----------
    scale : float, > 0
    rotation : np.ndarray [shape=(2, 2)], orthogonal with determinant +1
    translation : np.ndarray [shape=(2,)]
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform points (..., 2) -> (..., 2)."""
        p = np.asarray(points, dtype=np.float64)
        return self.scale * (p @ self.rotation.T) + self.translation

    def apply_linear(self, vectors: np.ndarray) -> np.ndarray:
        """Transform displacements (..., 2) -> (..., 2): scale and rotation, no translation."""
        return self.scale * (np.asarray(vectors, dtype=np.float64) @ self.rotation.T)


@dataclass(frozen=True)
class KeyShapes:
    """The key shapes of one head aligned to one speaker (section 3.2, eq. 12 in delta form).

    Attributes
    ----------
    K : np.ndarray [shape=(136, J)], column j is key shape j flattened as
        ``[x0, y0, x1, y1, ...]``, in aligned-frame pixels, y down; zero where not ``active``
    transform : SimilarityTransform, projected head coordinates (cm) -> aligned frame (px)
    active : np.ndarray [shape=(J,), bool], key shapes that move landmarks
    projected_neutral : np.ndarray [shape=(68, 2)], the head's neutral in the speaker frame
    """

    K: np.ndarray
    transform: SimilarityTransform
    active: np.ndarray
    projected_neutral: np.ndarray

    @property
    def n_blendshapes(self) -> int:
        return int(self.K.shape[1])

    @property
    def column_norms_sq(self) -> np.ndarray:
        """``||K_j||^2`` (J,) in px^2: the scale that beta of eq. 12 is compared with."""
        return np.einsum("ij,ij->j", self.K, self.K)

    def shape_delta(self, weights: np.ndarray) -> np.ndarray:
        """``sum_j b_j K_j`` as a shape delta (68, 2) for weights (J,)."""
        return (self.K @ np.asarray(weights, dtype=np.float64)).reshape(N_LANDMARKS, 2)


def project_frontal(points_3d: np.ndarray) -> np.ndarray:
    """Frontal orthographic projection ``(x, y, z) -> (x, -y)``, (..., 3) -> (..., 2).

    The head has +y up; flipping y gives image coordinates with y pointing down.
    """
    p = np.asarray(points_3d, dtype=np.float64)
    return np.stack([p[..., 0], -p[..., 1]], axis=-1)


def fit_similarity(source: np.ndarray, target: np.ndarray) -> SimilarityTransform:
    """Least-squares similarity transform taking ``source`` onto ``target`` (Umeyama 1991).

    Minimises ``sum_i ||scale * R @ source_i + t - target_i||^2`` over a proper rotation R
    (no reflection), a scale > 0 and a translation t.

    Parameters
    ----------
    source, target : np.ndarray [shape=(n, 2)], corresponding points, n >= 2

    Returns
    -------
    SimilarityTransform
    """
    src = np.asarray(source, dtype=np.float64)
    dst = np.asarray(target, dtype=np.float64)
    if src.ndim != 2 or src.shape[1] != 2 or src.shape != dst.shape or src.shape[0] < 2:
        raise ParameterError(
            f"fit_similarity needs two (n, 2) point sets of the same size, n >= 2; "
            f"got {src.shape} and {dst.shape}"
        )
    if not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        raise ParameterError("fit_similarity got non-finite points; drop NaN landmark rows first")
    mu_src = src.mean(axis=0)
    mu_dst = dst.mean(axis=0)
    a = src - mu_src
    b = dst - mu_dst
    var_src = float(np.sum(a * a)) / src.shape[0]
    if var_src <= 0.0:
        raise ParameterError("fit_similarity: the source points all coincide; no scale can be fitted")
    cov = (b.T @ a) / src.shape[0]
    u, sing, vt = np.linalg.svd(cov)
    # The sign fix keeps a proper rotation when the best orthogonal map would be a reflection.
    sign = np.ones(2)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[-1] = -1.0
    rotation = (u * sign) @ vt
    scale = float(np.sum(sing * sign)) / var_src
    if scale <= 0.0:
        raise ParameterError("fit_similarity: the point sets do not correspond (non-positive scale)")
    translation = mu_dst - scale * (rotation @ mu_src)
    return SimilarityTransform(scale=scale, rotation=rotation, translation=translation)


def active_key_shapes(K: np.ndarray, *, relative_threshold: float = ACTIVE_RELATIVE_THRESHOLD) -> np.ndarray:
    """Mask (J,) of key shapes whose norm exceeds ``relative_threshold`` times the largest.

    Parameters
    ----------
    K : np.ndarray [shape=(136, J)]
    relative_threshold : float, in [0, 1)
    """
    norms = np.linalg.norm(np.asarray(K, dtype=np.float64), axis=0)
    top = float(norms.max()) if norms.size else 0.0
    if top <= 0.0:
        return np.zeros(norms.shape, dtype=bool)
    return np.asarray(norms > relative_threshold * top)


def key_shapes(
    head_neutral: np.ndarray,
    head_deltas: np.ndarray,
    speaker_neutral: np.ndarray,
    *,
    relative_threshold: float = ACTIVE_RELATIVE_THRESHOLD,
) -> KeyShapes:
    """Build the 2-D key shapes K of a head for a speaker (section 3.2, delta form of eq. 12).

    Parameters
    ----------
    head_neutral : np.ndarray [shape=(68, 3)], the head's landmark vertices at rest,
        +y up, face looking down +z (centimetres for the bundled heads)
    head_deltas : np.ndarray [shape=(J, 68, 3)], each blendshape's landmark displacement at weight 1
    speaker_neutral : np.ndarray [shape=(68, 2)], the speaker's lips-closed rest shape in the
        aligned frame (pixels, y down)
    relative_threshold : float, key shapes with ``||K_j||`` at or below this fraction of the
        largest are inactive and their columns are set to zero

    Returns
    -------
    KeyShapes
        ``K`` (136, J) in aligned-frame pixels with ``s_t - s_neutral ~= K @ b``.
    """
    neutral = np.asarray(head_neutral, dtype=np.float64)
    deltas = np.asarray(head_deltas, dtype=np.float64)
    speaker = np.asarray(speaker_neutral, dtype=np.float64)
    if neutral.shape != (N_LANDMARKS, 3):
        raise ParameterError(f"head_neutral must be (68, 3) landmark vertices, got {neutral.shape}")
    if deltas.ndim != 3 or deltas.shape[1:] != (N_LANDMARKS, 3):
        raise ParameterError(f"head_deltas must be (J, 68, 3), got {deltas.shape}")
    if speaker.shape != (N_LANDMARKS, 2):
        raise ParameterError(f"speaker_neutral must be (68, 2) in the aligned frame, got {speaker.shape}")
    if not (np.all(np.isfinite(neutral)) and np.all(np.isfinite(deltas))):
        raise ParameterError("the head's landmark vertices or deltas are not finite; check the head file")
    if not np.all(np.isfinite(speaker)):
        raise ParameterError("speaker_neutral has NaN or infinite points; check the model's neutral shape")
    if not 0.0 <= relative_threshold < 1.0:
        raise ParameterError(f"relative_threshold must be in [0, 1), got {relative_threshold}")

    projected = project_frontal(neutral)
    transform = fit_similarity(projected, speaker)
    # The translation cancels in the delta form, so K is the linear part applied to the deltas.
    moved = transform.apply_linear(project_frontal(deltas))
    K = moved.reshape(deltas.shape[0], 2 * N_LANDMARKS).T.copy()
    active = active_key_shapes(K, relative_threshold=relative_threshold)
    K[:, ~active] = 0.0
    return KeyShapes(
        K=K,
        transform=transform,
        active=active,
        projected_neutral=transform.apply(projected),
    )
