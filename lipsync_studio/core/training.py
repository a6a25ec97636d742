"""Training the audio-visual model (the paper's "Audio-visual model training").

Visual tracks go through the shape model (alignment and PCA) and are interpolated to the MFCC
frame times; x and y are standardised; then EM fits each method's GMMs: conventional (eq. 1-2),
auxiliary and one principal GMM per history L (eq. 6-8, with y^p from eq. 11), trajectory.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from lipsync_studio.config import EMSettings, FeatureConfig, TrainConfig
from lipsync_studio.core.context import AcousticContext
from lipsync_studio.core.conversion import (
    ProposedConverter,
    TrajectoryConverter,
    train_principal_gmm,
    train_trajectory_gmm,
)
from lipsync_studio.core.features import RunningCMVN
from lipsync_studio.core.gmm import IterationCallback, JointGMM
from lipsync_studio.core.model import AudioVisualModel, Standardiser, variance_scale_key
from lipsync_studio.core.shape_model import FeatureModel, ShapeModel, inner_lip_gap, mouth_channels
from lipsync_studio.core.timing import contiguous_runs, interpolate_track, mfcc_frame_times
from lipsync_studio.errors import ParameterError

logger = logging.getLogger(__name__)

# Standardised MFCCs are clipped to the training range widened by this many standard
# deviations, so unseen recording conditions cannot drive the GMM regressions far outside
# the data they were fitted on.
X_CLIP_MARGIN = 0.5

StageProgress = Callable[[str, int, int], None]
"""progress(stage, done, total)."""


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
    @property
    def speaker(self) -> str: ...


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
    speaker : str, whose utterance it is
    """

    utterance: str
    x: np.ndarray
    y: np.ndarray
    shapes: np.ndarray | None
    silent: np.ndarray
    speaker: str = ""


def speakers_of(utterances: Sequence[UtteranceLike]) -> list[str]:
    """The speakers of ``utterances`` in the order they first appear: the first is the model's own."""
    return list(dict.fromkeys(u.speaker for u in utterances))


def fit_visual_model(
    utterances: Sequence[UtteranceLike],
    kind: str,
    n_components: int,
    *,
    scaling: str = "common",
    channels: np.ndarray | None = None,
) -> ShapeModel | FeatureModel:
    """Fit the shape model (landmarks: each speaker's motion about their own face, see
    ``ShapeModel``) or feature model (features: its channels scaled by ``scaling``, PCA over
    ``channels``; see ``FeatureModel``) on all finite visual frames."""
    frames = np.concatenate([u.visual[u.valid] for u in utterances])
    if kind == "landmarks":
        index = {name: k for k, name in enumerate(speakers_of(utterances))}
        labels = np.concatenate([np.full(int(u.valid.sum()), index[u.speaker]) for u in utterances])
        return ShapeModel(n_components).fit(frames, speakers=labels)
    k = min(n_components, frames.shape[1] if channels is None else int(np.sum(channels)))
    return FeatureModel(k, scaling=scaling, channels=channels).fit(frames)


def make_segments(
    utterances: Sequence[UtteranceLike],
    visual_model: ShapeModel | FeatureModel,
    feature_config: FeatureConfig,
    *,
    faces: Mapping[str, np.ndarray] | None = None,
) -> list[Segment]:
    """Visual tracks through the model's own alignment/PCA, interpolated to MFCC frame times.

    Only frames inside both streams (and between two finite visual frames) are kept; a NaN gap
    splits an utterance into separate segments. ``faces`` gives speakers' faces
    (``ShapeModel.with_face``): an utterance of such a speaker is taken about its speaker's face,
    any other about the model's own.
    """
    segments: list[Segment] = []
    models: dict[str, ShapeModel | FeatureModel] = {}
    for u in utterances:
        model = visual_model
        if faces and u.speaker in faces and isinstance(visual_model, ShapeModel):
            if u.speaker not in models:
                models[u.speaker] = visual_model.with_face(faces[u.speaker])
            model = models[u.speaker]
        times = mfcc_frame_times(len(u.mfcc), feature_config)
        valid_frames = u.visual[u.valid]
        coeffs = np.full((len(u.visual), visual_model.n_components_), np.nan)
        coeffs[u.valid] = model.transform(valid_frames)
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
                    speaker=u.speaker,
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
    The segments are one speaker's (``training_neutral`` picks the model's own).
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


# -- training ---------------------------------------------------------------------------------


