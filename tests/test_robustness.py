"""The perturbed-corpus benchmark: each test condition does what its name says (measured on real
GRID speech), and the benchmark's clean row is plain `lipsync evaluate` on the same utterances."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.signal

from lipsync_studio.config import METHODS
from lipsync_studio.core.evaluation import TRAINING_MEAN, rmse
from lipsync_studio.core.perturb import (
    CLEAN,
    CONDITIONS,
    Condition,
    benchmark_conditions,
    mu_law,
    utterance_rng,
)
from lipsync_studio.core.timing import mfcc_frame_times
from lipsync_studio.core.training import make_segments
from lipsync_studio.core.vtln import own_warp_mfcc
from lipsync_studio.data.corpus import read_corpus
from lipsync_studio.io.audio import load_audio
from lipsync_studio.io.model_file import load_model
from lipsync_studio.pipeline.robustness import babble_talkers, evaluate_perturbed, held_out_names
from lipsync_studio.resources import default_model_path

RATE = 16000
HELD_OUT = 3


@pytest.fixture(scope="module")
def conditions() -> dict[str, Condition]:
    talkers = babble_talkers(sample_rate=RATE)
    return {c.name: c for c in benchmark_conditions(babble_talkers=talkers)}


@pytest.fixture(scope="module")
def speech(grid_utts: Path) -> np.ndarray:
    return load_audio(grid_utts / "bbie9s.wav", RATE).samples.astype(np.float64)


def _apply(condition: Condition, y: np.ndarray, name: str = "bbie9s") -> np.ndarray:
    return condition.apply(y, sample_rate=RATE, rng=utterance_rng(condition, name))


def _band_db(out: np.ndarray, ref: np.ndarray, lo: float, hi: float) -> float:
    """Power of ``out`` over that of ``ref`` in [lo, hi) Hz, from Welch spectra, in dB."""
    f, p_out = scipy.signal.welch(out, fs=RATE, nperseg=1024)
    _, p_ref = scipy.signal.welch(ref, fs=RATE, nperseg=1024)
    band = (f >= lo) & (f < hi)
    return float(10 * np.log10(p_out[band].sum() / p_ref[band].sum()))


def _power_db(a: np.ndarray, b: np.ndarray) -> float:
    return float(10 * np.log10(np.mean(a**2) / np.mean(b**2)))


def test_the_fixed_list_is_every_condition_with_its_own_seed(conditions: dict[str, Condition]) -> None:
    assert list(conditions) == list(CONDITIONS)
    assert len({c.seed for c in conditions.values()}) == len(conditions)
    assert all(c.description for c in conditions.values())


@pytest.mark.parametrize("name", list(CONDITIONS))
@pytest.mark.parametrize("seconds", [1.2345, 2.0])
def test_every_condition_keeps_the_length_and_is_reproducible(
    conditions: dict[str, Condition], speech: np.ndarray, name: str, seconds: float
) -> None:
    y = speech[: int(seconds * RATE)]
    out = _apply(conditions[name], y)
    assert out.shape == y.shape and np.all(np.isfinite(out))
    np.testing.assert_array_equal(out, _apply(conditions[name], y))
    if name != CLEAN:
        assert not np.allclose(out, y)


def test_quiet_is_20_db_down_and_loud_20_db_up_clipped_at_full_scale(
    conditions: dict[str, Condition], speech: np.ndarray
) -> None:
    quiet = _apply(conditions["quiet_20db"], speech)
    assert _power_db(quiet, speech) == pytest.approx(-20.0, abs=1e-9)
    loud = _apply(conditions["loud_20db"], speech)
    inside = np.abs(loud) < 1.0
    np.testing.assert_allclose(loud[inside], 10.0 * speech[inside], rtol=1e-12)
    np.testing.assert_array_equal(loud[~inside], np.sign(speech[~inside]))
    # GRID is peak-normalised, so 20 dB more clips the loud parts of the speech.
    assert 0.01 < np.mean(~inside) < 0.5


def test_telephone_keeps_300_to_3400_hz_only(conditions: dict[str, Condition], speech: np.ndarray) -> None:
    phone = _apply(conditions["telephone"], speech)
    assert abs(_band_db(phone, speech, 500, 3000)) < 1.0
    assert _band_db(phone, speech, 0, 250) < -25.0
    assert _band_db(phone, speech, 3800, RATE / 2) < -25.0


def test_mu_law_has_256_levels_and_a_speech_snr_near_38_db(speech: np.ndarray) -> None:
    coded = mu_law(speech, bits=8)
    assert len(np.unique(coded)) <= 256
    # 8-bit mu-law's SNR is about 38 dB over a wide range of levels (G.711), 16 dB quieter too.
    for level in (1.0, 10 ** (-16 / 20)):
        assert 33.0 < _power_db(level * speech, mu_law(level * speech) - level * speech) < 42.0


@pytest.mark.parametrize("name", ["white_10db", "babble_10db"])
def test_the_added_signal_is_at_10_db_snr(
    conditions: dict[str, Condition], speech: np.ndarray, name: str
) -> None:
    out = _apply(conditions[name], speech)
    assert _power_db(speech, out - speech) == pytest.approx(10.0, abs=1e-6)
    other = _apply(conditions[name], speech, name="bbwg1s")
    assert not np.allclose(out, other), "each utterance draws its own noise"


def test_babble_is_speech_not_noise(conditions: dict[str, Condition], speech: np.ndarray) -> None:
    """Other speech has a rising and falling level; white noise has a flat one."""
    babble = _apply(conditions["babble_10db"], speech) - speech
    white = _apply(conditions["white_10db"], speech) - speech
    frame = RATE // 50

    def level_spread(x: np.ndarray) -> float:
        power = np.mean(x[: len(x) // frame * frame].reshape(-1, frame) ** 2, axis=1)
        return float(np.std(10 * np.log10(power)))

    assert level_spread(babble) > 3.0 * level_spread(white)


def test_the_room_decays_60_db_in_045_s(conditions: dict[str, Condition], speech: np.ndarray) -> None:
    impulse = np.zeros(RATE)
    impulse[0] = 1.0
    response = conditions["reverb_045"].apply(impulse, sample_rate=RATE, rng=np.random.default_rng(7))
    # Schroeder backward integration; T20 (the -5 to -25 dB slope) extrapolated to 60 dB.
    decay = np.cumsum(response[::-1] ** 2)[::-1]
    decay_db = 10 * np.log10(decay / decay[0])
    t = np.arange(len(response)) / RATE
    fit = (decay_db <= -5) & (decay_db >= -25)
    slope = np.polyfit(t[fit], decay_db[fit], 1)[0]
    assert -60.0 / slope == pytest.approx(0.45, rel=0.08)
    assert np.sum(response**2) == pytest.approx(1.0, abs=1e-9)
    assert abs(_power_db(_apply(conditions["reverb_045"], speech), speech)) < 1.5


@pytest.mark.parametrize(
    ("name", "hz"), [("pitch_up_4", 200 * 2 ** (4 / 12)), ("pitch_down_4", 200 * 2 ** (-4 / 12))]
)
def test_pitch_shift_moves_a_tone_4_semitones(conditions: dict[str, Condition], name: str, hz: float) -> None:
    tone = 0.5 * np.sin(2 * np.pi * 200.0 * np.arange(RATE) / RATE)
    out = _apply(conditions[name], tone)[2000:-2000]
    spectrum = np.abs(np.fft.rfft(out * np.hanning(len(out)), n=1 << 18))
    assert np.fft.rfftfreq(1 << 18, 1 / RATE)[np.argmax(spectrum)] == pytest.approx(hz, abs=1.0)


# -- the benchmark ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def bundled() -> Any:
    return load_model(default_model_path())


@pytest.fixture(scope="module")
def result(bundled: Any, grid_utts: Path) -> dict[str, Any]:
    names = held_out_names(bundled, limit=HELD_OUT)
    return evaluate_perturbed(bundled, grid_utts, names, methods=METHODS, skip_seconds=1.0)


def _cli(*args: str) -> dict[str, Any]:
    # One BLAS thread, as the benchmark runs: the matrices are small, and on a busy machine
    # threads make the trajectory method many times slower.
    env = dict(os.environ, PYTHONWARNINGS="ignore", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", *args], capture_output=True, text=True, env=env
    )
    assert proc.returncode == 0, proc.stderr
    return dict(json.loads(proc.stdout))


def test_the_table_has_every_condition_and_method(result: dict[str, Any], bundled: Any) -> None:
    assert list(result["conditions"]) == list(CONDITIONS)
    assert result["names"] == list(bundled.meta["held_out"][:HELD_OUT])
    clean_baseline = result["conditions"][CLEAN]["baseline"]["rmse"]
    for name, row in result["conditions"].items():
        assert set(row["methods"]) == set(METHODS)
        # The training mean does not listen: the same under every condition.
        assert row["baseline"]["rmse"] == clean_baseline
        assert 0 < row["frames_after_skip"] < row["frames"]
        for method, r in row["methods"].items():
            clean = result["conditions"][CLEAN]["methods"][method]
            assert r["ratio"] == pytest.approx(r["rmse"] / clean["rmse"])
            assert 0.0 <= r["outlier_share"] <= 1.0
            if name == CLEAN:
                assert r["ratio"] == 1.0 and r["ratio_after_skip"] == 1.0
    for method, ratio in result["baseline_ratio"].items():
        assert ratio == pytest.approx(clean_baseline / result["conditions"][CLEAN]["methods"][method]["rmse"])
    # The bundled model keeps a telephone line within issue 13's 1.10 of clean (the paper's front
    # end, M=16, was at 1.56 on 40 utterances).
    assert result["conditions"]["telephone"]["methods"]["proposed"]["ratio"] < 1.1


def test_clean_is_plain_lipsync_evaluate_on_the_same_utterances(grid_utts: Path) -> None:
    plain = _cli("evaluate", str(grid_utts), "--held-out", "--limit", str(HELD_OUT), "--json")
    perturbed = _cli(
        "evaluate", str(grid_utts), "--perturb", "quiet_20db", "--limit", str(HELD_OUT), "--json"
    )
    assert list(perturbed["conditions"]) == [CLEAN, "quiet_20db"]
    assert perturbed["frames"] == plain["frames"]
    clean = perturbed["conditions"][CLEAN]
    for method in METHODS:
        for key, value in plain["methods"][method].items():
            assert clean["methods"][method][key] == value, (method, key)
    assert clean["baseline"]["rmse"] == plain["baselines"][TRAINING_MEAN]["rmse"]


def test_late_rmse_and_outliers_match_a_direct_computation(
    result: dict[str, Any], bundled: Any, grid_utts: Path
) -> None:
    corpus = read_corpus(grid_utts, names=result["names"], feature_config=bundled.feature_config)
    preds, truths, late = [], [], []
    for heard in corpus.utterances:
        # heard as the benchmark hears it: through the voice's own vocal-tract warp
        samples = load_audio(heard.audio_path, bundled.feature_config.sample_rate).samples
        u = dataclasses.replace(heard, mfcc=own_warp_mfcc(bundled, samples)[0])
        times = mfcc_frame_times(len(u.mfcc), bundled.feature_config)
        for s in make_segments([u], bundled.visual_model, bundled.feature_config):
            start = next(k for k in range(len(u.mfcc)) if np.array_equal(u.mfcc[k : k + len(s.x)], s.x))
            preds.append(bundled.convert(s.x, "proposed"))
            truths.append(s.y)
            late.append(times[start : start + len(s.x)] >= 1.0)
    row = result["conditions"][CLEAN]["methods"]["proposed"]
    p_late = np.vstack([p[k] for p, k in zip(preds, late, strict=True)])
    t_late = np.vstack([t[k] for t, k in zip(truths, late, strict=True)])
    assert row["rmse_after_skip"] == pytest.approx(rmse(p_late, t_late), rel=1e-12)
    z = (np.vstack(preds) - bundled.y_norm.mean) / bundled.y_norm.scale
    assert row["outlier_share"] == pytest.approx(np.mean(np.any(np.abs(z) > 3.0, axis=1)), abs=1e-12)


def test_the_training_mean_baseline_has_no_correlation(rng: np.random.Generator) -> None:
    """A constant prediction's column mean need not round back to the constant; r is still 0."""
    from lipsync_studio.core.evaluation import mean_correlation

    truth = rng.normal(size=(5000, 10))
    mean = rng.normal(size=10) * 7.3
    constant = np.broadcast_to(mean, truth.shape)
    assert np.any(constant - constant.mean(axis=0) != 0)  # the rounding this guards against
    assert mean_correlation(constant, truth) == 0.0
    assert mean_correlation(truth + 0.1 * rng.normal(size=truth.shape), truth) > 0.99
