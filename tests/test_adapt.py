"""Voice calibration: MAP means against the formula, voice files, and the commands end to end."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.core.adapt import map_means
from lipsync_studio.core.gmm import JointGMM
from lipsync_studio.errors import ModelFileError, ParameterError


def test_map_means_follow_relevance_map(rng: np.random.Generator) -> None:
    """Two mixtures far apart: the visited one moves to (n xbar + tau mu) / (n + tau), the other stays."""
    weights = np.array([0.5, 0.5])
    means = np.array([[0.0, 0.0, 1.0], [50.0, 50.0, -1.0]])
    covariances = np.stack([np.diag([1.0, 1.0, 0.5])] * 2)
    gmm = JointGMM.from_arrays({"weights": weights, "means": means, "covariances": covariances, "dx": 2})
    x = rng.normal([0.8, -0.4], 1.0, size=(40, 2))
    tau = 10.0
    adapted = map_means(gmm, x, adapt_dims=2, relevance=tau)
    expected = (x.sum(axis=0) + tau * means[0, :2]) / (len(x) + tau)
    np.testing.assert_allclose(adapted.means_[0, :2], expected, rtol=1e-9)
    np.testing.assert_allclose(adapted.means_[1], means[1], atol=1e-9)
    np.testing.assert_array_equal(adapted.means_[:, 2], means[:, 2])  # the visual side stays
    np.testing.assert_array_equal(gmm.means_, means)  # the trained GMM is untouched
    # E[y | x] moves with the audio mean: at the new mean, the first mixture's regression gives mu_y.
    np.testing.assert_allclose(adapted.predict(expected[None])[0, 0], 1.0, atol=1e-6)
    # Only the leading block adapts when asked (the principal GMM's y^p stays).
    partial = map_means(gmm, x, adapt_dims=1, relevance=tau)
    np.testing.assert_allclose(partial.means_[0, 0], expected[0], rtol=1e-9)
    assert partial.means_[0, 1] == 0.0


def test_a_calibration_needs_enough_speech(small_model, small_corpus) -> None:
    from lipsync_studio.core.adapt import adapt_model

    with pytest.raises(ParameterError, match="too little"):
        adapt_model(small_model, [small_corpus.utterances[0].mfcc])


def test_voice_files_round_trip_and_refuse_other_models(
    small_model, small_corpus, tmp_path: Path
) -> None:
    from dataclasses import replace

    from lipsync_studio.core.adapt import adapt_model
    from lipsync_studio.io.voice_file import load_voice, save_voice

    speech = [u.mfcc for u in small_corpus.utterances[100:106]]
    adapted = adapt_model(small_model, speech)
    path = save_voice(tmp_path / "voice.npz", adapted, base=small_model)
    back = load_voice(path, small_model)
    probe = small_corpus.utterances[110].mfcc
    for method in small_model.methods:
        np.testing.assert_allclose(back.convert(probe, method), adapted.convert(probe, method), atol=1e-9)
        assert not np.allclose(adapted.convert(probe, method), small_model.convert(probe, method))
    assert back.meta["voice"]["seconds"] == adapted.meta["voice"]["seconds"]
    other = replace(small_model, y_norm=replace(small_model.y_norm, mean=small_model.y_norm.mean + 1.0))
    with pytest.raises(ModelFileError, match="another model"):
        load_voice(path, other)


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    return subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", *args], capture_output=True, text=True, env=env
    )


def test_adapt_then_convert_with_the_voice(
    small_model, grid_utts: Path, grid_names: list[str], tmp_path: Path
) -> None:
    from lipsync_studio.io.model_file import save_model

    model = save_model(small_model, tmp_path / "m.npz")
    speech = [str(grid_utts / f"{n}.wav") for n in grid_names[400:403]]
    proc = _cli("adapt", *speech, "-o", str(tmp_path / "voice.npz"), "--model", str(model))
    assert proc.returncode == 0, proc.stderr
    assert re.search(r"from 3 file\(s\), 8\.\d s of speech", proc.stderr), proc.stderr
    clip = str(grid_utts / f"{grid_names[410]}.wav")
    plain, voiced = tmp_path / "plain.json", tmp_path / "voiced.json"
    assert _cli("convert", clip, "-o", str(plain), "--model", str(model)).returncode == 0
    voice = str(tmp_path / "voice.npz")
    proc = _cli("convert", clip, "-o", str(voiced), "--model", str(model), "--voice", voice)
    assert proc.returncode == 0, proc.stderr
    a, b = json.loads(plain.read_text()), json.loads(voiced.read_text())
    assert a["model"]["voice"] == {} and b["model"]["voice"]["seconds"] > 8.0
    assert not np.allclose(np.array(a["pca"]), np.array(b["pca"]))
    # A voice for another model is refused in one line.
    proc = _cli("convert", clip, "-o", str(voiced), "--voice", voice)
    assert proc.returncode == 2 and "another model" in proc.stderr.strip().splitlines()[-1]


def test_auto_calibration_uses_the_file_itself_when_long_enough(
    small_model, grid_utts: Path, grid_names: list[str], tmp_path: Path
) -> None:
    import soundfile as sf

    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.pipeline import Pipeline

    pipeline = Pipeline(small_model, None)
    short = grid_utts / f"{grid_names[420]}.wav"
    assert pipeline.calibrated_to_file(short) is pipeline  # 3 s: too short, left as trained
    y = np.concatenate([sf.read(grid_utts / f"{n}.wav")[0] for n in grid_names[420:423]])
    long = tmp_path / "long.wav"
    sf.write(long, y, 16000)
    calibrated = pipeline.calibrated_to_file(long)
    assert calibrated.voice["path"] == str(long) and calibrated.voice["seconds"] > 8.0
    assert pipeline.voice == {}  # the pipeline it came from is unchanged
    mfcc = pipeline.mfcc(load_audio(short))
    before, after = pipeline.model.convert(mfcc, "proposed"), calibrated.model.convert(mfcc, "proposed")
    assert not np.allclose(before, after)


@pytest.mark.parametrize(
    ("voice", "vtln", "said"),
    [
        ({}, "auto", "no calibration: each voice is heard through its own vocal-tract warp"),
        ({}, "off", "no calibration: every voice is heard through the model's own filterbank"),
        ({"kind": "audio", "seconds": 61.7, "warp": 0.86}, "auto",
         "calibrated from 62 s of speech, warp 0.86"),
        ({"seconds": 24.3, "warp": 1.0}, "off", "calibrated from 24 s of speech, warp 1.00"),  # version 1
        (
            {"kind": "video", "seconds": 30.2, "warp": 0.9, "videos": 10, "utterances": 9, "speaker": "Alex"},
            "auto",
            "calibrated from 10 videos of Alex, 30 s: voice and face",
        ),
        (
            {"kind": "video", "seconds": 3.0, "utterances": 1, "path": "/v/Sam.npz"},
            "auto",
            "calibrated from 1 video of Sam, 3 s: voice and face",
        ),
    ],
)
def test_a_calibration_is_described_by_what_it_came_from(voice: dict, vtln: str, said: str) -> None:
    from lipsync_studio.io.voice_file import describe_voice

    assert describe_voice(voice, vtln=vtln) == said
