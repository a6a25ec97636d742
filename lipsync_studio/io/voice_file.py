"""Voice calibrations: a model adapted to one speaker (``core.adapt``), kept in a file.

A voice file holds what the calibration changed, and the fingerprint of the model it was made
for: it applies to that model only, and any other is refused with a message. Plain arrays and
a JSON header, no pickle:

- the header's ``voice``: what the calibration is (``kind`` "audio" or "video", seconds of
  speech, ``warp``, the vocal-tract-length warp of the filterbank, and where it came from: for
  video ``videos``, ``utterances``, ``speaker``, ``source`` and ``corpus``); ``describe_voice``
  says it in words;
- ``source_transform``: the feature-space transform [A b] of the standardised source features;
- ``face/mean`` and ``face/neutral`` (from video): the speaker's face and neutral, aligned frame;
- ``gmm/<name>/means`` for every GMM, and ``gmm/<name>/covariances`` for those whose visual side
  was adapted (the weights are the model's).

Version 1 files (audio means only, ``means/<name>``) are still read.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.core.conversion import ProposedConverter, TrajectoryConverter
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.core.shape_model import ShapeModel
from lipsync_studio.errors import ModelFileError, ParameterError
from lipsync_studio.io.npz_file import read_npz, write_npz

VOICE_FORMAT = "lipsync-studio.voice"
VOICE_VERSION = 2
READS_VERSIONS = (1, 2)


def describe_voice(voice: Mapping[str, Any], *, vtln: str = "auto") -> str:
    """What a model's ``meta["voice"]`` says in words: which calibration is active and from what.

    Parameters
    ----------
    voice : the calibration's description ({} for none; see the module's ``voice``)
    vtln : how a voice with no calibration is heard (``ConvertConfig.vtln``)

    Returns
    -------
    str, e.g. "calibrated from 62 s of speech, warp 0.86", "calibrated from 10 videos of Alex,
    30 s: voice and face", "no calibration: each voice is heard through its own vocal-tract warp"
    """
    if not voice:
        if vtln == "auto":
            return "no calibration: each voice is heard through its own vocal-tract warp"
        return "no calibration: every voice is heard through the model's own filterbank"
    seconds = voice.get("seconds")
    heard = f"{seconds:.0f} s" if isinstance(seconds, int | float) else "unknown length"
    if voice.get("kind") == "video":
        count = voice.get("videos", voice.get("utterances", 0))
        path = voice.get("path")
        who = voice.get("speaker") or (Path(str(path)).stem if path else "the speaker")
        videos = f"{count} video{'' if count == 1 else 's'}"
        return f"calibrated from {videos} of {who}, {heard}: voice and face"
    warp = voice.get("warp")
    said = f"calibrated from {heard} of speech"
    return f"{said}, warp {warp:.2f}" if isinstance(warp, int | float) else said


def save_voice(path: str | Path, adapted: AudioVisualModel, *, base: AudioVisualModel) -> Path:
    """Write the calibration that turns ``base`` into ``adapted`` (``pipeline.calibration``)."""
    path = Path(path)
    voice = dict(adapted.meta.get("voice", {}))
    voice.pop("path", None)
    voice["warp"] = adapted.feature_config.vtln_warp
    header = {
        "format": VOICE_FORMAT,
        "version": VOICE_VERSION,
        "model": base.fingerprint(),
        "voice": voice,
    }
    arrays: dict[str, np.ndarray] = {}
    if adapted.source_transform is not None:
        arrays["source_transform"] = adapted.source_transform
    if adapted.visual_model is not base.visual_model and isinstance(adapted.visual_model, ShapeModel):
        arrays["face/mean"] = adapted.visual_model.face_
        arrays["face/neutral"] = np.asarray(adapted.neutral)
    trained = base.gmms()
    for name, gmm in adapted.gmms().items():
        arrays[f"gmm/{name}/means"] = gmm.means_
        if name in trained and not np.array_equal(gmm.covariances_, trained[name].covariances_):
            arrays[f"gmm/{name}/covariances"] = gmm.covariances_
    return write_npz(path, header, arrays)


def _gmm(path: Path, name: str, gmm: JointGMM, arrays: dict[str, np.ndarray], version: int) -> JointGMM:
    """The calibrated version of the model's GMM ``name`` from the file's arrays."""
    means = arrays.get(f"means/{name}" if version == 1 else f"gmm/{name}/means")
    covariances = arrays.get(f"gmm/{name}/covariances", gmm.covariances_)
    if means is None and name.startswith("principal_L"):
        # An L trained after the calibration: it listens with the trained GMM.
        return gmm
    if means is None or means.shape != gmm.means_.shape or covariances.shape != gmm.covariances_.shape:
        raise ModelFileError(f"{path}: the voice file lacks the {name} GMM of this model; calibrate again")
    return JointGMM.from_arrays(
        {"weights": gmm.weights_, "means": means, "covariances": covariances, "dx": gmm.dx_}
    )


def load_voice(path: str | Path, model: AudioVisualModel) -> AudioVisualModel:
    """``model`` calibrated with the voice file at ``path``.

    Raises
    ------
    ModelFileError
        when the file is unreadable, is not a voice file, or was made for another model.
    """
    path = Path(path)
    try:
        header, arrays = read_npz(path, what="voice file")
    except ModelFileError as exc:
        raise ModelFileError(f"{exc}; make one with `lipsync adapt`") from exc
    if header.get("format") != VOICE_FORMAT:
        raise ModelFileError(f"{path}: not a voice file; make one with `lipsync adapt`")
    version = header.get("version")
    if version not in READS_VERSIONS:
        raise ModelFileError(
            f"{path}: voice file version {version} is not supported (this program reads versions "
            f"{', '.join(map(str, READS_VERSIONS))}); calibrate again with `lipsync adapt`"
        )
    if header.get("model") != model.fingerprint():
        raise ModelFileError(
            f"{path}: this voice was calibrated for another model; calibrate it again for this one "
            "(`lipsync adapt ... --model M`)"
        )
    voice: dict[str, Any] = dict(header.get("voice", {}))
    adapted = {name: _gmm(path, name, gmm, arrays, int(version)) for name, gmm in model.gmms().items()}
    proposed = None
    if model.proposed is not None:
        principal = {h: adapted[f"principal_L{h}"] for h in model.proposed.principal_gmms}
        proposed = ProposedConverter(adapted["auxiliary"], principal)
    try:
        feature_config = replace(model.feature_config, vtln_warp=float(voice.get("warp", 1.0)))
    except ParameterError as exc:
        raise ModelFileError(f"{path}: {exc}; calibrate again") from exc
    transform = arrays.get("source_transform")
    dx = model.x_norm.mean.shape[0]
    if transform is not None and transform.shape != (dx, dx + 1):
        raise ModelFileError(f"{path}: its feature transform is not for this model's {dx} features")
    visual_model, neutral = model.visual_model, model.neutral
    if "face/mean" in arrays:
        if not isinstance(model.visual_model, ShapeModel):
            raise ModelFileError(f"{path}: a face calibration needs a landmarks model")
        try:
            visual_model = model.visual_model.with_face(arrays["face/mean"])
        except ParameterError as exc:
            raise ModelFileError(f"{path}: {exc}") from exc
        neutral = arrays["face/neutral"]
    return replace(
        model,
        feature_config=feature_config,
        visual_model=visual_model,
        neutral=neutral,
        source_transform=transform,
        conventional=adapted.get("conventional"),
        proposed=proposed,
        trajectory=TrajectoryConverter(adapted["trajectory"]) if "trajectory" in adapted else None,
        meta=dict(model.meta, voice=dict(voice, path=str(path))),
    )