def cmvn_prior_variance(segments: Sequence[Segment]) -> np.ndarray:
    """v0 of ``RunningCMVN``: the mean within-segment variance of the raw MFCCs, [shape=(13,)]."""
    frames = np.array([len(s.x) for s in segments], dtype=np.float64)
    variances = np.stack([s.x.var(axis=0) for s in segments])
    prior = (frames[:, None] * variances).sum(axis=0) / frames.sum()
    return np.asarray(np.maximum(prior, 1e-6))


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
    channels = mouth_channels(feature_names, train_config.feature_channels) if kind == "features" else None
    visual = fit_visual_model(
        utterances, kind, train_config.pca_dims, scaling=train_config.feature_scaling, channels=channels
    )
    speakers = speakers_of(utterances)
    faces = None
    if isinstance(visual, ShapeModel):
        faces = {name: visual.faces_[k] for k, name in enumerate(speakers)}
    segments = make_segments(utterances, visual, feature_config, faces=faces)
    if not segments:
        raise ParameterError("no frames lie inside both the audio and the visual streams")
    own = [seg for seg in segments if seg.speaker == speakers[0]]
    prior = cmvn_prior_variance(segments) if feature_config.normalisation != "none" else None
    if prior is not None:
        z = [RunningCMVN(feature_config, prior)(s.x) for s in segments]
    else:
        z = [s.x for s in segments]
    context = None
    if feature_config.has_context:
        context = AcousticContext.fit(
            z,
            past=feature_config.context_past,
            ahead=feature_config.context_ahead,
            dims=feature_config.context_dims,
        )
        z = [context(x) for x in z]
    x_all = np.vstack(z)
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
        neutral=neutral_from_silence(own, visual),
        history=train_config.history,
        cmvn_prior_variance=prior,
        context=context,
        feature_names=feature_names,
    )
    data = TrainingSet([model.source_features(s.x) for s in segments], [y_norm(s.y) for s in segments])
    return model, segments, data


GMM_ROLES: tuple[str, ...] = ("conventional", "auxiliary", "principal", "trajectory")
"""What a GMM is for: conventional (eq. 1-5), auxiliary and principal (eq. 6-11), trajectory."""


