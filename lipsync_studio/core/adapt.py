"""Adapting a model to a new speaker: the voice from speech alone, or voice and face from video.

The audio side needs only the speaker's speech:

1. Vocal-tract-length normalisation (``choose_warp``): the warp alpha of the mel filterbank
   (``FeatureConfig.vtln_warp``) under which the speaker's source features are most likely
   under the auxiliary GMM's audio marginal.
2. A feature-space transform of the standardised source features, x' = A x + b (constrained
   MLLR): (A, b) maximises sum_t log |A| + log p(A x_t + b) under the same marginal
   (``fit_source_transform``), so the speaker's features land where the training speaker's lie.
3. MAP re-estimation of every GMM's audio means from the transformed features (``map_means``,
   Gauvain and Lee's relevance MAP):

       gamma_tm = p(m | x_t)                         (eq. 4, under the trained GMM)
       n_m = sum_t gamma_tm,   E_m = sum_t gamma_tm x_t / n_m
       mu_x,m <- (n_m E_m + tau mu_x,m) / (n_m + tau)

The visual side needs the speaker's tracked face beside the speech (``adapt_to_video``):

4. The face is re-based on theirs: their mean aligned shape (``ShapeModel.with_face``) and their
   neutral, so a prediction is their face plus the predicted motion.
5. Each mixture's regression E_m[y | x] = A_m x + b_m (eq. 5, 8) is re-estimated from the
   speaker's frames by MAP with the trained regression as the prior mean
   (``map_regression``): the least-squares fit of eq. 3's mixture of regressions to their
   visual track, with a ridge of weight ``relevance`` towards the trained A_m and b_m (each
   method's share of it, ``RELEVANCE_SHARE``: the trajectory GMM's moves furthest). The
   conventional GMM, every principal GMM (on [x'; y^p], y^p from the auxiliary GMM's own
   estimates, eq. 11) and the trajectory GMM (on [x'; dx'] to [y; dy], with the mixture MLPG
   picks) are adapted so. The auxiliary GMM's visual side stays as trained: y^p is the
   principal GMM's input, in the terms it was trained on.

Each step leaves the mixture weights, the audio covariances and each mixture's conditional
covariance as trained; ``with_regression`` rebuilds a valid joint GMM around new regressions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.optimize

from lipsync_studio.core.conversion import (
    ProposedConverter,
    TrajectoryConverter,
    principal_inputs,
    with_deltas,
)
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.shape_model import ShapeModel
from lipsync_studio.errors import ParameterError

RELEVANCE = 16.0
"""tau of the audio means' MAP: how many frames of a voice's speech weigh as much as the trained mean."""
REGRESSION_RELEVANCE = 200.0
"""The ridge weight of each regression's MAP (on standardised x and y): how many frames of the
speaker's track, at full posterior, weigh as much as the trained regression."""
RELEVANCE_SHARE = {"conventional": 0.5, "proposed": 1.0, "trajectory": 0.25}
"""Each method's share of ``REGRESSION_RELEVANCE`` (``adapt_to_video``): how far its GMMs are
let move towards the speaker's own frames (chosen on tuning clips of a second speaker, never on
the clips the learning curve scores; docs/speaker_curve.md)."""
MIN_SECONDS = 5.0
"""Less speech than this adapts too little to be worth a calibration."""
TRANSFORM_ITERATIONS = 4
"""EM iterations of the feature-space transform (each re-computes the posteriors)."""


def _require_speech(model: AudioVisualModel, frames: int) -> None:
    seconds = frames / model.feature_config.frame_rate
    if seconds < MIN_SECONDS:
        raise ParameterError(
            f"{seconds:.1f} s of speech is too little to calibrate a voice; "
            f"give at least {MIN_SECONDS:g} s (20 s or more adapts better)"
        )


def listening_gmm(model: AudioVisualModel) -> JointGMM:
    """The GMM whose audio marginal the audio side is fitted under: the auxiliary GMM, or the
    conventional one for a model without the proposed method."""
    if model.proposed is not None:
        return model.proposed.auxiliary_gmm
    if model.conventional is not None:
        return model.conventional
    raise ParameterError("this model has no conventional or auxiliary GMM to calibrate a voice with")


