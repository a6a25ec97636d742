"""The audio-visual model: everything conversion needs, without its training.

It holds the MFCC settings, the standardisation of x (MFCCs) and y (visual PCA coefficients),
the visual model (``ShapeModel`` or ``FeatureModel``) with the speaker's neutral, and the GMMs
of each method: conventional (eq. 1-5), auxiliary + principal per L (eq. 6-11), trajectory.
GMMs work on standardised x and y; ``convert`` returns unstandardised PCA coefficients.
Training is in ``core.training``; files are read and written by ``io.model_file``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lipsync_studio.config import METHODS, PAPER_FRONT_END, FeatureConfig
from lipsync_studio.core.context import AcousticContext
from lipsync_studio.core.conversion import (
    ProposedConverter,
    StreamingConventional,
    StreamingProposed,
    TrajectoryConverter,
)
from lipsync_studio.core.features import RunningCMVN
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.shape_model import FeatureModel, ShapeModel
from lipsync_studio.errors import ModelFileError, ParameterError

MODEL_FORMAT = "lipsync-studio.model"
MODEL_VERSION = 1


def variance_scale_key(method: str, history: int) -> str:
    """Which ``variance_scales`` entry a method uses: one per L for the proposed method."""
    return f"proposed_L{history}" if method == "proposed" else method


CONVERT_CHUNK = 30000
"""Frames (5 minutes) converted at a time by the causal methods, bounding memory on long inputs."""


@dataclass
class Standardiser:
    """z = (v - mean) / scale, per dimension."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, data: np.ndarray) -> Standardiser:
        std = data.std(axis=0)
        return cls(data.mean(axis=0), np.where(std > 1e-12, std, 1.0))

    def __call__(self, data: np.ndarray) -> np.ndarray:
        return (data - self.mean) / self.scale

    def inverse(self, data: np.ndarray) -> np.ndarray:
        return data * self.scale + self.mean


