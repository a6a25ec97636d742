"""Adapting a model to a voice from its speech alone: MAP re-estimation of the audio means.

A joint GMM's regression E[y | x] = mu_y + A (x - mu_x) (eq. 5) maps each mixture's audio
region onto visual parameters. Another voice puts its phones elsewhere in the audio space, so
each mixture's audio mean mu_x is re-estimated from the new voice's unlabelled speech, by
maximum a posteriori with the trained mean as prior (Gauvain and Lee's relevance MAP):

    gamma_tm = p(m | x_t)                         (eq. 4, under the trained GMM)
    n_m = sum_t gamma_tm,   E_m = sum_t gamma_tm x_t / n_m
    mu_x,m <- (n_m E_m + tau mu_x,m) / (n_m + tau)

Mixtures the speech rarely visits keep their trained means. Covariances, weights and the visual
side stay as trained, so the mapping to faces is the speaker's; only where each mixture listens
moves. For the proposed method the auxiliary GMM is adapted first, its estimates give y^p
(eq. 11) on the speech, and the principal GMM adapts the audio block of its [x; y^p] means.
The trajectory GMM adapts [x; dx] with its deltas.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from lipsync_studio.core.conversion import (
    ProposedConverter,
    TrajectoryConverter,
    principal_inputs,
    with_deltas,
)
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.errors import ParameterError

RELEVANCE = 16.0
"""tau: how many frames of a voice's speech weigh as much as the trained mean."""
MIN_SECONDS = 5.0
"""Less speech than this adapts too little to be worth a calibration."""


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
    adapted = JointGMM.from_params(gmm.weights_, means, gmm.covariances_, gmm.dx_)
    adapted.em = gmm.em
    return adapted


def adapt_model(
    model: AudioVisualModel, mfcc_utterances: Sequence[np.ndarray], *, relevance: float = RELEVANCE
) -> AudioVisualModel:
    """A copy of ``model`` whose GMMs listen to the voice of ``mfcc_utterances``.

    Parameters
    ----------
    model : the trained model
    mfcc_utterances : raw MFCCs [shape=(T_i, 13)] of the voice's recordings, one per file
    relevance : tau of relevance MAP

    Raises
    ------
    ParameterError
        when the speech is shorter than ``MIN_SECONDS``.
    """
    utterances = [np.asarray(m, dtype=np.float64) for m in mfcc_utterances if len(m)]
    frames = sum(len(m) for m in utterances)
    if frames < MIN_SECONDS * model.feature_config.frame_rate:
        raise ParameterError(
            f"{frames / model.feature_config.frame_rate:.1f} s of speech is too little to calibrate a "
            f"voice; give at least {MIN_SECONDS:g} s (20 s or more adapts better)"
        )
    xs = [model.source_features(m) for m in utterances]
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
    meta = dict(model.meta, voice={"seconds": round(frames / model.feature_config.frame_rate, 2)})
    return replace(model, conventional=conventional, proposed=proposed, trajectory=trajectory, meta=meta)
