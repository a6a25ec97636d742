"""The shared pipeline: streaming equals batch, output frame rates, ground truth, the CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lipsync_studio.config import ConvertConfig, SolverConfig
from lipsync_studio.pipeline import Pipeline


@pytest.fixture(scope="module")
def ict_pipeline(small_model, ict_head):
    return Pipeline(small_model, ict_head)


@pytest.mark.parametrize("solver", ["qp", "paper"])
def test_streaming_session_equals_batch_with_uneven_blocks(ict_pipeline, grid_utts, rng, solver) -> None:
    from lipsync_studio.io.audio import load_audio

    audio = load_audio(sorted(grid_utts.glob("*.wav"))[3])
    config = ConvertConfig(method="proposed", history=5, solver=SolverConfig(solver=solver))
    session = ict_pipeline.stream(config)
    pcas, weights, pos = [], [], 0
    while pos < len(audio.samples):
        n = int(rng.integers(1, 700))
        p, w = session.push(audio.samples[pos : pos + n])
        pcas.append(p)
        weights.append(w)
        pos += n
    pca_stream, w_stream = np.vstack(pcas), np.vstack(weights)
    mfcc = ict_pipeline.mfcc(audio)
    pca_batch = ict_pipeline.model.convert(mfcc, "proposed", 5)
    gate = ict_pipeline.rest_gate(config.rest_gate)(mfcc[:, 0])
    pca_batch = ict_pipeline.gate_towards_neutral(pca_batch, gate)
    np.testing.assert_allclose(pca_stream, pca_batch, atol=1e-9)
    deltas = ict_pipeline.shapes(pca_batch) - ict_pipeline.neutral_shape
    w_batch = ict_pipeline.solver.solve(deltas, config.solver)
    # The QP is exact, so the two agree to rounding. The paper's L-BFGS stops on a KKT tolerance
    # of 1e-3 under an iteration budget, so shapes equal to 1e-12 can stop one iteration apart.
    np.testing.assert_allclose(w_stream, w_batch, atol=1e-8 if solver == "qp" else 0.05)
    assert np.all((w_stream >= 0) & (w_stream <= 1))


@pytest.mark.parametrize("fps", [24.0, 25.0, 30.0, 50.0, 60.0, 100.0])
def test_one_frame_per_period_at_every_rate(ict_pipeline, grid_utts, fps: float) -> None:
    wav = sorted(grid_utts.glob("*.wav"))[0]
    track = ict_pipeline.convert_file(wav, ConvertConfig(fps=fps, solver=SolverConfig(solver="qp")))
    assert track.n_frames == round(track.audio["seconds"] * fps)
    assert track.weights.shape == (track.n_frames, len(ict_pipeline.names))
    assert np.all(np.isfinite(track.weights))


def test_truth_track_follows_the_tracked_lips(ict_pipeline, grid_utts) -> None:
    from lipsync_studio.core.shape_model import inner_lip_gap

    wav = sorted(grid_utts.glob("*.wav"))[10]
    truth = ict_pipeline.truth_track(wav, 25.0, SolverConfig(solver="qp"))
    assert truth is not None
    lm = np.load(wav.with_suffix(".npz"))["landmarks"]
    k = min(len(lm), truth.n_frames)
    jaw = truth.weights[:k, ict_pipeline.names.index("jawOpen")]
    assert np.corrcoef(jaw, inner_lip_gap(lm[:k]))[0, 1] > 0.6


def test_silence_rests_near_neutral(ict_pipeline) -> None:
    from lipsync_studio.io.audio import Audio

    silence = Audio(np.zeros(16000 * 3, dtype=np.float32), 16000, 16000, 1, "silence")
    conv = ict_pipeline.convert_audio(silence, ConvertConfig())
    jaw = conv.weights[:, ict_pipeline.names.index("jawOpen")]
    assert np.all(np.isfinite(conv.weights))
    assert jaw.max() < 0.05


def test_cli_bad_input_is_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.wav"
    bad.write_text("this is not audio")
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "convert", str(bad), "-o", str(tmp_path / "o.json")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "bad.wav" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "o.json").exists()
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "convert"], capture_output=True, text=True
    )
    assert proc.returncode == 2


def test_cli_convert_default_model_and_head(tmp_path: Path) -> None:
    """A fresh install converts with nothing but an audio file: bundled model, head, demo."""
    from lipsync_studio.resources import demo_audio_path

    out = tmp_path / "demo.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "lipsync_studio.cli",
            "convert",
            str(demo_audio_path()),
            "-o",
            str(out),
            "--fps",
            "30",
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    assert doc["format"] == "lipsync-studio.weights" and doc["fps"] == 30
    w = np.array(doc["weights"])
    assert w.shape == (len(doc["pca"]), len(doc["names"])) and 0 <= w.min() and w.max() <= 1
    assert {"jawOpen", "mouthSmile_L", "eyeBlink_R"} <= set(doc["names"])


def test_rest_gate_batch_equals_its_frame_recursion(rng) -> None:
    from lipsync_studio.config import RestGateConfig
    from lipsync_studio.core.rest_gate import RestGate

    gate = RestGate(RestGateConfig(), n_mels=40, frame_rate=100.0)
    c0 = np.concatenate([np.full(300, -440.0), rng.normal(-250.0, 60.0, 2000), np.full(300, -440.0)])
    batch = gate(c0)
    gate.reset()
    np.testing.assert_allclose(batch, [gate.step(v) for v in c0], atol=1e-9)
    assert batch[:250].max() < 1e-3 and batch[400:2200].mean() > 0.5 and batch[-100:].max() < 0.05


def test_mouth_only_solve_leaves_brows_and_lids_at_rest(tmp_path: Path) -> None:
    """On speech from outside the corpus the full solve moves brows and lids; --shapes mouth keeps
    them at 0 and the jaw follows the same speech."""
    from lipsync_studio.resources import demo_audio_path

    tracks = {}
    for shapes in ("all", "mouth"):
        out = tmp_path / f"{shapes}.json"
        proc = subprocess.run(
            [sys.executable, "-m", "lipsync_studio.cli", "convert", str(demo_audio_path()), "-o", str(out),
             "--fps", "30", "--shapes", shapes],
            capture_output=True, text=True,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        tracks[shapes] = json.loads(out.read_text())
    names = tracks["all"]["names"]
    assert tracks["mouth"]["params"]["shapes"] == "mouth" and tracks["all"]["params"]["shapes"] == "all"
    full, mouth = (np.array(tracks[k]["weights"]) for k in ("all", "mouth"))
    upper = [i for i, n in enumerate(names) if n.startswith(("eye", "brow"))]
    assert upper and full[:, upper].max() > 0.05  # the effect this option exists to remove
    assert np.all(mouth[:, upper] == 0.0)
    jaw = names.index("jawOpen")
    assert np.corrcoef(full[:, jaw], mouth[:, jaw])[0, 1] > 0.9
    proc = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "convert", str(demo_audio_path()), "-o",
         str(tmp_path / "x.json"), "--shapes", "brows"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert proc.returncode == 2 and not (tmp_path / "x.json").exists()