def marginal_log_likelihood(gmm: JointGMM, x: np.ndarray) -> np.ndarray:
    """log p(x_t) under the audio marginal of ``gmm``, [shape=(T, Dx)] -> [shape=(T,)]."""
    x = np.atleast_2d(np.asarray(x, dtype=np.float64))
    t, (m, dx) = x.shape[0], gmm._prec_mu.shape
    z = (x @ gmm._prec_stack - gmm._prec_mu_flat).reshape(t, m, dx)
    log_joint = gmm._log_norm - 0.5 * np.einsum("tmi,tmi->tm", z, z)
    peak = log_joint.max(axis=1)
    return np.asarray(peak + np.log(np.exp(log_joint - peak[:, None]).sum(axis=1)))


WARP_MARGIN = 0.05
"""How much more likely, in nats a frame, another warp must make a voice than the model's own
warp for the voice to be heard through it: the training speaker's own voice stays unwarped."""


def choose_warp(
    model: AudioVisualModel,
    mfccs_by_warp: Mapping[float, Sequence[np.ndarray]],
    *,
    margin: float = WARP_MARGIN,
) -> float:
    """The vocal-tract-length warp under which a speaker's speech is most likely.

    Parameters
    ----------
    mfccs_by_warp : alpha -> the speaker's raw MFCCs [shape=(T_i, 13)] with the filterbank
        warped by alpha (the same utterances for every alpha)
    margin : nats a frame by which a warp must beat the model's own (``vtln_warp``), when that
        is among the choices

    Returns
    -------
    float, the alpha of the highest mean log-likelihood per frame under ``listening_gmm``
    """
    if not mfccs_by_warp:
        raise ParameterError("no warps to choose from")
    gmm = listening_gmm(model)
    scores = {}
    for warp, mfccs in mfccs_by_warp.items():
        x = np.vstack([model.source_features(m) for m in mfccs if len(m)])
        scores[warp] = float(marginal_log_likelihood(gmm, x).mean())
    best = max(scores, key=lambda w: scores[w])
    own = model.feature_config.vtln_warp
    if own in scores and scores[best] < scores[own] + margin:
        return own
    return best


def fit_source_transform(
    gmm: JointGMM, x: np.ndarray, *, iterations: int = TRANSFORM_ITERATIONS
) -> np.ndarray:
    """The feature-space transform x' = A x + b that makes ``x`` most likely under ``gmm``.

    Constrained MLLR with full covariances: each EM iteration takes the posteriors gamma_tm of
    the transformed frames, then maximises

        Q(W) = T log |A| - 1/2 sum_m tr(P_m (W S_m W^T - 2 mu_m s_m^T W^T + n_m mu_m mu_m^T))

    over W = [A b] by L-BFGS, with P_m the inverse audio covariance of mixture m and n_m, s_m, S_m
    the posterior-weighted count, sum and scatter of the extended frames [x_t; 1].

    Parameters
    ----------
    gmm : the GMM whose audio marginal (dimension Dx) the frames should fit
    x : np.ndarray [shape=(T, Dx)], standardised source features of the speaker

    Returns
    -------
    np.ndarray [shape=(Dx, Dx + 1)], W = [A b]
    """
    x = np.asarray(x, dtype=np.float64)
    d = gmm.dx_
    if x.ndim != 2 or x.shape[1] != d or len(x) <= d + 1:
        raise ParameterError(f"a source transform needs more than {d + 1} frames of {d} features")
    mu = gmm.means_[:, :d]
    precision = np.linalg.inv(gmm.covariances_[:, :d, :d])
    extended = np.hstack([x, np.ones((len(x), 1))])
    w = np.hstack([np.eye(d), np.zeros((d, 1))])
    for _ in range(iterations):
        gamma = np.exp(gmm.log_posterior(extended @ w.T))
        scatter = np.einsum("tm,ti,tj->mij", gamma, extended, extended)
        # The linear term's coefficient, sum_m P_m mu_m s_m^T, is constant in W.
        linear = np.einsum("mij,mj,mk->ik", precision, mu, gamma.T @ extended)
        result = scipy.optimize.minimize(
            _transform_objective,
            w.ravel(),
            args=(precision, scatter, linear, len(x)),
            jac=True,
            method="L-BFGS-B",
        )
        w = result.x.reshape(d, d + 1)
    return w