@dataclass
class AudioVisualModel:
    """Everything conversion needs, trained by ``train_model`` or read from a model file."""

    feature_config: FeatureConfig
    kind: str
    visual_model: ShapeModel | FeatureModel
    x_norm: Standardiser
    x_clip: tuple[np.ndarray, np.ndarray]
    y_norm: Standardiser
    neutral: np.ndarray
    history: int
    conventional: JointGMM | None = None
    proposed: ProposedConverter | None = None
    trajectory: TrajectoryConverter | None = None
    cmvn_prior_variance: np.ndarray | None = None
    context: AcousticContext | None = None
    variance_scales: dict[str, np.ndarray] = field(default_factory=dict)
    feature_names: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)
    source_transform: np.ndarray | None = None
    """W = [A b], [shape=(dx, dx + 1)]: a voice calibration's x' = A x + b of the standardised
    source features (``core.adapt.fit_source_transform``), or None."""

    @property
    def methods(self) -> tuple[str, ...]:
        have = {
            "conventional": self.conventional is not None,
            "proposed": self.proposed is not None,
            "trajectory": self.trajectory is not None,
        }
        return tuple(m for m in METHODS if have[m])

    @property
    def histories(self) -> tuple[int, ...]:
        return self.proposed.histories if self.proposed else ()

    def standardise_x(self, features: np.ndarray) -> np.ndarray:
        """Standardised, range-clipped front-end features, frame by frame, [shape=(T, dx)]:
        with a voice calibration's ``source_transform`` applied before the clip."""
        lo, hi = self.x_clip
        x = self.x_norm(np.asarray(features, dtype=np.float64))
        if self.source_transform is not None:
            w = self.source_transform
            x = x @ w[:, :-1].T + w[:, -1]
        return np.clip(x, lo, hi)

    def normaliser(self) -> RunningCMVN | None:
        """A fresh causal feature normaliser of this model's front end, or None (the paper's)."""
        if self.feature_config.normalisation == "none":
            return None
        if self.cmvn_prior_variance is None:
            raise ModelFileError("this model's front end normalises features but holds no prior variance")
        return RunningCMVN(self.feature_config, self.cmvn_prior_variance)

    def front_end(self, mfcc: np.ndarray) -> np.ndarray:
        """One sequence of raw MFCCs [shape=(T, 13)], normalised from its first frame and, with
        acoustic context, stacked and projected: [shape=(T, dx)], before standardisation."""
        x = np.asarray(mfcc, dtype=np.float64)
        normaliser = self.normaliser()
        x = normaliser(x) if normaliser is not None else x
        return self.context(x) if self.context is not None else x

    def source_features(self, mfcc: np.ndarray) -> np.ndarray:
        """x_t as the GMMs see it: ``front_end`` standardised and clipped, [shape=(T, dx)]
        (dx = 13, or ``context_dims`` with acoustic context)."""
        return self.standardise_x(self.front_end(mfcc))

    def _require(self, method: str) -> None:
        if method not in METHODS:
            raise ParameterError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
        if method not in self.methods:
            raise ParameterError(
                f"this model has no {method} GMM (it has {', '.join(self.methods)}); "
                f"train one with `lipsync train ... --methods {method}`"
            )

    def articulation_gain(self, method: str, history: int | None, amount: float) -> np.ndarray | None:
        """g_d = 1 + amount (a_d - 1) of the articulation post-filter, [shape=(K,)], or None at 0.

        a_d (``variance_scales``) is sqrt(var of the truth / var of the conversion), per PCA
        coefficient, measured on the training utterances for each method (and L); ``amount``
        0 leaves the conversion as it is, 1 gives it the truth's variance.
        """
        if not 0.0 <= amount <= 1.0:
            raise ParameterError(f"articulation must be between 0 and 1, got {amount}")
        if amount == 0.0:
            return None
        key = variance_scale_key(method, history or self.history)
        scales = self.variance_scales.get(key)
        if scales is None and method == "proposed":
            scales = self.variance_scales.get(variance_scale_key(method, self.history))
        if scales is None:
            raise ParameterError(
                f"this model has no articulation scales for {key} (it was trained before they "
                "existed); retrain it with `lipsync train`, or set articulation to 0"
            )
        return np.asarray(1.0 + amount * (scales - 1.0))

    def convert(
        self,
        mfcc: np.ndarray,
        method: str = "proposed",
        history: int | None = None,
        *,
        articulation: float = 0.0,
    ) -> np.ndarray:
        """Convert one utterance's MFCCs to visual PCA coefficients.

        Parameters
        ----------
        mfcc : np.ndarray [shape=(T, 13)], raw MFCCs from ``MFCCExtractor``
        method : "conventional" (eq. 3), "proposed" (eq. 9, 11) or "trajectory" (MLPG)
        history : L for the proposed method (default: the model's)
        articulation : 0..1, the variance-scaling post-filter y' = mu + g (y - mu) with
            g from ``articulation_gain`` and mu the training mean (frame by frame: causal)

        Returns
        -------
        np.ndarray [shape=(T, K)]
        """
        self._require(method)
        gain = self.articulation_gain(method, history, articulation)
        x = self.source_features(mfcc)
        if x.shape[0] == 0:
            return np.zeros((0, self.visual_model.n_components_))
        if method != "trajectory" and x.shape[0] > CONVERT_CHUNK:
            y = self._convert_in_chunks(x, method, history or self.history)
        else:
            y = self.y_norm.inverse(self._convert_standardised(x, method, history))
        return y if gain is None else self.y_norm.mean + gain * (y - self.y_norm.mean)

    def _convert_in_chunks(self, x: np.ndarray, method: str, history: int) -> np.ndarray:
        """The causal methods over a long input in chunks, with the same numbers as in one piece.

        Each chunk after the first starts L frames early (the proposed method's memory), so
        y^p of every kept frame averages auxiliary estimates inside its chunk (eq. 11).
        """
        context = history if method == "proposed" else 0
        out = np.empty((x.shape[0], self.visual_model.n_components_))
        for start in range(0, x.shape[0], CONVERT_CHUNK):
            lo = max(start - context, 0)
            part = self._convert_standardised(x[lo : start + CONVERT_CHUNK], method, history)
            out[start : start + CONVERT_CHUNK] = self.y_norm.inverse(part[start - lo :])
        return out

    def _convert_standardised(self, x: np.ndarray, method: str, history: int | None) -> np.ndarray:
        if method == "conventional":
            assert self.conventional is not None
            y = self.conventional.predict(x)
        elif method == "proposed":
            assert self.proposed is not None
            y = self.proposed.predict(x, history or self.history)
        else:
            assert self.trajectory is not None
            y = self.trajectory.predict(x)
        return y

    def streaming(
        self, method: str = "proposed", history: int | None = None, *, articulation: float = 0.0
    ) -> StreamingConverter:
        """A causal frame-by-frame converter (conventional or proposed), as ``convert`` gives."""
        self._require(method)
        gain = self.articulation_gain(method, history, articulation)
        if method == "trajectory":
            raise ParameterError("the trajectory method needs the whole utterance; it cannot stream")
        if method == "conventional":
            assert self.conventional is not None
            inner: StreamingConventional | StreamingProposed = StreamingConventional(self.conventional)
        else:
            assert self.proposed is not None
            inner = StreamingProposed(self.proposed, history or self.history)
        return StreamingConverter(self, inner, gain)

    @property
    def neutral_coefficients(self) -> np.ndarray:
        """PCA coefficients of the neutral, (K,)."""
        if isinstance(self.visual_model, ShapeModel):
            return self.visual_model._project(self.neutral.reshape(1, -1))[0]
        return self.visual_model.transform(self.neutral.reshape(1, -1))[0]

    def gmms(self) -> dict[str, JointGMM]:
        """Every GMM by its file name: conventional, auxiliary, principal_L<L>, trajectory."""
        gmms: dict[str, JointGMM] = {}
        if self.conventional is not None:
            gmms["conventional"] = self.conventional
        if self.proposed is not None:
            gmms["auxiliary"] = self.proposed.auxiliary_gmm
            for hist, g in self.proposed.principal_gmms.items():
                gmms[f"principal_L{hist}"] = g
        if self.trajectory is not None:
            gmms["trajectory"] = self.trajectory.gmm
        return gmms

    def fingerprint(self) -> str:
        """A short hash of the front end, the standardisation and the GMMs every L builds on
        (conventional, auxiliary, trajectory): principal GMMs trained later for a new L keep it."""
        # A voice calibration sets the warp; the model it calibrates is the same model.
        front_end = {k: v for k, v in vars(self.feature_config).items() if k != "vtln_warp"}
        h = hashlib.sha256(repr(sorted(front_end.items())).encode())
        arrays = [self.x_norm.mean, self.x_norm.scale, self.x_clip[0], self.x_clip[1]]
        if self.context is not None:
            arrays += [self.context.mean, self.context.basis]
        arrays += [self.y_norm.mean, self.y_norm.scale]
        for name, g in sorted(self.gmms().items()):
            if not name.startswith("principal_L"):
                arrays += [g.weights_, g.means_, g.covariances_]
        for array in arrays:
            h.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
        return h.hexdigest()[:16]

    # -- serialisation (no file I/O here; see lipsync_studio.io.model_file) --------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Flat dict of plain numeric/str arrays: loadable without pickle."""
        arrays: dict[str, np.ndarray] = {}
        for k, v in self.visual_model.to_arrays().items():
            arrays[f"visual/{k}"] = np.asarray(v)
        arrays["x_norm/mean"], arrays["x_norm/scale"] = self.x_norm.mean, self.x_norm.scale
        arrays["x_clip/lo"], arrays["x_clip/hi"] = self.x_clip
        arrays["y_norm/mean"], arrays["y_norm/scale"] = self.y_norm.mean, self.y_norm.scale
        arrays["neutral"] = self.neutral
        if self.cmvn_prior_variance is not None:
            arrays["front_end/cmvn_prior_variance"] = self.cmvn_prior_variance
        if self.context is not None:
            arrays["front_end/context_mean"] = self.context.mean
            arrays["front_end/context_basis"] = self.context.basis
        for key, scales in self.variance_scales.items():
            arrays[f"variance_scale/{key}"] = np.asarray(scales, dtype=np.float64)
        gmms = self.gmms()
        for name, g in gmms.items():
            for k, v in g.to_arrays().items():
                arrays[f"gmm/{name}/{k}"] = np.asarray(v)
        header = {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "kind": self.kind,
            "history": self.history,
            "feature_config": self.feature_config.__dict__,
            "feature_names": list(self.feature_names),
            "gmms": sorted(gmms),
            "meta": self.meta,
        }
        arrays["header"] = np.array(json.dumps(header))
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], source: str = "model") -> AudioVisualModel:
        """Inverse of ``to_arrays``; raises ``ModelFileError`` for anything inconsistent."""
        try:
            header = json.loads(str(arrays["header"]))
            if not isinstance(header, dict):
                raise ValueError("the header is not a JSON object")
        except (KeyError, ValueError) as exc:
            raise ModelFileError(f"{source}: no readable header; this is not a Lipsync Studio model") from exc
        if header.get("format") != MODEL_FORMAT:
            raise ModelFileError(f"{source}: not a Lipsync Studio model (format {header.get('format')!r})")
        if header.get("version") != MODEL_VERSION:
            raise ModelFileError(
                f"{source}: model format version {header.get('version')} is not supported "
                f"(this program reads version {MODEL_VERSION}); retrain it with `lipsync train`"
            )
        for key, value in arrays.items():
            # A NaN mean or covariance would not fail here but would make every frame NaN.
            if value.dtype.kind in "fc" and not np.all(np.isfinite(value)):
                raise ModelFileError(
                    f"{source}: the model file holds non-finite values in {key!r}; re-copy or retrain it"
                )
        try:

            def group(prefix: str) -> dict[str, np.ndarray]:
                return {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}

            kind = header["kind"]
            visual: ShapeModel | FeatureModel
            if kind == "landmarks":
                visual = ShapeModel.from_arrays(group("visual/"))
            elif kind == "features":
                visual = FeatureModel.from_arrays(group("visual/"))
            else:
                raise ModelFileError(f"{source}: unknown corpus kind {kind!r}")

            def gmm(name: str) -> JointGMM | None:
                p = group(f"gmm/{name}/")
                return JointGMM.from_arrays(p) if p else None

            principal = {}
            for name in header["gmms"]:
                if name.startswith("principal_L"):
                    g = gmm(name)
                    assert g is not None
                    principal[int(name[len("principal_L") :])] = g
            aux = gmm("auxiliary")
            traj = gmm("trajectory")
            # Files from before these settings existed hold the paper's front end.
            feature_config = FeatureConfig(**{**PAPER_FRONT_END, **header["feature_config"]})
            context = None
            if feature_config.has_context:
                context = AcousticContext(
                    feature_config.context_past,
                    feature_config.context_ahead,
                    arrays["front_end/context_mean"],
                    arrays["front_end/context_basis"],
                )
            model = cls(
                feature_config=feature_config,
                kind=kind,
                visual_model=visual,
                x_norm=Standardiser(arrays["x_norm/mean"], arrays["x_norm/scale"]),
                x_clip=(arrays["x_clip/lo"], arrays["x_clip/hi"]),
                y_norm=Standardiser(arrays["y_norm/mean"], arrays["y_norm/scale"]),
                neutral=arrays["neutral"],
                history=int(header["history"]),
                conventional=gmm("conventional"),
                proposed=ProposedConverter(aux, principal) if aux is not None and principal else None,
                trajectory=TrajectoryConverter(traj) if traj is not None else None,
                cmvn_prior_variance=arrays.get("front_end/cmvn_prior_variance"),
                context=context,
                variance_scales={k: np.asarray(v) for k, v in group("variance_scale/").items()},
                feature_names=tuple(header.get("feature_names", ())),
                meta=header.get("meta", {}),
            )
        except ModelFileError:
            raise
        except (KeyError, ValueError, TypeError, AssertionError, np.linalg.LinAlgError) as exc:
            raise ModelFileError(f"{source}: the model file is incomplete or inconsistent ({exc})") from exc
        if model.feature_config.normalisation != "none":
            try:
                model.normaliser()
            except (ModelFileError, ParameterError) as exc:
                raise ModelFileError(f"{source}: {exc}; retrain the model") from exc
        dx = model.x_norm.mean.shape[0]
        width = model.context.dims if model.context is not None else model.feature_config.n_mfcc
        if width != dx:
            raise ModelFileError(
                f"{source}: the front end gives {width} features but the model was trained on {dx}; "
                "the file is inconsistent, retrain the model"
            )
        if model.conventional is not None and model.conventional.dx_ != dx:
            raise ModelFileError(
                f"{source}: conventional GMM expects {model.conventional.dx_} inputs, not {dx}"
            )
        return model


