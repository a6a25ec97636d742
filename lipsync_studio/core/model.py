"""The audio-visual model: everything conversion needs, and how it is trained.

It holds the MFCC settings, the standardisation of x (MFCCs) and y (visual PCA coefficients),
the visual model (``ShapeModel`` or ``FeatureModel``) with the speaker's neutral, and the GMMs
of each method: conventional (eq. 1-5), auxiliary + principal per L (eq. 6-11), trajectory.
GMMs work on standardised x and y; ``convert`` returns unstandardised PCA coefficients.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from lipsync_studio.config import METHODS, FeatureConfig, TrainConfig
from lipsync_studio.core.conversion import (
    ProposedConverter,
    StreamingConventional,
    StreamingProposed,
    TrajectoryConverter,
    train_principal_gmm,
    train_trajectory_gmm,
)
from lipsync_studio.core.gmm import EMSettings, JointGMM
from lipsync_studio.core.shape_model import FeatureModel, ShapeModel, inner_lip_gap
from lipsync_studio.core.timing import contiguous_runs, interpolate_track, mfcc_frame_times
from lipsync_studio.errors import ModelFileError, ParameterError

logger = logging.getLogger(__name__)

MODEL_FORMAT = "lipsync-studio.model"
MODEL_VERSION = 1
# Standardised MFCCs are clipped to the training range widened by this many standard
# deviations, so unseen recording conditions cannot drive the GMM regressions far outside
# the data they were fitted on.
X_CLIP_MARGIN = 0.5

CONVERT_CHUNK = 30000
"""Frames (5 minutes) converted at a time by the causal methods, bounding memory on long inputs."""

StageProgress = Callable[[str, int, int], None]


class UtteranceLike(Protocol):
    """What training needs of an utterance (``lipsync_studio.data.corpus.Utterance``)."""

    @property
    def name(self) -> str: ...
    @property
    def mfcc(self) -> np.ndarray: ...
    @property
    def visual(self) -> np.ndarray: ...
    @property
    def valid(self) -> np.ndarray: ...
    @property
    def fps(self) -> float: ...
    @property
    def silent(self) -> np.ndarray: ...


@dataclass
class Segment:
    """A contiguous run of frames with both audio and visual data.

    Attributes
    ----------
    utterance : str
    x : np.ndarray [shape=(T, 13)], raw MFCCs
    y : np.ndarray [shape=(T, K)], visual PCA coefficients (unstandardised)
    shapes : np.ndarray [shape=(T, 68, 2)] or None, aligned tracked shapes (landmarks corpora)
    silent : np.ndarray [shape=(T,), bool]
    """

    utterance: str
    x: np.ndarray
    y: np.ndarray
    shapes: np.ndarray | None
    silent: np.ndarray


def fit_visual_model(
    utterances: Sequence[UtteranceLike], kind: str, n_components: int
) -> ShapeModel | FeatureModel:
    """Fit the shape model (landmarks) or feature model (features) on all finite visual frames."""
    frames = np.concatenate([u.visual[u.valid] for u in utterances])
    if kind == "landmarks":
        return ShapeModel(n_components).fit(frames)
    return FeatureModel(min(n_components, frames.shape[1])).fit(frames)


def make_segments(
    utterances: Sequence[UtteranceLike],
    visual_model: ShapeModel | FeatureModel,
    feature_config: FeatureConfig,
) -> list[Segment]:
    """Visual tracks through the model's own alignment/PCA, interpolated to MFCC frame times.

    Only frames inside both streams (and between two finite visual frames) are kept; a NaN gap
    splits an utterance into separate segments.
    """
    segments: list[Segment] = []
    for u in utterances:
        times = mfcc_frame_times(len(u.mfcc), feature_config)
        valid_frames = u.visual[u.valid]
        coeffs = np.full((len(u.visual), visual_model.n_components_), np.nan)
        coeffs[u.valid] = visual_model.transform(valid_frames)
        y, mask = interpolate_track(coeffs, u.fps, u.valid, times)
        shapes = None
        if isinstance(visual_model, ShapeModel):
            aligned = np.full((len(u.visual), 136), np.nan)
            aligned[u.valid] = visual_model.align(valid_frames).reshape(-1, 136)
            shapes, _ = interpolate_track(aligned, u.fps, u.valid, times)
        for start, stop in contiguous_runs(mask):
            if stop - start < 2:
                continue
            segments.append(
                Segment(
                    utterance=u.name,
                    x=u.mfcc[start:stop],
                    y=y[start:stop],
                    shapes=None if shapes is None else shapes[start:stop].reshape(-1, 68, 2),
                    silent=u.silent[start:stop],
                )
            )
    return segments


def neutral_from_silence(segments: Sequence[Segment], visual_model: ShapeModel | FeatureModel) -> np.ndarray:
    """The speaker's neutral: a lips-closed rest pose (the paper's "key shape of the neutral face").

    For landmarks corpora, the jaw line and mouth (points 0-16, 48-67) come from silent frames
    whose inner-lip gap is in the lowest third (median shape); the brows, eyes and nose come from
    the median of all frames, since outside the mouth the rest pose is the speaker's usual face
    and silent frames differ from it only by posture. Aligned frame, (68, 2).
    For features corpora: the median feature vector of silent frames, (D,).
    """
    if isinstance(visual_model, ShapeModel):
        every = np.concatenate([s.shapes for s in segments if s.shapes is not None])
        silent = np.concatenate([s.shapes[s.silent] for s in segments if s.shapes is not None])
        if len(silent) == 0:
            silent = every
        gap = inner_lip_gap(silent)
        closed = silent[gap <= np.percentile(gap, 33)]
        neutral = np.median(every, axis=0)
        mouth_and_jaw = np.r_[0:17, 48:68]
        neutral[mouth_and_jaw] = np.median(closed, axis=0)[mouth_and_jaw]
        return np.asarray(neutral)
    coeffs = np.concatenate([s.y[s.silent] for s in segments])
    if len(coeffs) == 0:
        coeffs = np.concatenate([s.y for s in segments])
    return np.asarray(visual_model.inverse_transform(np.median(coeffs, axis=0, keepdims=True))[0])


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
    feature_names: tuple[str, ...] = ()
    meta: dict[str, Any] = field(default_factory=dict)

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

    def standardise_x(self, mfcc: np.ndarray) -> np.ndarray:
        """Standardised, range-clipped MFCCs, [shape=(T, 13)]."""
        lo, hi = self.x_clip
        return np.clip(self.x_norm(np.asarray(mfcc, dtype=np.float64)), lo, hi)

    def _require(self, method: str) -> None:
        if method not in METHODS:
            raise ParameterError(f"unknown method {method!r}; choose from {', '.join(METHODS)}")
        if method not in self.methods:
            raise ParameterError(
                f"this model has no {method} GMM (it has {', '.join(self.methods)}); "
                f"train one with `lipsync train ... --methods {method}`"
            )

    def convert(self, mfcc: np.ndarray, method: str = "proposed", history: int | None = None) -> np.ndarray:
        """Convert one utterance's MFCCs to visual PCA coefficients.

        Parameters
        ----------
        mfcc : np.ndarray [shape=(T, 13)], raw MFCCs from ``MFCCExtractor``
        method : "conventional" (eq. 3), "proposed" (eq. 9, 11) or "trajectory" (MLPG)
        history : L for the proposed method (default: the model's)

        Returns
        -------
        np.ndarray [shape=(T, K)]
        """
        self._require(method)
        x = self.standardise_x(mfcc)
        if x.shape[0] == 0:
            return np.zeros((0, self.visual_model.n_components_))
        if method != "trajectory" and x.shape[0] > CONVERT_CHUNK:
            return self._convert_in_chunks(x, method, history or self.history)
        return self.y_norm.inverse(self._convert_standardised(x, method, history))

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

    def streaming(self, method: str = "proposed", history: int | None = None) -> StreamingConverter:
        """A causal frame-by-frame converter (conventional or proposed)."""
        self._require(method)
        if method == "trajectory":
            raise ParameterError("the trajectory method needs the whole utterance; it cannot stream")
        if method == "conventional":
            assert self.conventional is not None
            inner: StreamingConventional | StreamingProposed = StreamingConventional(self.conventional)
        else:
            assert self.proposed is not None
            inner = StreamingProposed(self.proposed, history or self.history)
        return StreamingConverter(self, inner)

    @property
    def neutral_coefficients(self) -> np.ndarray:
        """PCA coefficients of the neutral, (K,)."""
        if isinstance(self.visual_model, ShapeModel):
            return self.visual_model._project(self.neutral.reshape(1, -1))[0]
        return self.visual_model.transform(self.neutral.reshape(1, -1))[0]

    # -- serialisation (no file I/O here; see lipsync_studio.io.model_file) --------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Flat dict of plain numeric/str arrays: loadable without pickle."""
        arrays: dict[str, np.ndarray] = {}
        for k, v in self.visual_model.params().items():
            arrays[f"visual/{k}"] = np.asarray(v)
        arrays["x_norm/mean"], arrays["x_norm/scale"] = self.x_norm.mean, self.x_norm.scale
        arrays["x_clip/lo"], arrays["x_clip/hi"] = self.x_clip
        arrays["y_norm/mean"], arrays["y_norm/scale"] = self.y_norm.mean, self.y_norm.scale
        arrays["neutral"] = self.neutral
        gmms: dict[str, JointGMM] = {}
        if self.conventional is not None:
            gmms["conventional"] = self.conventional
        if self.proposed is not None:
            gmms["auxiliary"] = self.proposed.auxiliary_gmm
            for hist, g in self.proposed.principal_gmms.items():
                gmms[f"principal_L{hist}"] = g
        if self.trajectory is not None:
            gmms["trajectory"] = self.trajectory.gmm
        for name, g in gmms.items():
            for k, v in g.params().items():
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
                visual = ShapeModel.from_params(group("visual/"))
            elif kind == "features":
                visual = FeatureModel.from_params(group("visual/"))
            else:
                raise ModelFileError(f"{source}: unknown corpus kind {kind!r}")

            def gmm(name: str) -> JointGMM | None:
                p = group(f"gmm/{name}/")
                if not p:
                    return None
                return JointGMM.from_params(p["weights"], p["means"], p["covariances"], int(p["dx"]))

            principal = {}
            for name in header["gmms"]:
                if name.startswith("principal_L"):
                    g = gmm(name)
                    assert g is not None
                    principal[int(name[len("principal_L") :])] = g
            aux = gmm("auxiliary")
            traj = gmm("trajectory")
            model = cls(
                feature_config=FeatureConfig(**header["feature_config"]),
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
                feature_names=tuple(header.get("feature_names", ())),
                meta=header.get("meta", {}),
            )
        except ModelFileError:
            raise
        except (KeyError, ValueError, TypeError, AssertionError, np.linalg.LinAlgError) as exc:
            raise ModelFileError(f"{source}: the model file is incomplete or inconsistent ({exc})") from exc
        dx = model.x_norm.mean.shape[0]
        if model.conventional is not None and model.conventional.dx_ != dx:
            raise ModelFileError(
                f"{source}: conventional GMM expects {model.conventional.dx_} inputs, not {dx}"
            )
        return model


class StreamingConverter:
    """Causal conversion of raw MFCC frames to PCA coefficients, one frame at a time."""

    def __init__(self, model: AudioVisualModel, inner: StreamingConventional | StreamingProposed) -> None:
        self.model = model
        self.inner = inner

    def reset(self) -> None:
        self.inner.reset()

    def step(self, mfcc_frame: np.ndarray) -> np.ndarray:
        """[shape=(13,)] raw MFCCs -> [shape=(K,)] PCA coefficients."""
        x = self.model.standardise_x(mfcc_frame.reshape(1, -1))[0]
        return self.model.y_norm.inverse(self.inner.step(x))


# -- training ---------------------------------------------------------------------------------


def _em(config: TrainConfig, subsample: int | None = None) -> EMSettings:
    return EMSettings(
        reg_covar=config.reg_covar,
        max_iter=config.max_iter,
        tol=config.tol,
        subsample=subsample or config.em_subsample,
        seed=config.seed,
    )


@dataclass
class TrainingSet:
    """Standardised per-segment training data."""

    x: list[np.ndarray]
    y: list[np.ndarray]


def prepare(
    utterances: Sequence[UtteranceLike],
    kind: str,
    train_config: TrainConfig,
    feature_config: FeatureConfig,
    feature_names: tuple[str, ...] = (),
) -> tuple[AudioVisualModel, list[Segment], TrainingSet]:
    """Fit the visual model, standardisations and neutral; the model has no GMMs yet."""
    visual = fit_visual_model(utterances, kind, train_config.pca_dims)
    segments = make_segments(utterances, visual, feature_config)
    if not segments:
        raise ParameterError("no frames lie inside both the audio and the visual streams")
    x_all = np.vstack([s.x for s in segments])
    y_all = np.vstack([s.y for s in segments])
    x_norm, y_norm = Standardiser.fit(x_all), Standardiser.fit(y_all)
    xs = x_norm(x_all)
    clip = (xs.min(axis=0) - X_CLIP_MARGIN, xs.max(axis=0) + X_CLIP_MARGIN)
    model = AudioVisualModel(
        feature_config=feature_config,
        kind=kind,
        visual_model=visual,
        x_norm=x_norm,
        x_clip=clip,
        y_norm=y_norm,
        neutral=neutral_from_silence(segments, visual),
        history=train_config.history,
        feature_names=feature_names,
    )
    data = TrainingSet([np.clip(x_norm(s.x), *clip) for s in segments], [y_norm(s.y) for s in segments])
    return model, segments, data


def fit_gmm_job(
    kind: str,
    m: int,
    em: EMSettings,
    data: TrainingSet,
    auxiliary: JointGMM | None = None,
    history: int = 1,
) -> JointGMM:
    """One EM fit: ``kind`` is conventional/auxiliary, principal (needs ``auxiliary``) or trajectory."""
    gmm = JointGMM(m, em=em)
    if kind in ("conventional", "auxiliary"):
        return gmm.fit(np.vstack(data.x), np.vstack(data.y))
    if kind == "principal":
        assert auxiliary is not None
        return train_principal_gmm(data.x, data.y, auxiliary, history, gmm)
    if kind == "trajectory":
        return train_trajectory_gmm(data.x, data.y, gmm)
    raise ParameterError(f"unknown GMM kind {kind!r}")


def train_model(
    utterances: Sequence[UtteranceLike],
    kind: str,
    *,
    train_config: TrainConfig | None = None,
    feature_config: FeatureConfig | None = None,
    feature_names: tuple[str, ...] = (),
    n_jobs: int = 1,
    progress: StageProgress | None = None,
    corpus_name: str = "",
) -> AudioVisualModel:
    """Train every requested method's GMMs (the paper's "Audio-visual model training").

    The auxiliary GMM comes first; its estimates on all training frames give y^p (eq. 11) for
    each principal GMM, one per history L in ``train_config.histories`` (plus ``history``).
    Independent fits run in parallel over ``n_jobs`` processes.
    """
    from joblib import Parallel, delayed

    cfg = train_config or TrainConfig()
    fcfg = feature_config or FeatureConfig()
    start = time.perf_counter()
    model, segments, data = prepare(utterances, kind, cfg, fcfg, feature_names)
    em = _em(cfg)
    histories = sorted(set(cfg.histories) | {cfg.history})
    jobs: list[tuple[str, int]] = []
    if "conventional" in cfg.methods:
        jobs.append(("conventional", cfg.mixtures))
    if "proposed" in cfg.methods:
        jobs.append(("auxiliary", cfg.aux_mixtures))
    if "trajectory" in cfg.methods:
        jobs.append(("trajectory", cfg.mixtures))
    total = len(jobs) + (len(histories) if "proposed" in cfg.methods else 0)
    done = 0
    if progress:
        progress("EM", 0, total)
    fitted: dict[str, JointGMM] = {}
    pool = Parallel(n_jobs=n_jobs, return_as="generator")
    for (name, _), gmm in zip(
        jobs, pool(delayed(fit_gmm_job)(name, m, em, data) for name, m in jobs), strict=True
    ):
        fitted[name] = gmm
        done += 1
        if progress:
            progress("EM", done, total)
    principal: dict[int, JointGMM] = {}
    if "proposed" in cfg.methods:
        aux = fitted["auxiliary"]
        gen = pool(delayed(fit_gmm_job)("principal", cfg.mixtures, em, data, aux, h) for h in histories)
        for h, gmm in zip(histories, gen, strict=True):
            principal[h] = gmm
            done += 1
            if progress:
                progress("EM", done, total)
        model.proposed = ProposedConverter(aux, principal)
    model.conventional = fitted.get("conventional")
    if "trajectory" in fitted:
        model.trajectory = TrajectoryConverter(fitted["trajectory"])
    all_gmms = dict(fitted) | {f"principal_L{h}": g for h, g in principal.items()}
    model.meta = {
        "corpus": corpus_name,
        "utterances": len({s.utterance for s in segments}),
        "segments": len(segments),
        "frames": int(sum(len(s.x) for s in segments)),
        "em_frames": int(sum(len(s.x) for s in segments) // cfg.em_subsample),
        "mixtures": cfg.mixtures,
        "aux_mixtures": cfg.aux_mixtures,
        "reg_covar": cfg.reg_covar,
        "em_subsample": cfg.em_subsample,
        "max_iter": cfg.max_iter,
        "seed": cfg.seed,
        "fits": {
            name: {
                "seconds": round(g.fit_seconds_, 2),
                "iterations": g.n_iter_,
                "converged": g.converged_,
            }
            for name, g in all_gmms.items()
        },
        "train_seconds": round(time.perf_counter() - start, 1),
        "trained_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return model