def _transform_objective(
    flat: np.ndarray, precision: np.ndarray, scatter: np.ndarray, linear: np.ndarray, frames: int
) -> tuple[float, np.ndarray]:
    """-Q(W) of ``fit_source_transform`` and its gradient, W flattened [shape=(Dx (Dx + 1),)]."""
    d = linear.shape[0]
    wm = flat.reshape(d, d + 1)
    sign, log_det = np.linalg.slogdet(wm[:, :d])
    if sign <= 0:
        return 1e30, np.zeros_like(flat)
    ws = np.einsum("ij,mjk->mik", wm, scatter)
    q = frames * log_det - 0.5 * np.einsum("mij,mjk,ik->", precision, ws, wm) + float(np.sum(linear * wm))
    grad = linear - np.einsum("mij,mjk->ik", precision, ws)
    grad[:, :d] += frames * np.linalg.inv(wm[:, :d]).T
    return -q, -grad.ravel()


def map_means(
    gmm: JointGMM, source: np.ndarray, *, adapt_dims: int, relevance: float = RELEVANCE
) -> JointGMM:
    """``gmm`` with the first ``adapt_dims`` source-mean dimensions MAP-adapted to ``source``.

    Parameters
    ----------
    gmm : a fitted joint GMM whose source vectors are [shape=(Dx,)]
    source : np.ndarray [shape=(T, Dx)], standardised source vectors of the new voice
    adapt_dims : how many leading source dimensions are the voice's (the rest, y^p, stay)
    relevance : tau of relevance MAP

    Returns
    -------
    JointGMM, a new GMM (``gmm`` is unchanged)
    """
    if relevance <= 0:
        raise ParameterError(f"the MAP relevance must be positive, got {relevance}")
    if not 0 < adapt_dims <= gmm.dx_:
        raise ParameterError(f"adapt_dims must be 1..{gmm.dx_}, got {adapt_dims}")
    posterior = np.exp(gmm.log_posterior(source))
    counts = posterior.sum(axis=0)
    sums = posterior.T @ source[:, :adapt_dims]
    means = gmm.means_.copy()
    means[:, :adapt_dims] = (sums + relevance * gmm.means_[:, :adapt_dims]) / (counts + relevance)[:, None]
    adapted = JointGMM.from_arrays(
        {"weights": gmm.weights_, "means": means, "covariances": gmm.covariances_, "dx": gmm.dx_}
    )
    adapted.em = gmm.em
    return adapted


def with_regression(gmm: JointGMM, regression: np.ndarray, offset: np.ndarray) -> JointGMM:
    """A joint GMM with the audio marginal and conditional covariances of ``gmm`` whose
    regressions (eq. 5) are ``regression`` [shape=(M, Dy, Dx)] and ``offset`` [shape=(M, Dy)].

    mu_y = A mu_x + b, Sigma_yx = A Sigma_xx and Sigma_yy = D + A Sigma_xx A^T, so that
    E_m[y | x] = A x + b and the conditional covariance D stays.
    """
    dx = gmm.dx_
    mu_x = gmm.means_[:, :dx]
    s_xx = gmm.covariances_[:, :dx, :dx]
    s_yx = np.einsum("mij,mjk->mik", regression, s_xx)
    s_yy = gmm.conditional_cov_ + np.einsum("mij,mkj->mik", s_yx, regression)
    means = np.hstack([mu_x, np.einsum("mij,mj->mi", regression, mu_x) + offset])
    s_yy = 0.5 * (s_yy + np.transpose(s_yy, (0, 2, 1)))
    covariances = np.block([[s_xx, np.transpose(s_yx, (0, 2, 1))], [s_yx, s_yy]])
    adapted = JointGMM.from_arrays(
        {"weights": gmm.weights_, "means": means, "covariances": covariances, "dx": dx}
    )
    adapted.em = gmm.em
    return adapted