def fit_gmm_job(
    role: str,
    m: int,
    em: EMSettings,
    data: TrainingSet,
    auxiliary: JointGMM | None = None,
    history: int = 1,
    *,
    on_iteration: IterationCallback | None = None,
) -> JointGMM:
    """One EM fit of a GMM in ``role`` (see ``GMM_ROLES``); a principal GMM needs ``auxiliary``."""
    gmm = JointGMM(m, em=em)
    if role in ("conventional", "auxiliary"):
        return gmm.fit(np.vstack(data.x), np.vstack(data.y), on_iteration=on_iteration)
    if role == "principal":
        if auxiliary is None:
            raise ParameterError("a principal GMM is trained on the auxiliary GMM's estimates; give it one")
        return train_principal_gmm(data.x, data.y, auxiliary, history, gmm, on_iteration=on_iteration)
    if role == "trajectory":
        return train_trajectory_gmm(data.x, data.y, gmm)
    raise ParameterError(f"unknown GMM role {role!r}; choose from {', '.join(GMM_ROLES)}")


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
    held_out: Sequence[str] = (),
) -> AudioVisualModel:
    """Train every requested method's GMMs (the paper's "Audio-visual model training").

    The auxiliary GMM comes first; its estimates on all training frames give y^p (eq. 11) for
    each principal GMM, one per history L in ``train_config.histories`` (plus ``history``).
    Independent fits run in parallel over ``n_jobs`` processes.

    The model records which utterances it was trained on and which were ``held_out`` (kept
    out of training by the caller), so evaluation and retraining a new L use the same split.
    """
    from joblib import Parallel, delayed

    cfg = train_config or TrainConfig()
    fcfg = feature_config or FeatureConfig()
    start = time.perf_counter()
    model, segments, data = prepare(utterances, kind, cfg, fcfg, feature_names)
    em = cfg.em_settings()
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
    model.variance_scales = fit_variance_scales(model, segments)
    all_gmms = dict(fitted) | {f"principal_L{h}": g for h, g in principal.items()}
    model.meta = {
        "corpus": corpus_name,
        "speakers": [
            {
                "name": name,
                "utterances": len({seg.utterance for seg in segments if seg.speaker == name}),
                "seconds": round(
                    sum(len(seg.x) for seg in segments if seg.speaker == name) / fcfg.frame_rate, 1
                ),
            }
            for name in speakers_of(utterances)
        ],
        "utterances": len({s.utterance for s in segments}),
        "multi_condition_copies": sum(1 for u in utterances if getattr(u, "condition", "")),
        "segments": len(segments),
        "frames": int(sum(len(s.x) for s in segments)),
        "em_frames": int(sum(len(s.x) for s in segments) // cfg.em_subsample),
        "mixtures": cfg.mixtures,
        "aux_mixtures": cfg.aux_mixtures,
        "reg_covar": cfg.reg_covar,
        "em_subsample": cfg.em_subsample,
        "max_iter": cfg.max_iter,
        "tol": cfg.tol,
        "random_state": cfg.random_state,
        "augment_copies": cfg.augment_copies,
        "feature_scaling": cfg.feature_scaling if kind == "features" else "",
        "feature_channels": (
            [n for n, keep in zip(feature_names, model.visual_model.channels_, strict=True) if keep]
            if isinstance(model.visual_model, FeatureModel) and feature_names
            else []
        ),
        "train_utterances": sorted({u.name for u in utterances}),
        "held_out": sorted(held_out),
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


def model_em_settings(model: AudioVisualModel) -> EMSettings:
    """The EM settings ``model`` was trained with, as its meta records them.

    What the meta does not record (older model files lack ``tol``) is ``TrainConfig``'s default.
    """
    meta = model.meta
    d = TrainConfig()
    return EMSettings(
        reg_covar=float(meta.get("reg_covar", d.reg_covar)),
        max_iter=int(meta.get("max_iter", d.max_iter)),
        tol=float(meta.get("tol", d.tol)),
        subsample=int(meta.get("em_subsample", d.em_subsample)),
        random_state=int(meta.get("random_state", meta.get("seed", d.random_state))),
    )


def train_principal(
    model: AudioVisualModel,
    segments: Sequence[Segment],
    history: int,
    *,
    on_iteration: IterationCallback | None = None,
) -> JointGMM:
    """A principal GMM for L = ``history`` beside the model's own, trained as the model's were.

    The model's standardisation and auxiliary GMM are reused as they are: the auxiliary GMM
    converts every training frame (eq. 3), y^p follows from eq. 11, and EM fits [x; y^p; y]
    (eq. 6-8) with the model's M and EM settings.

    Parameters
    ----------
    model : a model with the proposed method
    segments : its training segments (``make_segments`` on its training utterances)
    history : L >= 1
    on_iteration : passed to ``JointGMM.fit`` (progress; raising cancels)
    """
    if history < 1:
        raise ParameterError(f"L must be at least 1, got {history}")
    if model.proposed is None:
        raise ParameterError("this model has no proposed method, so it has no L to train")
    if not segments:
        raise ParameterError(f"no training frames to train L={history} on")
    shipped = next(iter(model.proposed.principal_gmms.values()))
    gmm = JointGMM(shipped.n_components, em=model_em_settings(model))
    x_utts = [model.source_features(s.x) for s in segments]
    y_utts = [model.y_norm(s.y) for s in segments]
    return train_principal_gmm(
        x_utts, y_utts, model.proposed.auxiliary_gmm, history, gmm, on_iteration=on_iteration
    )


VARIANCE_SEGMENTS = 400
"""Training segments (spread over the corpus) on which the articulation scales are measured."""


def fit_variance_scales(model: AudioVisualModel, segments: Sequence[Segment]) -> dict[str, np.ndarray]:
    """a_d = sqrt(mean_u var_u(y_d) / mean_u var_u(y_hat_d)) for each method (and L) of ``model``.

    The per-utterance variances of the truth and of the conversion, averaged over training
    segments (Toda's global variance, made a causal post-filter by ``AudioVisualModel.convert``):
    conversion by a GMM is over-smooth, and a_d says by how much, per PCA coefficient.

    Returns
    -------
    dict ``variance_scale_key`` -> np.ndarray [shape=(K,)]
    """
    step = max(len(segments) // VARIANCE_SEGMENTS, 1)
    chosen = [s for s in segments[::step] if len(s.y) > 2]
    if not chosen:
        return {}
    truth = np.mean([s.y.var(axis=0) for s in chosen], axis=0)
    keyed: list[tuple[str, str, int]] = []
    for method in model.methods:
        histories = model.histories if method == "proposed" else (model.history,)
        keyed += [(variance_scale_key(method, h), method, h) for h in histories]
    scales = {}
    for key, method, history in keyed:
        converted = np.mean([model.convert(s.x, method, history).var(axis=0) for s in chosen], axis=0)
        scales[key] = np.sqrt(truth / np.maximum(converted, 1e-12 * truth.max()))
    return scales
