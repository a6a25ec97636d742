"""Voice calibrations: the audio means of a model's GMMs adapted to one voice (``core.adapt``).

A voice file holds, for each GMM of the model it was made for, the adapted means, and the
fingerprint of that model: it applies to that model only, and any other is refused with a
message. Plain arrays and a JSON header, no pickle.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from lipsync_studio.core.conversion import ProposedConverter, TrajectoryConverter
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.core.model import AudioVisualModel
from lipsync_studio.errors import ModelFileError
from lipsync_studio.io.npz_file import read_npz, write_npz

VOICE_FORMAT = "lipsync-studio.voice"
VOICE_VERSION = 1


def save_voice(path: str | Path, adapted: AudioVisualModel, *, base: AudioVisualModel) -> Path:
    """Write the calibration that turns ``base`` into ``adapted`` (from ``core.adapt.adapt_model``)."""
    path = Path(path)
    header = {
        "format": VOICE_FORMAT,
        "version": VOICE_VERSION,
        "model": base.fingerprint(),
        "voice": adapted.meta.get("voice", {}),
    }
    arrays = {f"means/{name}": gmm.means_ for name, gmm in adapted.gmms().items()}
    return write_npz(path, header, arrays)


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
    if header.get("version") != VOICE_VERSION:
        raise ModelFileError(f"{path}: voice file version {header.get('version')} is not supported")
    if header.get("model") != model.fingerprint():
        raise ModelFileError(
            f"{path}: this voice was calibrated for another model; calibrate it again for this one "
            "(`lipsync adapt ... --model M`)"
        )
    adapted: dict[str, JointGMM] = {}
    for name, gmm in model.gmms().items():
        means = arrays.get(f"means/{name}")
        if means is None and name.startswith("principal_L"):
            # An L trained after the calibration: it listens with the trained means.
            adapted[name] = gmm
            continue
        if means is None or means.shape != gmm.means_.shape:
            raise ModelFileError(f"{path}: the voice file lacks the means of the {name} GMM; calibrate again")
        adapted[name] = JointGMM.from_params(gmm.weights_, means, gmm.covariances_, gmm.dx_)
    proposed = None
    if model.proposed is not None:
        principal = {h: adapted[f"principal_L{h}"] for h in model.proposed.principal_gmms}
        proposed = ProposedConverter(adapted["auxiliary"], principal)
    return replace(
        model,
        conventional=adapted.get("conventional"),
        proposed=proposed,
        trajectory=TrajectoryConverter(adapted["trajectory"]) if "trajectory" in adapted else None,
        meta=dict(model.meta, voice=dict(header.get("voice", {}), path=str(path))),
    )