def map_regression(
    gmm: JointGMM,
    source: np.ndarray,
    target: np.ndarray,
    *,
    relevance: float = REGRESSION_RELEVANCE,
    hard: bool = False,
) -> JointGMM:
    """``gmm`` with each mixture's regression re-estimated from paired frames by MAP.

    With x~_t = [x_t; 1] and W_m = [A_m b_m]^T, eq. 3 is y_t = sum_m gamma_tm W_m^T x~_t, linear in
    the W_m. They minimise

        sum_t || y_t - sum_m gamma_tm W_m^T x~_t ||^2 + relevance sum_m || W_m - W_m^0 ||^2

    with W_m^0 the trained regression (a Gaussian prior about it), one least-squares solve.

    Parameters
    ----------
    source : np.ndarray [shape=(T, Dx)], the GMM's inputs on the speaker's frames
    target : np.ndarray [shape=(T, Dy)], the speaker's standardised visual features
    hard : weigh each frame by its most likely mixture only (as the trajectory method picks it)

    Returns
    -------
    JointGMM, a new GMM (``gmm`` is unchanged)
    """
    if relevance <= 0:
        raise ParameterError(f"the regression's MAP relevance must be positive, got {relevance}")
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    if source.shape[0] != target.shape[0] or target.shape[1] != gmm.dy_:
        raise ParameterError(f"need paired frames of {gmm.dx_} inputs and {gmm.dy_} targets")
    posterior = np.exp(gmm.log_posterior(source))
    if hard:
        posterior = np.eye(gmm.n_components)[np.argmax(posterior, axis=1)]
    m, d1 = gmm.n_components, gmm.dx_ + 1
    extended = np.hstack([source, np.ones((len(source), 1))])
    design = (posterior[:, :, None] * extended[:, None, :]).reshape(len(source), m * d1)
    prior = np.concatenate([gmm.regression_.transpose(0, 2, 1), gmm.offset_[:, None, :]], axis=1)
    prior = prior.reshape(m * d1, gmm.dy_)
    gram = design.T @ design + relevance * np.eye(m * d1)
    w = np.linalg.solve(gram, design.T @ target + relevance * prior).reshape(m, d1, gmm.dy_)
    return with_regression(gmm, w[:, :-1].transpose(0, 2, 1), w[:, -1])


def _transformed(model: AudioVisualModel, utterances: Sequence[np.ndarray]) -> AudioVisualModel:
    """``model`` with the source transform fitted to the speaker's raw MFCCs [shape=(T_i, 13)]."""
    plain = replace(model, source_transform=None)
    raw = [plain.x_norm(plain.front_end(np.asarray(m, dtype=np.float64))) for m in utterances]
    return replace(model, source_transform=fit_source_transform(listening_gmm(model), np.vstack(raw)))


def _voice(model: AudioVisualModel, kind: str, frames: int, info: Mapping[str, Any] | None = None) -> dict:
    """What a calibration says of itself (``meta["voice"]``)."""
    seconds = round(frames / model.feature_config.frame_rate, 2)
    return {"kind": kind, "seconds": seconds, "warp": model.feature_config.vtln_warp, **(info or {})}


def calibrate_audio(
    model: AudioVisualModel, mfcc_utterances: Sequence[np.ndarray], *, relevance: float = RELEVANCE
) -> AudioVisualModel:
    """``model`` with its source transform and audio means fitted to one speaker's speech.

    Parameters
    ----------
    model : the trained model, with the speaker's warp already set (``choose_warp``) or not
    mfcc_utterances : raw MFCCs [shape=(T_i, 13)] of the speaker's recordings at that warp

    Raises
    ------
    ParameterError
        when the speech is shorter than ``MIN_SECONDS``.
    """
    utterances = [np.asarray(m, dtype=np.float64) for m in mfcc_utterances if len(m)]
    frames = sum(len(m) for m in utterances)
    _require_speech(model, frames)
    calibrated = _transformed(model, utterances)
    xs = [calibrated.source_features(m) for m in utterances]
    x = np.vstack(xs)
    dims = x.shape[1]
    conventional = proposed = trajectory = None
    if model.conventional is not None:
        conventional = map_means(model.conventional, x, adapt_dims=dims, relevance=relevance)
    if model.proposed is not None:
        auxiliary = map_means(model.proposed.auxiliary_gmm, x, adapt_dims=dims, relevance=relevance)
        principal = {}
        for history, gmm in model.proposed.principal_gmms.items():
            source = np.vstack([principal_inputs(u, auxiliary, history) for u in xs])
            principal[history] = map_means(gmm, source, adapt_dims=dims, relevance=relevance)
        proposed = ProposedConverter(auxiliary, principal)
    if model.trajectory is not None:
        source = np.vstack([with_deltas(u) for u in xs])
        gmm = map_means(model.trajectory.gmm, source, adapt_dims=2 * dims, relevance=relevance)
        trajectory = TrajectoryConverter(gmm)
    return replace(
        calibrated,
        conventional=conventional,
        proposed=proposed,
        trajectory=trajectory,
        meta=dict(model.meta, voice=_voice(model, "audio", frames)),
    )