class StreamingConverter:
    """Causal conversion of raw MFCC frames to PCA coefficients, one frame at a time."""

    def __init__(
        self,
        model: AudioVisualModel,
        inner: StreamingConventional | StreamingProposed,
        gain: np.ndarray | None = None,
    ) -> None:
        self.model = model
        self.inner = inner
        self.gain = gain
        self.normaliser = model.normaliser()
        self.context = model.context.streaming() if model.context is not None else None

    def reset(self) -> None:
        self.inner.reset()
        if self.normaliser is not None:
            self.normaliser.reset()
        if self.context is not None:
            self.context.reset()

    def step(self, mfcc_frame: np.ndarray) -> np.ndarray:
        """[shape=(13,)] raw MFCCs -> [shape=(K,)] PCA coefficients (as ``convert`` gives them
        for the whole sequence so far)."""
        x = np.asarray(mfcc_frame, dtype=np.float64).reshape(-1)
        if self.normaliser is not None:
            x = self.normaliser.step(x)
        if self.context is not None:
            x = self.context.step(x)
        x = self.model.standardise_x(x[None])[0]
        y = self.model.y_norm.inverse(self.inner.step(x))
        if self.gain is None:
            return y
        mean = self.model.y_norm.mean
        return np.asarray(mean + self.gain * (y - mean))
