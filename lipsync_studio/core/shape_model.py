"""Visual feature models: aligned 68-point landmark shapes or rig features, reduced by PCA.

``ShapeModel`` (landmarks corpora): every shape is aligned to a mean shape by a similarity
transform (generalised Procrustes), then PCA keeps ``n_components`` coefficients y_t (the
paper's visual features). The aligned frame is in image pixels, y pointing down, centred at the
origin, at the corpus's mean size, so PCA coefficients and reconstruction errors are in pixels.

``FeatureModel`` (features corpora, e.g. rig weights): one common scale (or per-channel
standardisation), then PCA.

Both follow scikit-learn conventions: ``__init__`` stores parameters, ``fit`` returns self, and
fitted attributes end in ``_``; ``to_arrays`` and ``from_arrays`` store and restore them, as
every fitted part of a model does.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from lipsync_studio.errors import ParameterError

N_LANDMARKS = 68
MOUTH = np.arange(48, 68)
INNER_LIP_TOP = np.array([61, 62, 63])
INNER_LIP_BOTTOM = np.array([67, 66, 65])
"""The inner lip's upper points and, in the same order, the lower points facing them."""
EYE_OUTER_RIGHT, EYE_OUTER_LEFT = 36, 45


def similarity_align(shapes: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Align each shape to ``target`` by the least-squares similarity transform (no reflection).

    Parameters
    ----------
    shapes : np.ndarray [shape=(T, P, 2)]
    target : np.ndarray [shape=(P, 2)], centred at the origin

    Returns
    -------
    np.ndarray [shape=(T, P, 2)]
    """
    centred = shapes - shapes.mean(axis=1, keepdims=True)
    # For 2-D similarity, with complex numbers z: the optimum is a = <z, t> / <z, z>.
    z = centred[..., 0] + 1j * centred[..., 1]
    t = target[:, 0] + 1j * target[:, 1]
    a = (np.conj(z) @ t) / np.maximum(np.sum(np.abs(z) ** 2, axis=1), 1e-12)
    aligned = z * a[:, None]
    return np.stack([aligned.real, aligned.imag], axis=-1)


def interocular_distance(shapes: np.ndarray) -> np.ndarray:
    """Distance between the outer eye corners (points 36 and 45), [shape=(T, 68, 2)] -> (T,)."""
    return np.linalg.norm(shapes[:, EYE_OUTER_LEFT] - shapes[:, EYE_OUTER_RIGHT], axis=-1)


def inner_lip_gap(shapes: np.ndarray) -> np.ndarray:
    """The inner-lip opening over the inter-ocular distance, [shape=(T, 68, 2)] -> (T,).

    The opening is the mean distance of the inner lip's upper points 61-63 from the lower points
    67-65 facing them; over the inter-ocular distance it does not depend on the face's size,
    position or rotation.
    """
    gap = np.linalg.norm(shapes[:, INNER_LIP_BOTTOM] - shapes[:, INNER_LIP_TOP], axis=-1).mean(axis=1)
    return gap / interocular_distance(shapes)


class _PCA:
    """PCA by SVD, mean-centred; components_ is (K, D)."""

    def _fit_pca(self, data: np.ndarray, n_components: int) -> None:
        k = min(n_components, data.shape[1], data.shape[0])
        self.data_mean_ = data.mean(axis=0)
        _, sv, vt = np.linalg.svd(data - self.data_mean_, full_matrices=False)
        self.components_ = vt[:k]
        var = sv**2 / max(data.shape[0] - 1, 1)
        self.explained_variance_ = var[:k]
        self.explained_variance_ratio_ = var[:k] / var.sum()
        self.n_components_ = k

    def _project(self, data: np.ndarray) -> np.ndarray:
        return (data - self.data_mean_) @ self.components_.T

    def _reconstruct(self, y: np.ndarray) -> np.ndarray:
        return y @ self.components_ + self.data_mean_


class ShapeModel(_PCA):
    """Procrustes alignment + PCA of 68-point landmark shapes, speaker by speaker.

    Every shape is aligned to one mean shape by a similarity transform. Each speaker's shapes
    are then taken about that speaker's own mean aligned shape, their face, and PCA of this
    motion keeps ``n_components`` coefficients y_t (the paper's visual features): the PCA
    describes articulation, not identity. A shape is its face plus the motion,
    s_t = face + C^T y_t. The model's own face (``data_mean_``) is its first speaker's, and
    ``with_face`` gives the same model on another speaker's face. With one speaker this is the
    paper's PCA of aligned shapes.

    Parameters
    ----------
    n_components : int
        Number of PCA coefficients (10 in the paper).
    n_iter : int
        Generalised Procrustes iterations.
    """

    kind = "landmarks"

    def __init__(self, n_components: int = 10, *, n_iter: int = 5) -> None:
        self.n_components = n_components
        self.n_iter = n_iter

    def fit(self, shapes: np.ndarray, *, speakers: np.ndarray | None = None) -> ShapeModel:
        """Fit the mean shape, the faces and the PCA of motion.

        Parameters
        ----------
        shapes : np.ndarray [shape=(T, 68, 2)], finite, image pixels
        speakers : np.ndarray [shape=(T,), int] or None
            Which speaker each shape is of, 0 for the model's own (first) speaker; None: one.
        """
        shapes = self._check(shapes)
        labels = np.zeros(len(shapes), dtype=np.int64) if speakers is None else np.asarray(speakers)
        if labels.shape != (len(shapes),) or labels.min() != 0:
            raise ParameterError("speakers must label every shape, the model's own speaker as 0")
        centred = shapes - shapes.mean(axis=1, keepdims=True)
        size = np.sqrt((centred**2).sum(axis=(1, 2))).mean()
        mean = centred[0]
        for _ in range(self.n_iter):
            aligned = similarity_align(shapes, mean)
            mean = aligned.mean(axis=0)
            mean = mean - mean.mean(axis=0)
            mean *= size / np.sqrt((mean**2).sum())
        self.mean_shape_ = mean
        aligned = similarity_align(shapes, mean).reshape(len(shapes), -1)
        faces = np.stack([aligned[labels == k].mean(axis=0) for k in range(int(labels.max()) + 1)])
        if len(faces) == 1:
            self._fit_pca(aligned, self.n_components)
        else:
            # Each speaker's motion about their face, on the first speaker's face: the PCA's mean
            # is that face, and its components span motion only.
            self._fit_pca(aligned - faces[labels] + faces[0], self.n_components)
        self.faces_ = faces.reshape(-1, N_LANDMARKS, 2)
        return self

    def _check(self, shapes: np.ndarray) -> np.ndarray:
        shapes = np.asarray(shapes, dtype=np.float64)
        if shapes.ndim != 3 or shapes.shape[1:] != (N_LANDMARKS, 2):
            raise ParameterError(f"landmark shapes must be (T, 68, 2), got {shapes.shape}")
        if not np.all(np.isfinite(shapes)):
            raise ParameterError("landmark shapes hold NaN; drop those frames first")
        return shapes

    @property
    def face_(self) -> np.ndarray:
        """The face shapes are built on: the mean aligned shape of a speaker, [shape=(68, 2)]."""
        return np.asarray(self.data_mean_.reshape(N_LANDMARKS, 2))

    def with_face(self, face: np.ndarray) -> ShapeModel:
        """This model on another speaker's face (their mean aligned shape, [shape=(68, 2)]):
        the same alignment and components, so the same coefficients are the same motion."""
        face = np.asarray(face, dtype=np.float64)
        if face.shape != (N_LANDMARKS, 2) or not np.all(np.isfinite(face)):
            raise ParameterError(f"a face must be a finite (68, 2) shape, got {face.shape}")
        other = ShapeModel.from_arrays(self.to_arrays())
        other.data_mean_ = face.reshape(-1)
        return other

    def align(self, shapes: np.ndarray) -> np.ndarray:
        """Shapes in the aligned frame, [shape=(T, 68, 2)]."""
        return similarity_align(self._check(shapes), self.mean_shape_)

    def transform(self, shapes: np.ndarray) -> np.ndarray:
        """PCA coefficients y_t of raw shapes about this model's face, [shape=(T, 68, 2)] ->
        [shape=(T, K)]."""
        return self._project(self.align(shapes).reshape(len(shapes), -1))

    def inverse_transform(self, y: np.ndarray) -> np.ndarray:
        """Aligned-frame shapes s_t = face + C^T y_t, [shape=(T, K)] -> [shape=(T, 68, 2)]."""
        return self._reconstruct(np.atleast_2d(y)).reshape(-1, N_LANDMARKS, 2)

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {
            "mean_shape": self.mean_shape_,
            "data_mean": self.data_mean_,
            "components": self.components_,
            "explained_variance": self.explained_variance_,
            "explained_variance_ratio": self.explained_variance_ratio_,
        }
        if hasattr(self, "faces_"):
            out["faces"] = self.faces_
        return out

    @classmethod
    def from_arrays(cls, params: Mapping[str, np.ndarray]) -> ShapeModel:
        model = cls(int(params["components"].shape[0]))
        model.mean_shape_ = params["mean_shape"]
        model.data_mean_ = params["data_mean"]
        model.components_ = params["components"]
        model.explained_variance_ = params["explained_variance"]
        model.explained_variance_ratio_ = params["explained_variance_ratio"]
        model.n_components_ = int(model.components_.shape[0])
        # Models from before speaker-normalised training had one speaker, whose face is the mean.
        model.faces_ = np.asarray(params.get("faces", model.data_mean_.reshape(1, N_LANDMARKS, 2)))
        return model


FEATURE_SCALINGS: tuple[str, ...] = ("common", "channel")
"""How ``FeatureModel`` scales channels before PCA (see its docstring)."""


class FeatureModel(_PCA):
    """Scaling + PCA of generic visual features (e.g. rig weights).

    Parameters
    ----------
    n_components : int
        Kept coefficients; fewer when the feature dimension D is small.
    scaling : "common" or "channel"
        "common" divides every channel by one scale, the root mean channel variance, so PCA
        weighs channels by how far they actually move. Rig weights share one unit (0 to 1),
        and a capture's channels of eyes, brows and tongue that barely move, or move only in
        rare spikes, stay small. "channel" standardises each channel to unit variance, for
        features in mixed units; it blows a channel of rounding noise up to the size of the
        jaw, and on rig captures its PCA is taken up by such channels (FACEGOOD: held-out
        RMSE within 2 % of the training mean's).
    channels : np.ndarray [shape=(D,), bool] or None
        The channels PCA spans (the paper's PCA over the mouth only); the others are held at
        rest, their median, whatever the coefficients (None: every channel).
    """

    kind = "features"

    def __init__(
        self, n_components: int = 10, *, scaling: str = "common", channels: np.ndarray | None = None
    ) -> None:
        self.n_components = n_components
        self.scaling = scaling
        self.channels = channels

    def fit(self, features: np.ndarray) -> FeatureModel:
        """Fit on features [shape=(T, D)]."""
        if self.scaling not in FEATURE_SCALINGS:
            raise ParameterError(
                f"unknown feature scaling {self.scaling!r}; choose from {', '.join(FEATURE_SCALINGS)}"
            )
        features = self._check(features)
        spanned = np.ones(features.shape[1], dtype=bool) if self.channels is None else self.channels
        spanned = np.asarray(spanned, dtype=bool)
        if spanned.shape != (features.shape[1],) or not spanned.any():
            raise ParameterError(
                f"channels must be a (D,) = ({features.shape[1]},) mask selecting at least one channel"
            )
        std = features.std(axis=0)
        # A channel outside the PCA has zero loadings, so the reconstruction gives it its
        # feature_mean_, which for those channels is their rest value.
        self.feature_mean_ = np.where(spanned, features.mean(axis=0), np.median(features, axis=0))
        if self.scaling == "channel":
            self.feature_scale_ = np.where(std > 1e-12, std, 1.0)
        else:
            common = float(np.sqrt(np.mean(std[spanned] ** 2)))
            self.feature_scale_ = np.full_like(std, common if common > 1e-12 else 1.0)
        scaled = (features - self.feature_mean_) / self.feature_scale_
        scaled[:, ~spanned] = 0.0
        self._fit_pca(scaled, self.n_components)
        self.channels_ = spanned
        return self

    def _check(self, features: np.ndarray) -> np.ndarray:
        features = np.asarray(features, dtype=np.float64)
        if features.ndim != 2:
            raise ParameterError(f"features must be (T, D), got {features.shape}")
        if not np.all(np.isfinite(features)):
            raise ParameterError("features hold NaN; drop those frames first")
        return features

    def transform(self, features: np.ndarray) -> np.ndarray:
        """[shape=(T, D)] -> [shape=(T, K)]."""
        return self._project((self._check(features) - self.feature_mean_) / self.feature_scale_)

    def inverse_transform(self, y: np.ndarray) -> np.ndarray:
        """[shape=(T, K)] -> [shape=(T, D)]."""
        return self._reconstruct(np.atleast_2d(y)) * self.feature_scale_ + self.feature_mean_

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "feature_mean": self.feature_mean_,
            "feature_scale": self.feature_scale_,
            "data_mean": self.data_mean_,
            "components": self.components_,
            "explained_variance": self.explained_variance_,
            "explained_variance_ratio": self.explained_variance_ratio_,
        }

    @classmethod
    def from_arrays(cls, params: Mapping[str, np.ndarray]) -> FeatureModel:
        model = cls(int(params["components"].shape[0]))
        for key in (
            "feature_mean",
            "feature_scale",
            "data_mean",
            "components",
            "explained_variance",
            "explained_variance_ratio",
        ):
            setattr(model, key + "_", params[key])
        model.n_components_ = int(model.components_.shape[0])
        return model


FACE_REGION_PREFIXES: tuple[str, ...] = ("eye", "brow", "cheek", "nose", "tongue", "tooth", "teeth")
"""Name prefixes (any case) of a face rig's channels outside the mouth and jaw."""


def mouth_channels(names: Sequence[str], choice: str = "auto") -> np.ndarray | None:
    """The channels a features model's PCA spans, as a (D,) mask, or None for all of them.

    "mouth": the jaw and mouth channels (names starting with ``config.MOUTH_PREFIXES``);
    "all": every channel; "auto": the mouth when the names are a whole face rig's (mouth or
    jaw channels beside eye, brow, cheek, nose or tongue ones: ARKit, FACEGOOD), else all,
    so a corpus of a few speech features keeps them all.
    """
    from lipsync_studio.config import MOUTH_PREFIXES

    if choice not in ("auto", "all", "mouth"):
        raise ParameterError(f"unknown feature channels {choice!r}; choose from auto, all, mouth")
    folded = [n.lower() for n in names]
    mouth = np.array([n.startswith(MOUTH_PREFIXES) for n in folded], dtype=bool)
    other_face = any(n.startswith(FACE_REGION_PREFIXES) for n in folded)
    if choice == "all":
        return None
    if not mouth.any():
        if choice == "mouth":
            raise ParameterError("no channel is named for the jaw or mouth (jaw*, mouth*); use all channels")
        return None
    if choice == "mouth" or other_face:
        return mouth
    return None