def adapt_model(
    model: AudioVisualModel, mfcc_utterances: Sequence[np.ndarray], *, relevance: float = RELEVANCE
) -> AudioVisualModel:
    """A copy of ``model`` whose GMMs listen to the voice of ``mfcc_utterances`` (no warp chosen:
    the pipeline's ``Pipeline.calibrate`` chooses one from the audio first).

    Raises
    ------
    ParameterError
        when the speech is shorter than ``MIN_SECONDS``.
    """
    return calibrate_audio(model, mfcc_utterances, relevance=relevance)


def adapt_to_video(
    model: AudioVisualModel,
    mfcc_utterances: Sequence[np.ndarray],
    targets: Sequence[np.ndarray],
    *,
    face: np.ndarray,
    neutral: np.ndarray,
    relevance: float = REGRESSION_RELEVANCE,
    info: Mapping[str, Any] | None = None,
) -> AudioVisualModel:
    """``model`` adapted to a speaker's voice and face from their tracked video.

    Parameters
    ----------
    model : the trained model (a landmarks model), with the speaker's warp set or not
    mfcc_utterances : the speaker's raw MFCCs [shape=(T_i, 13)], one per utterance segment
    targets : their visual PCA coefficients about ``face`` [shape=(T_i, K)], paired frame by
        frame with ``mfcc_utterances`` (``core.training.make_segments``)
    face : their mean aligned shape [shape=(68, 2)]
    neutral : their neutral, aligned frame [shape=(68, 2)]
    relevance : the ridge weight of the principal GMMs' regressions' MAP; the conventional and
        trajectory GMMs' are its ``RELEVANCE_SHARE``
    info : what the calibration says of itself (``meta["voice"]``: seconds, videos, source)

    Returns
    -------
    AudioVisualModel on the speaker's face, with the audio side of ``calibrate_audio`` and every
    GMM's regression but the auxiliary's adapted (``map_regression``)
    """
    if not isinstance(model.visual_model, ShapeModel):
        raise ParameterError("adapting to a speaker's video needs a landmarks model")
    if len(mfcc_utterances) != len(targets):
        raise ParameterError("every utterance needs its visual track")
    frames = sum(len(m) for m in mfcc_utterances)
    _require_speech(model, frames)
    adapted = _transformed(model, mfcc_utterances)
    xs = [adapted.source_features(m) for m in mfcc_utterances]
    ys = [adapted.y_norm(np.asarray(y, dtype=np.float64)) for y in targets]
    for x, y in zip(xs, ys, strict=True):
        if len(x) != len(y):
            raise ParameterError("an utterance's visual track and its MFCCs differ in length")
    y_all = np.vstack(ys)
    conventional = proposed = trajectory = None
    if model.conventional is not None:
        tau = relevance * RELEVANCE_SHARE["conventional"]
        conventional = map_regression(model.conventional, np.vstack(xs), y_all, relevance=tau)
    if model.proposed is not None:
        auxiliary = model.proposed.auxiliary_gmm
        principal = {}
        for history, gmm in model.proposed.principal_gmms.items():
            source = np.vstack([principal_inputs(x, auxiliary, history) for x in xs])
            tau = relevance * RELEVANCE_SHARE["proposed"]
            principal[history] = map_regression(gmm, source, y_all, relevance=tau)
        proposed = ProposedConverter(auxiliary, principal)
    if model.trajectory is not None:
        source = np.vstack([with_deltas(x) for x in xs])
        target = np.vstack([with_deltas(y) for y in ys])
        tau = relevance * RELEVANCE_SHARE["trajectory"]
        gmm = map_regression(model.trajectory.gmm, source, target, relevance=tau, hard=True)
        trajectory = TrajectoryConverter(gmm)
    return replace(
        adapted,
        visual_model=model.visual_model.with_face(face),
        neutral=np.asarray(neutral, dtype=np.float64),
        conventional=conventional,
        proposed=proposed,
        trajectory=trajectory,
        meta=dict(model.meta, voice=_voice(model, "video", frames, info)),
    )
