"""The bundled model and head on speech they never saw: held-out GRID utterances and espeak-ng."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import ConvertConfig
from lipsync_studio.core.shape_model import inner_lip_gap
from lipsync_studio.pipeline import Pipeline


def test_bundled_model_is_complete(default_pipeline: Pipeline) -> None:
    model = default_pipeline.model
    assert model.methods == ("conventional", "proposed", "trajectory")
    assert model.histories == (1, 3, 5, 7, 11, 15, 21, 31)
    assert model.history == 11
    assert model.meta["aux_mixtures"] == 40
    assert len(model.meta["held_out"]) >= 50
    assert default_pipeline.head is not None and default_pipeline.head.n_vertices >= 5000


def test_jaw_follows_the_true_lip_gap_on_held_out_utterances(
    default_pipeline: Pipeline, grid_utts: Path
) -> None:
    """jawOpen from conversion against the tracked inner-lip gap (62-66 over IOD), per utterance."""
    held = default_pipeline.model.meta["held_out"][:20]
    jaw = default_pipeline.names.index("jawOpen")
    rs = []
    for name in held:
        wav = grid_utts / f"{name}.wav"
        track = default_pipeline.convert_file(wav, ConvertConfig(fps=25.0))
        lm = np.load(wav.with_suffix(".npz"))["landmarks"]
        k = min(len(lm), track.n_frames)
        ok = np.all(np.isfinite(lm[:k]), axis=(1, 2))
        rs.append(np.corrcoef(track.weights[:k][ok, jaw], inner_lip_gap(lm[:k][ok]))[0, 1])
    assert np.median(rs) >= 0.7, f"median r = {np.median(rs):.3f}"


def _espeak(text: str, rate: int, path: Path) -> Path:
    exe = shutil.which("espeak-ng")
    if exe is None:
        pytest.fail("espeak-ng is not installed; the test command installs it (apt-get install espeak-ng)")
    raw = path.with_suffix(".raw.wav")
    subprocess.run([exe, "-v", "en-us", "-w", str(raw), text], check=True)
    import soundfile as sf
    import soxr

    y, sr = sf.read(raw, dtype="float32")
    pause = np.zeros(int(0.8 * sr), dtype=np.float32)
    y = np.concatenate([pause, y, pause, y, pause])
    sf.write(path, soxr.resample(y, sr, rate), rate)
    return path


@pytest.mark.parametrize("rate", [8000, 22050, 44100])
def test_jaw_opens_with_the_voice_and_rests_in_silence(
    default_pipeline: Pipeline, tmp_path: Path, rate: int
) -> None:
    wav = _espeak("Open your mouth wide and say ah, then rest.", rate, tmp_path / f"speech_{rate}.wav")
    track = default_pipeline.convert_file(wav, ConvertConfig(fps=100.0))
    jaw = track.weights[:, default_pipeline.names.index("jawOpen")]
    from lipsync_studio.io.audio import load_audio

    audio = load_audio(wav)
    frame = 160
    n = min(len(audio.samples) // frame, len(jaw))
    rms = np.sqrt(np.mean(audio.samples[: n * frame].reshape(n, frame) ** 2, axis=1))
    loud = rms > 0.1 * rms.max()
    # Silence: digital zeros at least 150 ms away from any voiced frame (the rest gate releases
    # over about 30 ms, and the MFCC window spans 20 ms).
    near_voice = np.convolve(rms > 1e-4, np.ones(31), mode="same") > 0
    silent = ~near_voice
    assert silent.sum() > 100 and loud.sum() > 50
    assert jaw[:n][silent].max() < 0.02
    assert np.mean(jaw[:n][loud]) > 0.05
    assert np.mean(jaw[:n][loud]) > 5 * np.mean(jaw[:n][silent])


def test_the_bundled_model_is_made_for_any_voice(default_pipeline: Pipeline) -> None:
    """Trained with the level-invariant front end, multi-condition copies and articulation scales."""
    model = default_pipeline.model
    assert model.feature_config.normalisation == "running_cmvn"
    assert model.meta["augment_copies"] >= 1 and model.meta["multi_condition_copies"] > 0
    keys = {"conventional", "trajectory", *(f"proposed_L{h}" for h in model.histories)}
    assert keys <= set(model.variance_scales)


OTHER_VOICES = ("en-us", "en-gb", "en-us+f3", "en+m3", "en-gb-scotland", "en+f2", "en-us+m7", "en+klatt")
"""espeak-ng voices: synthetic, but other speakers, accents and sexes than the GRID speaker's."""


def test_other_voices_stay_inside_the_training_range(default_pipeline: Pipeline, tmp_path: Path) -> None:
    """On speech of other voices, few frames drive a PCA coefficient past 3 training SDs."""
    model = default_pipeline.model
    texts = ("Open your mouth wide and say ah, then rest.", "The quick brown fox jumps over the lazy dog.")
    import soundfile as sf
    import soxr

    exe = shutil.which("espeak-ng")
    if exe is None:
        pytest.fail("espeak-ng is not installed; the test command installs it (apt-get install espeak-ng)")
    frames = outliers = 0
    for voice in OTHER_VOICES:
        parts = []
        for i, text in enumerate(texts):
            raw = tmp_path / f"{voice}_{i}.wav"
            subprocess.run([exe, "-v", voice, "-w", str(raw), text], check=True, capture_output=True)
            y, sr = sf.read(raw)
            parts += [soxr.resample(y, sr, model.feature_config.sample_rate), np.zeros(8000)]
        pca = model.convert(default_pipeline.extractor(np.concatenate(parts)), "proposed")
        z = np.abs((pca - model.y_norm.mean) / model.y_norm.scale)
        frames += len(z)
        outliers += int(np.any(z > 3.0, axis=1).sum())
    assert outliers / frames <= 0.005, f"{100 * outliers / frames:.2f} % of frames past 3 SD"
